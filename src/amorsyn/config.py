"""Configuration as data: training schedules, refinement rounds and reproduce presets.

Plain frozen dataclasses that import nothing from the package, so a problem module can declare its
presets without pulling in the training or orchestration layers. Presets live in TOML files beside
each problem (:func:`load_presets`); a reproduce directory records its preset as JSON
(``preset.json``), and :func:`preset_record` / :func:`preset_from_record` convert both ways, filling
fields an older record predates with their defaults (:data:`SCHEMA_VERSION` counts the changes).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

SCHEMA_VERSION = 2
"""Version of the preset record. 1: the records before it was written (no ``schema`` key);
2: adds ``schema`` and ``TrainConfig.device``. Older records load with the missing fields at their
defaults."""


@dataclass(frozen=True)
class TrainConfig:
    """Optimization settings of one fit.

    Attributes:
        epochs: passes over the training set.
        batch_size: samples per Adam step.
        lr: Adam learning rate (paper: 1e-3).
        lr_decay: factor applied to the learning rate after every epoch (paper: 0.95 / 0.98).
        seed: seeds the network initialization, the shuffling and any goal redraws.
        weight_decay: Adam's L2 penalty.
        architecture: problem-specific network variant passed to ``make_surrogate``/``make_encoder``.
        fused_adam: PyTorch's fused Adam kernel: the same update in one call per step instead of
            a few per parameter, so faster steps for small networks at small batches
            (``benchmarks/training_step.py`` measures it); rounding differs, so it is a recorded setting.
        flush_denormal: train with the CPU flushing subnormal floats (below 1.2e-38) to zero.
            Over long schedules Adam's moment estimates of inactive weights decay into that range,
            where CPU arithmetic is far slower (``benchmarks/training_step.py`` times a fused Adam
            step on such a state). Values that small change no update that matters, but bits do: recorded.
        device: the torch device the fit runs on (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"``).
            Where a model trains is not part of its recipe: a preset's directory accepts parts
            trained on any device. Models are saved and loaded on the CPU.
    """

    epochs: int = 100
    batch_size: int = 64
    lr: float = 1e-3
    lr_decay: float = 1.0
    seed: int = 0
    weight_decay: float = 0.0
    architecture: dict[str, Any] = field(default_factory=dict)
    fused_adam: bool = False
    flush_denormal: bool = False
    device: str = "cpu"

    def to_dict(self) -> dict[str, Any]:
        """The settings as a record; a setting added later is left out at its default, so older
        records and resume files compare equal."""
        record = asdict(self)
        for later, default in (("fused_adam", False), ("flush_denormal", False), ("device", "cpu")):
            if record[later] == default:
                del record[later]
        return record

    def replace(self, **changes: Any) -> TrainConfig:
        return TrainConfig(**{**self.to_dict(), **changes})

    def recipe(self) -> dict[str, Any]:
        """What makes the fit itself: every setting but the device it runs on."""
        record = self.to_dict()
        record.pop("device", None)
        return record


def _default_refinement_schedule() -> TrainConfig:
    return TrainConfig(epochs=10, batch_size=64, lr=3e-4, lr_decay=0.9)


@dataclass(frozen=True)
class RefinementConfig:
    """Settings of surrogate refinement rounds.

    Attributes:
        rounds: number of rounds K.
        samples: training goals whose designs are re-simulated per round.
        repeat: how many times the new samples are repeated in the surrogate's data (their weight).
        holdout: fraction of the new samples kept for validating the fine-tuned surrogate.
        pool: 0 draws the ``samples`` goals at random. A larger pool screens that many training
            goals (at most the training set) with the true simulator and keeps the ``samples``
            where the current design's true cost is highest (hard-goal mining: uniform draws put
            few samples where the encoder does worst). Costs ``pool`` simulations, not ``samples``.
        deployment: goals per round from the problem's ``deployment_goals`` sampler (goals of a
            kind met in use that the data's goals do not cover), re-simulated like the others
            and added to the encoder's fine-tuning goals too, since the encoder never saw such
            goals. 0: none.
        deployment_family: which of the problem's ``deployment_families`` (empty: its default).
        replay: 0 fine-tunes the surrogate each round on all its data so far, so rounds grow
            slower. N > 0 fine-tunes it on the data it was first fitted on, the round's new
            samples (repeated) and N drawn at random from earlier rounds' samples: every round
            costs the same, and the original data keep their weight.
        surrogate, encoder: fine-tuning schedules.
    """

    rounds: int = 1
    samples: int = 6000
    repeat: int = 3
    holdout: float = 0.1
    pool: int = 0
    deployment: int = 0
    deployment_family: str = ""
    replay: int = 0
    surrogate: TrainConfig = field(default_factory=_default_refinement_schedule)
    encoder: TrainConfig = field(default_factory=_default_refinement_schedule)


@dataclass(frozen=True)
class Preset:
    """Sizes and schedules of one reproduce run.

    Attributes:
        n_samples: dataset size; split by position into ``split`` = (train, val, test).
        seeds: network seeds; the dataset is shared (data seed ``data_seed``) unless ``redraw_data``.
        surrogate, encoder, direct: training schedules.
        reg_weights: regularizer weights swept (None: the problem's default only).
        n_optimize: test goals solved by direct-optimization (None: all).
        n_optimize_batched: test goals of ``direct-optimization-batched`` (None: as ``n_optimize``).
        optimize: options of ``direct_optimize`` (paper: BFGS, gtol 1e-7).
        ablations: extra encoders ``name -> (reg_weight, TrainConfig)``, e.g. a linear encoder.
        n_true_optimize: test goals for ``true-optimization`` where the problem offers it (0: skip).
        data_seed: seed of the dataset.
        problem_options: options of the problem for this preset (e.g. fewer sampler updates).
        refinement: surrogate refinement rounds after the encoder (row ``encoder-refined``); None: skip.
        refine_steps: BFGS steps from the (refined) encoder's designs (row ``...+bfgsN``); 0: skip.
        refine_corrections: (K, N): K rounds of N BFGS steps from the (refined) encoder's designs,
            each checked and corrected by the true simulator (row ``...+correctedKxN``; K + 1 true
            simulations per goal); None: skip.
        candidates: K > 1 adds a K-head encoder ranked by the (refined) surrogate (row ``...-candidatesK``).
        batched_optimize: also run direct-optimization with every goal's BFGS evaluated in one batch
            (row ``direct-optimization-batched``: same optimum per goal, less overhead per goal;
            with ``refinement`` also ``direct-optimization-refined``, through the refined surrogate).
        encoder_options: problem options of the encoders' *training* cost only (e.g. a stronger
            obstacle barrier). Evaluation, direct-optimization and refine-after-amortize keep the
            problem's own cost; the trained checkpoints record the options they were trained with.
        ensembles: train the encoders, the direct-learning networks and each ablation of the
            requested seeds and weights as one ensemble per method (:mod:`amorsyn.fit.ensemble`: each
            fit as it would be alone, in less time per fit when steps are overhead-bound);
            surrogates are always fitted alone, one per seed.
        nearest_neighbour_lookup: also report the plain nearest-neighbour lookup (the stored
            design of the nearest goal, no re-ranking) beside ``nearest-neighbour``.
        redraw_data: every seed also draws its own dataset (data seed ``data_seed + seed``; see
            :meth:`data_seed_for`), so the spread over seeds covers the data, the held-out goals
            and the training, not the training alone. The first seed's dataset is the shared one
            of ``redraw_data = false`` when ``seeds[0] == 0``. Not with ``ensembles`` (an
            ensemble trains its members on one dataset).
    """

    n_samples: int
    split: tuple[int, int, int]
    seeds: tuple[int, ...] = (0,)
    surrogate: TrainConfig = field(default_factory=TrainConfig)
    encoder: TrainConfig = field(default_factory=TrainConfig)
    direct: TrainConfig = field(default_factory=TrainConfig)
    reg_weights: tuple[float, ...] | None = None
    n_optimize: int | None = None
    n_optimize_batched: int | None = None
    optimize: dict[str, Any] = field(default_factory=lambda: {"gtol": 1e-7, "maxiter": None})
    ablations: dict[str, tuple[float, TrainConfig]] = field(default_factory=dict)
    n_true_optimize: int = 0
    data_seed: int = 0
    problem_options: dict[str, Any] = field(default_factory=dict)
    refinement: RefinementConfig | None = None
    refine_steps: int = 0
    refine_corrections: tuple[int, int] | None = None
    candidates: int = 0
    batched_optimize: bool = False
    encoder_options: dict[str, Any] = field(default_factory=dict)
    ensembles: bool = False
    nearest_neighbour_lookup: bool = False
    redraw_data: bool = False

    def __post_init__(self) -> None:
        if self.redraw_data and self.ensembles:
            raise ValueError("redraw_data trains every seed on its own dataset; ensembles share one: choose one")

    def data_seed_for(self, seed: int) -> int:
        """The data seed of network seed ``seed``: ``data_seed``, or ``data_seed + seed`` with ``redraw_data``."""
        return self.data_seed + seed if self.redraw_data else self.data_seed

    def data_seeds(self) -> tuple[int, ...]:
        """The data seeds of the preset's network seeds, each once, in seed order."""
        return tuple(dict.fromkeys(self.data_seed_for(s) for s in self.seeds))

    def error_bars(self) -> str:
        """What a ± over this preset's seeds covers, in words (said by every report)."""
        if self.redraw_data:
            return (
                "standard error over seeds that each redraw the dataset (and so the held-out test goals) "
                "and the network initialization and shuffling"
            )
        return (
            f"standard error over network seeds on one dataset (data seed {self.data_seed}): it covers "
            "the initialization and shuffling of training, not another draw of the data or the test goals, "
            "nor another machine's rounding"
        )

    def refine_variants(self) -> list[tuple[str, int, int]]:
        """The refine-after-amortize rows: (suffix of the start method's name, BFGS steps, corrections)."""
        rows = [(f"+bfgs{self.refine_steps}", self.refine_steps, 0)] if self.refine_steps else []
        if self.refine_corrections:
            rounds, steps = self.refine_corrections
            rows.append((f"+corrected{rounds}x{steps}", steps, rounds))
        return rows


EXTRA_SEEDS = ("all", "first")

STORED_DESIGNS = "stored-designs"
"""The ``method`` of an extra part judging the test split's own stored designs (the designs whose
realizations made the goals: the floor a point-set metric reaches on them)."""


@dataclass(frozen=True)
class ExtraPart:
    """A part a problem's report section reads beyond the method tables: one method, built like a
    row of the method table, judged by the true simulator on a named goal set at the preset's
    default weight. Its designs, true realizations and goals are kept beside its record
    (:meth:`amorsyn.store.rundir.RunDir.extra`), so the section reads them without simulating; it stays
    out of the method tables.

    Attributes:
        name: its file name (unique among the problem's extra parts for a preset).
        method: the row of the method table it is built like (``direct-optimization``, ``encoder``,
            ``encoder-refined+corrected4x10``, ...), or :data:`STORED_DESIGNS`.
        goals: the goal set: ``"test"`` (the evaluation goals of the test split) or a name the
            problem's ``goal_set`` knows (extruder-path: ``"shapes"``).
        n_goals: the first ``n_goals`` goals of the set (None: all of them).
        seeds: ``"all"`` (every seed of the preset) or ``"first"`` (the first seed only).
        objective: problem options of the problem the method is built with (its per-goal
            objective, e.g. ``{"objective": "do", "reg_weight": 6e-4}``); it is judged, as every
            part, by the preset's problem at the default weight.
        optimize: BFGS options on top of the preset's ``optimize``.
        variant: changes to the row it is built like (fields of :class:`amorsyn.pipeline.methods.Method`,
            e.g. ``{"start": "encoder", "refined_surrogate": False}``).
        best_of: names of extra parts of the first seed: this part takes the ``objective`` of the
            one whose designs scored best on the problem's primary metric (its own ``objective``
            entries on top), and waits until they are done.
    """

    name: str
    method: str
    goals: str = "test"
    n_goals: int | None = None
    seeds: str = "all"
    objective: dict[str, Any] = field(default_factory=dict)
    optimize: dict[str, Any] = field(default_factory=dict)
    variant: dict[str, Any] = field(default_factory=dict)
    best_of: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.seeds not in EXTRA_SEEDS:
            raise ValueError(
                f"extra part {self.name!r}: seeds must be one of {', '.join(EXTRA_SEEDS)}, not {self.seeds!r}"
            )
        if self.n_goals is not None and self.n_goals < 1:
            raise ValueError(f"extra part {self.name!r}: n_goals must be positive or None, got {self.n_goals}")
        if self.method == STORED_DESIGNS and self.goals != "test":
            raise ValueError(f"extra part {self.name!r}: stored designs exist for the test goals only")


ADDITIVE_SETTINGS = ("batched_optimize", "refine_corrections", "nearest_neighbour_lookup")
"""Preset fields that only add rows: switching them on keeps a directory's finished parts valid."""

RUNTIME_SETTINGS = ("device",)
"""TrainConfig fields that say where a fit runs, not what it is: never compared between records."""


# ---- records (preset.json) --------------------------------------------------------------------
def finite_or_null(obj: Any) -> Any:
    """NaN and infinities become None (null): strict JSON has no NaN."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_null(v) for v in obj]
    return obj


def as_record(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (dataclasses as dicts, tuples as lists)."""
    if is_dataclass(obj) and not isinstance(obj, type):
        obj = asdict(obj)
    return json.loads(json.dumps(finite_or_null(obj), default=str))


def with_defaults(record: Any, current: Any) -> Any:
    """An older record with the fields it predates filled in by their defaults.

    ``current`` is the dataclass the record was made from (as it is now); nested dataclasses are
    filled the same way, so adding a field with a default to any config keeps old directories valid.
    """
    if not (is_dataclass(current) and isinstance(record, dict)):
        return record
    filled = dict(record)
    for f in fields(current):
        if f.name in filled:
            filled[f.name] = with_defaults(filled[f.name], getattr(current, f.name))
        elif f.default is not MISSING:
            filled[f.name] = as_record(f.default)
        elif f.default_factory is not MISSING:
            filled[f.name] = as_record(f.default_factory())
    return filled


def without_runtime(record: Any) -> Any:
    """A record with the settings that say where a fit runs (:data:`RUNTIME_SETTINGS`) removed."""
    if isinstance(record, dict):
        return {k: without_runtime(v) for k, v in record.items() if k not in RUNTIME_SETTINGS}
    if isinstance(record, list):
        return [without_runtime(v) for v in record]
    return record


LATER_PRESET_FIELDS = {"redraw_data": False}
"""Preset fields added after schema 2 that a record leaves out at their default, so the
``preset.json`` of a preset that does not use them stays as it was written before them."""


def preset_record(settings: Preset, /, **identity: Any) -> dict[str, Any]:
    """The JSON record of a preset (``preset.json``), with identifying keys (problem, preset name)."""
    record = as_record({"schema": SCHEMA_VERSION, **identity, **asdict(settings)})
    for name, default in LATER_PRESET_FIELDS.items():
        if record.get(name) == default:
            del record[name]
    return record


def migrate_record(record: dict[str, Any], current: Preset) -> dict[str, Any]:
    """An old ``preset.json`` record as the current schema writes it (see :data:`SCHEMA_VERSION`)."""
    record = with_defaults(dict(record), current)
    record["schema"] = SCHEMA_VERSION
    for name, default in LATER_PRESET_FIELDS.items():
        if record.get(name) == default:
            del record[name]
    return record


def preset_from_record(record: dict[str, Any]) -> Preset:
    """The :class:`Preset` a ``preset.json`` record (of any schema version) or a TOML table describes."""
    return _build(Preset, {k: v for k, v in record.items() if k not in RECORD_IDENTITY}, "preset")


RECORD_IDENTITY = ("schema", "problem", "preset", "overrides")
"""Keys of a ``preset.json`` record that say what it belongs to, not how the preset runs."""


def _names(cls: type) -> set[str]:
    return {f.name for f in fields(cls)}


def _train_config(value: Any, where: str) -> TrainConfig:
    if isinstance(value, TrainConfig):
        return value
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table of training settings, got {value!r}")
    unknown = set(value) - _names(TrainConfig)
    if unknown:
        raise ValueError(f"{where} has unknown settings {', '.join(sorted(unknown))}")
    return TrainConfig(**value)


def _build(cls: type, values: dict[str, Any], where: str) -> Any:
    """A config dataclass from plain data (TOML or JSON), converting nested configs and tuples."""
    unknown = set(values) - _names(cls)
    if unknown:
        raise ValueError(f"{where} has unknown settings {', '.join(sorted(unknown))}")
    out: dict[str, Any] = {}
    for name, value in values.items():
        here = f"{where}.{name}"
        if name in ("surrogate", "encoder", "direct"):
            out[name] = _train_config(value, here)
        elif name == "refinement":
            out[name] = (
                None
                if value is None
                else (value if isinstance(value, RefinementConfig) else _build(RefinementConfig, value, here))
            )
        elif name == "ablations":
            out[name] = {key: _ablation(v, f"{here}.{key}") for key, v in value.items()}
        elif name == "optimize":
            # TOML has no null: an absent maxiter means "no iteration limit"
            out[name] = {"gtol": 1e-7, "maxiter": None, **value}
        elif name in ("split", "seeds", "reg_weights", "refine_corrections") and value is not None:
            out[name] = tuple(value)
        else:
            out[name] = value
    return cls(**out)


def _ablation(value: Any, where: str) -> tuple[float, TrainConfig]:
    """An ablation as a JSON record writes it, ``[weight, {settings}]``, or as a TOML table
    ``{reg_weight = W, epochs = ..., ...}``."""
    if isinstance(value, (list, tuple)) and len(value) == 2:
        return float(value[0]), _train_config(value[1], where)
    if isinstance(value, dict) and "reg_weight" in value:
        settings = {k: v for k, v in value.items() if k != "reg_weight"}
        return float(value["reg_weight"]), _train_config(settings, where)
    raise ValueError(f"{where} must give reg_weight and the training settings")


def load_presets(path: Path | str) -> dict[str, Preset]:
    """Presets by name from a TOML file: one table per preset.

    A table may start from another preset with ``base = "NAME"`` (defined earlier in the file)
    and change some of its settings; nested tables (``surrogate``, ``refinement``, ...) replace
    the base's whole setting.
    """
    path = Path(path)
    try:
        tables = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"cannot read presets from {path}: {e}") from None
    presets: dict[str, Preset] = {}
    for name, table in tables.items():
        table = dict(table)
        base = table.pop("base", None)
        if base is not None:
            if base not in presets:
                raise ValueError(f"{path}: preset {name!r} starts from {base!r}, which is not defined before it")
            table = {**asdict_shallow(presets[base]), **table}
        try:
            presets[name] = _build(Preset, table, name)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: preset {name!r}: {e}") from None
    return presets


def asdict_shallow(obj: Any) -> dict[str, Any]:
    """A dataclass's fields as a dict, nested dataclasses kept as they are."""
    return {f.name: getattr(obj, f.name) for f in fields(obj)}

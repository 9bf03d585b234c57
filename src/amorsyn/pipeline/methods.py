"""The method table: every row a reproduce run reports, by name, with what builds it and what it is.

A row's name is for people; what the code needs to know about a row (which network it trains,
which surrogate judges it, where it starts, how many BFGS steps and corrections follow) is in its
:class:`Method` entry, so nothing parses names. :func:`method_table` lists a preset's rows in
report order; :mod:`amorsyn.pipeline` builds and evaluates each one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Preset, TrainConfig

FAMILIES = ("encoder", "direct-learning", "direct-optimization", "true-optimization", "nearest-neighbour", "baseline")
"""Report order of the method families: the paper's method and its variants, the paper's baselines,
the physical reference, then model-free references."""


@dataclass(frozen=True)
class Method:
    """One row of a reproduce report.

    Attributes:
        name: the row's name in tables and part files.
        kind: how it is built: ``encoder``, ``direct-learning``, ``ablation`` (an extra encoder),
            ``candidates`` (a K-head encoder ranked by the surrogate), ``encoder-refined``
            (refinement rounds), ``direct-optimization`` (per-goal BFGS, one goal at a time),
            ``direct-optimization-batched`` (all goals' BFGS in one batch), ``refine-after``
            (BFGS steps and corrections from ``start``'s designs), ``nearest-neighbour``,
            ``nearest-lookup``, ``baseline`` (a problem's own model-free row) or
            ``true-optimization`` (BFGS through the true simulator's gradients).
        family: the report-order group (:data:`FAMILIES`).
        description: what the row is, in a sentence.
        trains: the schedule of the network the row trains itself, if any.
        reg_weight: the weight an ablation is trained and judged at (None: every weight of the grid).
        judged_by: the surrogate whose predictions are reported beside the true figures:
            ``seed`` (the seed's surrogate), ``refined`` (the refinement rounds' surrogate) or ``none``.
        refined_surrogate: the row goes through the refined surrogate (batched BFGS, refine-after).
        start: for ``refine-after``: the row whose designs the BFGS steps start from.
        steps, corrections: BFGS steps through the surrogate, and true-simulator corrections.
        candidates: heads of a K-head encoder.
        needs_network: the row needs a trained encoder or direct-learning network (else it can run
            while networks train).
        weight_shared: the row's designs depend on the weight only through the problem's
            optimization objective, so one weight's designs can serve another's.
        n_goals: test goals it is judged on (None: all).
        batched: the method handles a batch of goals at once (else it is timed goal by goal).
    """

    name: str
    kind: str
    family: str
    description: str
    trains: TrainConfig | None = None
    reg_weight: float | None = None
    judged_by: str = "seed"
    refined_surrogate: bool = False
    start: str | None = None
    steps: int = 0
    corrections: int = 0
    candidates: int = 0
    needs_network: bool = True
    weight_shared: bool = False
    n_goals: int | None = None
    batched: bool = True

    @property
    def rank(self) -> int:
        return FAMILIES.index(self.family)


def method_table(preset: Preset, baselines: tuple[str, ...] = ()) -> dict[str, Method]:
    """The rows of a preset, in the order they are run: name -> :class:`Method`.

    ``baselines``: names of the problem's own model-free rows (:class:`amorsyn.problem.protocols.Baselines`).
    True-optimization is not listed here: it runs on the first seed only, where the problem has
    exact gradients (:meth:`amorsyn.pipeline.Reproduction.true_optimization`).
    """
    n_batched = preset.n_optimize if preset.n_optimize_batched is None else preset.n_optimize_batched
    rows = [
        Method(
            "encoder",
            "encoder",
            "encoder",
            "the paper's method: an encoder trained through the frozen surrogate",
            trains=preset.encoder,
        ),
        Method(
            "direct-learning",
            "direct-learning",
            "direct-learning",
            "supervised goal -> design regression on the data",
            trains=preset.direct,
        ),
        Method(
            "direct-optimization",
            "direct-optimization",
            "direct-optimization",
            "per-goal BFGS through the surrogate",
            needs_network=False,
            weight_shared=True,
            n_goals=preset.n_optimize,
            batched=False,
        ),
        Method(
            "nearest-neighbour",
            "nearest-neighbour",
            "nearest-neighbour",
            "the stored design among the 16 nearest goals' of lowest cost on its stored realization",
            needs_network=False,
        ),
    ]
    if preset.nearest_neighbour_lookup:
        rows.append(
            Method(
                "nearest-lookup",
                "nearest-lookup",
                "nearest-neighbour",
                "the stored design of the nearest goal, no re-ranking",
                needs_network=False,
            )
        )
    if preset.batched_optimize:
        rows.append(
            Method(
                "direct-optimization-batched",
                "direct-optimization-batched",
                "direct-optimization",
                "per-goal BFGS through the surrogate, every goal's steps in one batch",
                needs_network=False,
                weight_shared=True,
                n_goals=n_batched,
            )
        )
    rows += [
        Method(name, "baseline", "baseline", "a model-free baseline of the problem", needs_network=False)
        for name in baselines
    ]
    base = "encoder"
    if preset.refinement:
        base = "encoder-refined"
        rows.append(
            Method(
                "encoder-refined",
                "encoder-refined",
                "encoder",
                f"the encoder after {preset.refinement.rounds} surrogate refinement round(s) on "
                "its own designs re-simulated",
                trains=preset.refinement.encoder,
                judged_by="refined",
            )
        )
        if preset.batched_optimize:
            rows.append(
                Method(
                    "direct-optimization-refined",
                    "direct-optimization-batched",
                    "direct-optimization",
                    "batched per-goal BFGS through the refined surrogate",
                    judged_by="refined",
                    refined_surrogate=True,
                    n_goals=n_batched,
                )
            )
    for suffix, steps, corrections in preset.refine_variants():
        what = (
            f"{corrections} round(s) of {steps} BFGS steps, each checked by the true simulator"
            if corrections
            else f"{steps} BFGS steps through the surrogate"
        )
        rows.append(
            Method(
                base + suffix,
                "refine-after",
                "encoder",
                f"{base}'s designs refined by {what}",
                judged_by="refined" if preset.refinement else "seed",
                refined_surrogate=bool(preset.refinement),
                start=base,
                steps=steps,
                corrections=corrections,
                batched=False,
            )
        )
    if preset.candidates > 1:
        rows.append(
            Method(
                f"{base}-candidates{preset.candidates}",
                "candidates",
                "encoder",
                f"a {preset.candidates}-head encoder, its best head by the surrogate's cost",
                trains=preset.encoder,
                judged_by="refined" if preset.refinement else "seed",
                refined_surrogate=bool(preset.refinement),
                candidates=preset.candidates,
            )
        )
    rows += [
        Method(name, "ablation", "encoder", f"an encoder variant ({_describe(config)})", trains=config, reg_weight=reg)
        for name, (reg, config) in preset.ablations.items()
    ]
    return {row.name: row for row in rows}


TRUE_OPTIMIZATION = Method(
    "true-optimization",
    "true-optimization",
    "true-optimization",
    "per-goal BFGS through the true simulator's exact gradients",
    judged_by="none",
    needs_network=False,
    batched=False,
)


def _describe(config: TrainConfig) -> str:
    arch = ", ".join(f"{k} {v}" for k, v in config.architecture.items())
    return arch or f"{config.epochs} epochs"


def ablation_weights(table: dict[str, Method]) -> dict[str, float]:
    """The weight each ablation row of ``table`` is trained and judged at, by name in table order."""
    weights = {}
    for name, row in table.items():
        if row.kind == "ablation":
            if row.reg_weight is None:
                raise ValueError(f"ablation row {name!r} has no weight")
            weights[name] = row.reg_weight
    return weights


def report_order(name: str, table: dict[str, Method]) -> tuple[int, str]:
    """Sort key of a row: its family's rank, then its name (rows no longer in the table last)."""
    row = table.get(name) or (TRUE_OPTIMIZATION if name == TRUE_OPTIMIZATION.name else None)
    return (row.rank if row is not None else len(FAMILIES), name)


@dataclass
class MethodSpec:
    """A built method: its goal -> design map, whether it batches, on how many test goals
    (None: all), and the surrogate whose predictions are reported beside the true metrics; for a
    K-candidate method, ``candidates`` gives all K ranked designs per goal ``(n, K, *design_shape)``
    so the part also records the best of K by the true simulator (r_K)."""

    synthesize: Callable[[np.ndarray], np.ndarray]
    batched: bool = True
    n_goals: int | None = None
    surrogate: Any = None
    timing_repeats: int = 50
    candidates: Callable[[np.ndarray], np.ndarray] | None = None

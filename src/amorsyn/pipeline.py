"""The paper's whole pipeline as resumable parts: data, surrogates, encoders, baselines, evaluation.

Layout of a reproduce directory::

    DIR/data/                                dataset shards (resumable)
    DIR/runs/seed-S/surrogate/               surrogate per seed (shared by every weight)
    DIR/runs/seed-S/reg-R/<method>/          encoder and direct-learning models
    DIR/parts/seed-S/reg-R/<method>.json     true-simulator evaluation of one method
    DIR/results.json, DIR/results.md, DIR/figures/

Every part is skipped when its output already exists, so rerunning the same command resumes,
and ``seeds`` / ``reg_weights`` filters split a long preset into jobs that aggregate at the end.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import data as datamod
from .data import Dataset, atomic_save_npy, atomic_write_text
from .evaluate import (BATCHED_OPTIMIZATION_TIMING_REPEATS, Evaluation, evaluate, judge, network_method,
                       optimization_method)
from .problem import AbstractProblem
from .config import (ADDITIVE_SETTINGS, TrainConfig, finite_or_null, migrate_record,
                     preset_record, without_runtime)
from .refine import refine_with_true_simulations, refined_method
from .runs import library_versions

METHODS = ("encoder", "direct-learning", "direct-optimization")
WEIGHT_SHARED_METHODS = ("direct-optimization", "direct-optimization-batched")
"""Methods whose designs depend on the weight only through ``problem.optimization_problem()``."""


@dataclass
class MethodSpec:
    """How to run one method: its goal -> design map, whether it batches, on how many test goals
    (None: all), and the surrogate whose predictions are reported beside the true metrics."""

    synthesize: Callable[[np.ndarray], np.ndarray]
    batched: bool = True
    n_goals: int | None = None
    surrogate: Any = None
    timing_repeats: int = 50


TRAINING_STATE = "training-state.pt"
"""Per-epoch resume file of a model being trained, beside where its checkpoint will be."""

ENSEMBLES = "ensembles"
"""Under DIR/runs/: each ensemble's resume file NAME.pt and its member list NAME.json."""

def _fmt_reg(r: float) -> str:
    return f"{r:g}"


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(finite_or_null(obj), indent=2, default=float))


class Reproduction:
    """One reproduce run of a registered problem with one of its presets, in directory ``out``.

    Args:
        problem_name: registry name or ``module:Class``.
        overrides: problem options that override the preset's (e.g. ``simulator``).
        workers: processes for simulation; several seeds also train in parallel processes.
        scheduler: Dask scheduler address for data generation and re-simulation.
    """

    def __init__(
        self,
        problem_name: str,
        preset_name: str,
        out: Path,
        *,
        overrides: dict[str, Any] | None = None,
        workers: int = 1,
        scheduler: str | None = None,
        progress: bool = True,
        log: Callable[[str], None] = print,
    ):
        from .registry import problem_class

        cls = problem_class(problem_name)
        if preset_name not in cls.presets:
            raise ValueError(f"{problem_name} has no preset {preset_name!r} (has: {', '.join(cls.presets)})")
        self.problem_name, self.preset_name, self.preset = problem_name, preset_name, cls.presets[preset_name]
        self.out = Path(out)
        self.overrides = dict(overrides or {})
        self.workers, self.scheduler, self.progress, self.log = workers, scheduler, progress, log
        self.default_reg = self.problem().reg_weight
        self.reg_weights = tuple(self.preset.reg_weights) if self.preset.reg_weights else (self.default_reg,)
        self._splits: tuple[Dataset, Dataset, Dataset] | None = None

    def problem(self, reg_weight: float | None = None, **extra: Any) -> AbstractProblem:
        from .registry import make_problem

        options = {**self.preset.problem_options, **self.overrides, **extra}
        if reg_weight is not None:
            options["reg_weight"] = reg_weight
        return make_problem(self.problem_name, **options)

    def encoder_problem(self, reg_weight: float) -> AbstractProblem:
        """The problem whose cost trains the encoders (the preset's ``encoder_options`` applied)."""
        return self.problem(reg_weight, **self.preset.encoder_options)

    # ---- parts ----------------------------------------------------------------------------------
    def check_preset(self) -> None:
        """Record the preset in ``out/preset.json``; refuse to mix parts made under another one."""
        record = preset_record(self.preset, problem=self.problem_name, preset=self.preset_name,
                               overrides=self.overrides)
        path = self.out / "preset.json"
        old = json.loads(path.read_text()) if path.exists() else None
        if old is not None:
            # a field added after the directory was made (to Preset or to a config inside it, such
            # as TrainConfig) counts as its default there; where a fit runs is not compared
            old = migrate_record(old, self.preset)
            mine, theirs = without_runtime(record), without_runtime(old)
            changed = sorted(k for k in set(theirs) | set(mine)
                             if k not in ADDITIVE_SETTINGS and theirs.get(k) != mine.get(k))
            if changed:
                raise ValueError(f"{self.out} was made with other settings ({', '.join(changed)} differ); "
                                 "use another --out")
        if old != record:
            _write_json(path, record)

    def generate(self) -> None:
        summary = datamod.generate(self.problem(), self.preset.n_samples, self.out / "data",
                                   seed=self.preset.data_seed, workers=self.workers,
                                   scheduler=self.scheduler, progress=self.progress)
        if summary["computed"]:
            self.log(f"data: {summary['computed']} samples in {summary['seconds']:.1f} s "
                     f"({summary['samples_per_second']:.0f}/s), {summary['failed']} failed")

    def splits(self) -> tuple[Dataset, Dataset, Dataset]:
        if self._splits is None:
            self._splits = datamod.load(self.out / "data").split(self.preset.split)
        return self._splits

    def _run_dir(self, seed: int, reg: float | None, method: str) -> Path:
        base = self.out / "runs" / f"seed-{seed}"
        return base / method if reg is None else base / f"reg-{_fmt_reg(reg)}" / method

    def part_file(self, seed: int, reg: float, method: str, kind: str = "json") -> Path:
        """A part's file: its evaluation (``json``) or an array beside it (``theta.npy``, ...)."""
        return self.out / "parts" / f"seed-{seed}" / f"reg-{_fmt_reg(reg)}" / f"{method}.{kind}"

    def train(self, problem: AbstractProblem, role: str, config: TrainConfig, run_dir: Path,
              surrogate: Any = None):
        from .runs import load_model
        from .train import fit_direct, fit_encoder, fit_surrogate

        if (run_dir / "model.pt").exists():
            return load_model(run_dir, problem)[0]
        train, val, _ = self.splits()
        # Long fits write their state after every epoch, so a killed run resumes mid-model.
        resume = run_dir / TRAINING_STATE
        if role == "surrogate":
            fit = fit_surrogate(problem, train, val, config, progress=self.progress, checkpoint=resume)
        elif role == "encoder":
            fit = fit_encoder(problem, surrogate, train, val, config, progress=self.progress, checkpoint=resume)
        else:
            fit = fit_direct(problem, train, val, config, progress=self.progress, checkpoint=resume)
        _save_fit(run_dir, fit, problem, role, config, surrogate if role == "encoder" else None)
        resume.unlink(missing_ok=True)
        return fit.model

    def surrogate(self, seed: int):
        cfg = self.preset.surrogate.replace(seed=seed)
        return self.train(self.problem(), "surrogate", cfg, self._run_dir(seed, None, "surrogate"))

    def evaluate_part(self, seed: int, reg: float, method: str, make: Callable[[], MethodSpec]) -> dict:
        """Evaluate one method once; its JSON (and designs, per-goal costs) make the part resumable."""
        path = self.part_file(seed, reg, method)
        if path.exists():
            return json.loads(path.read_text())
        spec = make()
        problem = self.problem(reg)
        goals = problem.evaluation_goals(self.splits()[2])[: spec.n_goals]
        source = self.designs_shared_with(reg, method)
        if source is None:
            result: Evaluation = evaluate(problem, spec.synthesize, goals, batched=spec.batched,
                                          workers=self.workers, scheduler=self.scheduler, surrogate=spec.surrogate,
                                          progress=self.progress, timing_repeats=spec.timing_repeats)
            shared = {}
        else:  # the same designs (and their timing) as at weight `source`, judged at this weight
            designs = self.part_file(seed, source, method, "theta.npy")
            if not designs.exists():  # a finished part whose designs were not kept (a fresh clone): remake it
                self.part_file(seed, source, method).unlink(missing_ok=True)
            made = self.evaluate_part(seed, source, method, self.part_maker(seed, source, method, spec.surrogate))
            theta = np.load(designs)
            result = judge(problem, theta, goals, made["seconds_per_design"], made["designs_per_second"],
                           workers=self.workers, scheduler=self.scheduler, surrogate=spec.surrogate)
            shared = {"designs_from_reg_weight": source}
        summary = {"method": method, "seed": seed, "reg_weight": reg, "n_goals": len(goals),
                   **shared, **result.summary(), "versions": library_versions()}
        atomic_save_npy(self.part_file(seed, reg, method, "theta.npy"), result.theta)
        if result.true_cost is not None:
            atomic_save_npy(self.part_file(seed, reg, method, "true_cost.npy"), result.true_cost)
        if result.surrogate_cost is not None:
            atomic_save_npy(self.part_file(seed, reg, method, "surrogate_cost.npy"), result.surrogate_cost)
        _write_json(path, summary)  # last: its existence marks the part done
        self.log(f"seed {seed} reg {_fmt_reg(reg)} {method}: "
                 + ", ".join(f"{k}={v:.4g}" for k, v in result.metrics.items())
                 + f", {result.seconds_per_design:.2e} s/design")
        return summary

    def designs_shared_with(self, reg: float, method: str) -> float | None:
        """The first weight of the grid whose ``method`` part makes the same designs as at ``reg``,
        if it is another one. Per-goal optimization through the seed's surrogate sees the weight
        only through its objective; where that ignores it (extruder-path's L_do has its own
        lambda_do) one weight's BFGS runs serve the whole grid instead of repeating identically."""
        if method not in WEIGHT_SHARED_METHODS:
            return None
        objective = self.problem(reg).optimization_problem().config()
        for other in self.reg_weights:
            if math.isclose(other, reg):
                return None
            if self.problem(other).optimization_problem().config() == objective:
                return other
        return None

    def network_free_methods(self) -> set[str]:
        """Methods whose parts need no trained encoder or direct-learning network."""
        return {"direct-optimization", "direct-optimization-batched", "nearest-neighbour",
                *self.problem().baselines()}

    def run_seed(self, seed: int, reg_filter: Sequence[float] | None = None) -> None:
        """Every method of the preset for one network seed, skipping finished parts."""
        surrogate = self.surrogate(seed)
        for _, reg, name in self.part_keys([seed], reg_filter):
            self.evaluate_part(seed, reg, name, self.part_maker(seed, reg, name, surrogate))
        if self.preset.n_true_optimize and seed == self.preset.seeds[0]:
            self.true_optimization(reg_filter)

    def part_keys(self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None
              ) -> list[tuple[int, float, str]]:
        """(seed, weight, method) of every part of the preset (true-optimization aside), in report order."""
        out = []
        for seed in seeds:
            for reg in self._wanted_weights(reg_filter):
                out += [(seed, reg, name) for name in self.methods(seed, reg, None)]
            out += [(seed, reg, name) for name, (reg, _) in self.preset.ablations.items()
                    if _wanted(reg, reg_filter)]
        return out

    def part_maker(self, seed: int, reg: float, name: str, surrogate: Any = None) -> Callable[[], MethodSpec]:
        """The lazy MethodSpec of one part: a method of :meth:`methods` or an ablation."""
        surrogate = self.surrogate(seed) if surrogate is None else surrogate
        if name in self.preset.ablations:
            def ablation(cfg: TrainConfig = self.preset.ablations[name][1].replace(seed=seed)) -> MethodSpec:
                model = self.train(self.encoder_problem(reg), "encoder", cfg, self._run_dir(seed, reg, name),
                                   surrogate)
                return MethodSpec(network_method(model), surrogate=surrogate)

            return ablation
        return self.methods(seed, reg, surrogate)[name]

    def methods(self, seed: int, reg: float, surrogate: Any) -> dict[str, Callable[[], MethodSpec]]:
        """The preset's methods at one weight, in report order, each as a lazy MethodSpec."""
        from .evaluate import candidates_method, nearest_neighbour_method

        preset, problem, training = self.preset, self.problem(reg), self.encoder_problem(reg)
        n_batched = preset.n_optimize if preset.n_optimize_batched is None else preset.n_optimize_batched

        def encoder() -> MethodSpec:
            model = self.train(training, "encoder", preset.encoder.replace(seed=seed),
                               self._run_dir(seed, reg, "encoder"), surrogate)
            return MethodSpec(network_method(model), surrogate=surrogate)

        def direct() -> MethodSpec:
            model = self.train(problem, "direct-learning", preset.direct.replace(seed=seed),
                               self._run_dir(seed, reg, "direct-learning"))
            return MethodSpec(network_method(model), surrogate=surrogate)

        def optimization() -> MethodSpec:
            return MethodSpec(optimization_method(problem, surrogate, **preset.optimize),
                              batched=False, n_goals=preset.n_optimize, surrogate=surrogate)

        def batched_optimization(through: Any = surrogate) -> MethodSpec:
            return MethodSpec(optimization_method(problem, through, batched=True, **preset.optimize),
                              n_goals=n_batched, surrogate=through,
                              timing_repeats=BATCHED_OPTIMIZATION_TIMING_REPEATS)

        def lookup() -> MethodSpec:
            return MethodSpec(nearest_neighbour_method(problem, self.splits()[0]), surrogate=surrogate)

        out: dict[str, Callable[[], MethodSpec]] = {
            "encoder": encoder, "direct-learning": direct, "direct-optimization": optimization,
            "nearest-neighbour": lookup,
        }
        if preset.batched_optimize:
            out["direct-optimization-batched"] = batched_optimization
        for name, baseline in problem.baselines().items():
            out[name] = lambda baseline=baseline: MethodSpec(baseline, surrogate=surrogate)
        # the best surrogate this preset trains: the refined one when refinement rounds are on
        base = "encoder-refined" if preset.refinement else "encoder"

        def models() -> tuple[Any, Any]:
            if preset.refinement:
                return self.refined(seed, reg, surrogate)
            return surrogate, encoder().synthesize

        if preset.refinement:
            def refined() -> MethodSpec:
                sur, enc = self.refined(seed, reg, surrogate)
                return MethodSpec(network_method(enc), surrogate=sur)

            out["encoder-refined"] = refined
            if preset.batched_optimize:
                # surrogate refinement offered to direct-optimization: the same batched BFGS through
                # the refined surrogate (its rounds re-simulated the encoder's designs)
                out["direct-optimization-refined"] = lambda: batched_optimization(
                    self.refined(seed, reg, surrogate)[0])
        def from_encoder(steps: int, corrections: int = 0) -> Callable[[], MethodSpec]:
            def make() -> MethodSpec:
                sur, enc = models()
                start = network_method(enc) if preset.refinement else enc
                return MethodSpec(refined_method(problem, start, sur, steps, corrections=corrections),
                                  batched=False, surrogate=sur)

            return make

        for suffix, steps, corrections in preset.refine_variants():
            out[base + suffix] = from_encoder(steps, corrections)
        if preset.candidates > 1:
            def candidates() -> MethodSpec:
                sur = self.refined(seed, reg, surrogate)[0] if preset.refinement else surrogate
                model = self.train_candidates(training, seed, reg, sur)
                return MethodSpec(candidates_method(problem, model, sur), surrogate=sur)

            out[f"{base}-candidates{preset.candidates}"] = candidates
        return out

    def train_candidates(self, problem: AbstractProblem, seed: int, reg: float, surrogate: Any):
        from .candidates import fit_candidates
        from .runs import load_model, save_model

        k = self.preset.candidates
        run_dir = self._run_dir(seed, reg, f"encoder-candidates{k}")
        if (run_dir / "model.pt").exists():
            return load_model(run_dir, problem)[0]
        train, val, _ = self.splits()
        cfg = self.preset.encoder.replace(seed=seed)
        fit = fit_candidates(problem, surrogate, train, val, cfg, k=k, progress=self.progress)
        save_model(run_dir, fit.model, problem=problem, role="encoder", train_config=cfg.to_dict(),
                   architecture={**cfg.architecture, "candidates": k},
                   history={**fit.history, "best_epoch": fit.best_epoch, "seconds": fit.seconds},
                   companion=surrogate)
        return fit.model

    def refined(self, seed: int, reg: float, surrogate: Any):
        """(surrogate, encoder) after the preset's refinement rounds, trained once and then loaded."""
        from .runs import load_model, save_model

        run_dir = self._run_dir(seed, reg, "encoder-refined")
        problem = self.encoder_problem(reg)
        if (run_dir / "model.pt").exists():
            return load_model(run_dir / "surrogate", problem)[0], load_model(run_dir, problem)[0]
        config = self.preset.refinement
        encoder = self.train(problem, "encoder", self.preset.encoder.replace(seed=seed),
                             self._run_dir(seed, reg, "encoder"), surrogate)
        train, val, _ = self.splits()
        new_surrogate, new_encoder, reports = refine_with_true_simulations(
            problem, surrogate, encoder, train, val, config, seed=seed, workers=self.workers,
            scheduler=self.scheduler, progress=self.progress, log=self.log)
        history = {"rounds": [r.to_dict() for r in reports]}
        save_model(run_dir / "surrogate", new_surrogate, problem=problem, role="surrogate",
                   train_config=config.surrogate.to_dict(), history=history)
        save_model(run_dir, new_encoder, problem=problem, role="encoder", train_config=config.encoder.to_dict(),
                   history=history)
        return new_surrogate, new_encoder

    def true_optimization(self, reg_filter: Sequence[float] | None = None) -> None:
        """The physical reference: BFGS through the true simulator, where the problem has gradients."""
        for reg in self._wanted_weights(reg_filter):
            problem = self.problem(reg)
            realize = problem.true_realization_model()
            if realize is None:
                return

            def make(problem=problem, realize=realize) -> MethodSpec:
                return MethodSpec(optimization_method(problem, realize, **self.preset.optimize),
                                  batched=False, n_goals=self.preset.n_true_optimize)

            self.evaluate_part(self.preset.seeds[0], reg, "true-optimization", make)

    # ---- ensembles ------------------------------------------------------------------------------
    def _wanted_weights(self, reg_filter: Sequence[float] | None) -> list[float]:
        return [r for r in self.reg_weights if _wanted(r, reg_filter)]

    def ensemble_groups(self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None
                        ) -> list[tuple[str, list[tuple[int, float]]]]:
        """(method, [(seed, weight)]) of every network still to train, one group per method."""
        pairs: dict[str, list[tuple[int, float]]] = {"direct-learning": [], "encoder": []}
        for name, (reg, _) in self.preset.ablations.items():
            pairs[name] = [] if _wanted(reg, reg_filter) else None
        for seed in seeds:
            for method in pairs:
                if pairs[method] is None:
                    continue
                regs = [self.preset.ablations[method][0]] if method in self.preset.ablations else \
                    self._wanted_weights(reg_filter)
                for reg in regs:
                    if not ((self._run_dir(seed, reg, method) / "model.pt").exists()
                            or self.part_file(seed, reg, method).exists()):
                        pairs[method].append((seed, reg))
        return [(method, keys) for method, keys in pairs.items() if keys]

    def _ensemble_name(self, method: str, keys: Sequence[tuple[int, float]]) -> str:
        return method + "".join(f"-s{seed}r{_fmt_reg(reg)}" for seed, reg in keys)

    def train_ensemble(self, method: str, keys: Sequence[tuple[int, float]]) -> None:
        """Fit the networks of one method at these (seed, weight) pairs as one ensemble; save each
        where :meth:`train` would have saved it (so the evaluation parts load it)."""
        from .ensemble import Member, fit_ensemble

        preset = self.preset
        members, roles = [], set()
        for seed, reg in keys:
            if method == "direct-learning":
                role, problem, config, surrogate = method, self.problem(reg), preset.direct, None
            else:
                config = preset.ablations[method][1] if method in preset.ablations else preset.encoder
                role, problem, surrogate = "encoder", self.encoder_problem(reg), self.surrogate(seed)
            members.append(Member(problem, config.replace(seed=seed), surrogate))
            roles.add(role)
        (role,) = roles
        name = self._ensemble_name(method, keys)
        where = self.out / "runs" / ENSEMBLES
        _write_json(where / f"{name}.json", {"method": method, "epochs": members[0].config.epochs, "members": [
            self._run_dir(seed, reg, method).relative_to(self.out).as_posix() for seed, reg in keys]})
        train, val, _ = self.splits()
        self.log(f"training {len(members)} {method} networks as one ensemble ({name})")
        fits = fit_ensemble(role, members, train, val, progress=self.progress, checkpoint=where / f"{name}.pt")
        for (seed, reg), member, fit in zip(keys, members, fits):
            _save_fit(self._run_dir(seed, reg, method), fit, member.problem, role, member.config,
                      member.surrogate, ensemble=name)
        (where / f"{name}.pt").unlink(missing_ok=True)
        (where / f"{name}.json").unlink(missing_ok=True)

    def train_ensembles(self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None) -> None:
        """Every network the requested parts still need: missing surrogates (lone fits, one per
        seed), then one ensemble per method. With several workers these run in parallel processes;
        each finished ensemble's parts are evaluated next, and the parts that need no trained
        network (per-goal optimization, lookups, true-optimization) fill the cores meanwhile, so
        no core idles and no finished network waits behind hours of per-goal optimization."""
        missing = [s for s in seeds if not (self._run_dir(s, None, "surrogate") / "model.pt").exists()]
        self._run_jobs([("surrogate", seed) for seed in missing])
        jobs: list[tuple] = [("ensemble", method, tuple(keys)) for method, keys in self.ensemble_groups(seeds, reg_filter)]
        if self.workers > 1 and jobs:
            free = self.network_free_methods()
            jobs += [("part", seed, reg, name) for seed, reg, name in self.part_keys(seeds, reg_filter)
                     if name in free and not self.part_file(seed, reg, name).exists()]
            if self.preset.n_true_optimize and self.preset.seeds[0] in seeds:
                jobs += [("true-optimization", reg) for reg in self._wanted_weights(reg_filter)
                         if not self.part_file(self.preset.seeds[0], reg, "true-optimization").exists()]
        self._run_jobs(jobs)

    @staticmethod
    def follow_ups(job: tuple) -> list[tuple]:
        """Jobs a finished job makes ready: an ensemble's evaluation parts, one per member."""
        if job[0] != "ensemble":
            return []
        _, method, keys = job
        return [("part", seed, reg, method) for seed, reg in keys]

    def run_job(self, job: tuple) -> None:
        """One unit of work: ``("surrogate", seed)``, ``("ensemble", method, keys)``, ``("part",
        seed, weight, method)``, ``("true-optimization", weight)`` or ``("seed", seed, reg_filter)``
        (every remaining part of one seed)."""
        kind, *args = job
        if kind == "seed":
            self.run_seed(*args)
        elif kind == "surrogate":
            self.surrogate(*args)
        elif kind == "ensemble":
            self.train_ensemble(*args)
        elif kind == "part":
            seed, reg, name = args
            self.evaluate_part(seed, reg, name, self.part_maker(seed, reg, name))
        elif kind == "true-optimization":
            self.true_optimization(args)
        else:
            raise ValueError(f"unknown job {kind!r}")

    def _run_jobs(self, jobs: list[tuple]) -> None:
        """Run jobs (each followed by its :meth:`follow_ups`, which go first in the queue), in up to
        ``workers`` processes."""
        queue = list(jobs)
        if self.workers <= 1 or len(queue) <= 1:
            while queue:
                job = queue.pop(0)
                self.run_job(job)
                queue[:0] = self.follow_ups(job)
            return
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        # our own queue rather than the pool's: follow-ups must overtake jobs submitted earlier
        args = (self.problem_name, self.preset_name, str(self.out), self.overrides)
        with ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn")) as pool:
            running: dict[Any, tuple] = {}
            while queue or running:
                while queue and len(running) < self.workers:
                    job = queue.pop(0)
                    running[pool.submit(_pipeline_job, *args, job)] = job
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    future.result()
                    queue[:0] = self.follow_ups(running.pop(future))

    def _ensemble_progress(self) -> dict[str, dict[str, int]]:
        """Run directory (relative) -> {epoch, epochs} of every member of an ensemble in training."""
        import torch

        progress: dict[str, dict[str, int]] = {}
        for record in sorted((self.out / "runs" / ENSEMBLES).glob("*.json")):
            info = json.loads(record.read_text())
            state = record.with_suffix(".pt")
            if not state.exists():  # started, no epoch finished yet
                continue
            epoch = int(torch.load(state, map_location="cpu", weights_only=False)["epoch"])
            for member in info["members"]:
                progress[member] = {"epoch": epoch, "epochs": int(info["epochs"])}
        return progress

    # ---- progress -------------------------------------------------------------------------------
    def status(self) -> list[dict[str, Any]]:
        """Every part of the preset and where it stands, read from the directory without changing it.

        One row per seed's surrogate and per (seed, weight, method): ``state`` is ``done`` (with the
        primary metric), ``training`` (with ``epoch`` / ``epochs`` of the model being fitted),
        ``trained`` (model saved, evaluation pending) or ``to do``.
        """
        import torch

        from .runs import MODEL_FILE

        metric = self.problem().primary_metric[0]
        preset = self.preset
        has_true_optimization = bool(preset.n_true_optimize) and self.problem().true_realization_model() is not None

        in_ensembles = self._ensemble_progress()

        def model_state(run_dir: Path, epochs: int) -> dict[str, Any]:
            if (run_dir / MODEL_FILE).exists():
                return {"state": "trained"}
            if (run_dir / TRAINING_STATE).exists():
                saved = torch.load(run_dir / TRAINING_STATE, map_location="cpu", weights_only=False)
                return {"state": "training", "epoch": int(saved["epoch"]), "epochs": epochs}
            if run_dir.relative_to(self.out).as_posix() in in_ensembles:
                return {"state": "training", **in_ensembles[run_dir.relative_to(self.out).as_posix()]}
            return {"state": "to do"}

        # the schedule of each part's own network (for its epoch count), where it trains one
        trained_by: dict[str, TrainConfig] = {"encoder": preset.encoder, "direct-learning": preset.direct,
                                              **{name: cfg for name, (_, cfg) in preset.ablations.items()}}
        if preset.refinement:
            trained_by["encoder-refined"] = preset.refinement.encoder
        rows: list[dict[str, Any]] = []
        for seed in preset.seeds:
            rows.append({"seed": seed, "reg_weight": None, "method": "surrogate",
                         **model_state(self._run_dir(seed, None, "surrogate"), preset.surrogate.epochs)})
            parts = [(reg, name, trained_by.get(name)) for _, reg, name in self.part_keys([seed])]
            if has_true_optimization and seed == preset.seeds[0]:
                parts += [(reg, "true-optimization", None) for reg in self.reg_weights]
            for reg, name, config in sorted(parts, key=lambda part: part[0]):  # stable: report order per weight
                row: dict[str, Any] = {"seed": seed, "reg_weight": reg, "method": name}
                part = self.part_file(seed, reg, name)
                if part.exists():
                    row.update(state="done", metric=metric, value=json.loads(part.read_text())["metrics"].get(metric))
                elif config is not None:
                    row.update(model_state(self._run_dir(seed, reg, name), config.epochs))
                else:
                    row["state"] = "to do"
                rows.append(row)
        return rows

    # ---- aggregation ----------------------------------------------------------------------------
    def parts(self) -> list[dict]:
        root = self.out / "parts"
        return [json.loads(p.read_text()) for p in sorted(root.glob("seed-*/reg-*/*.json"))] if root.exists() else []

    def aggregate(self) -> dict[str, Any]:
        problem = self.problem()
        parts = self.parts()
        table: dict[str, dict[str, dict[str, Any]]] = {}
        for reg in self.reg_weights:
            key = _fmt_reg(reg)
            by_method: dict[str, list[dict]] = {}
            for p in parts:
                if math.isclose(p["reg_weight"], reg):
                    by_method.setdefault(p["method"], []).append(p)
            table[key] = {m: _mean_over_seeds(by_method[m]) for m in sorted(by_method, key=_method_order)}
            for method, gap in self._amortization_gaps(reg).items():
                table[key][method]["amortization_gap"] = gap
        default = table.get(_fmt_reg(self.default_reg), {})
        results = {
            "problem": self.problem_name,
            "preset": self.preset_name,
            "reg_weight": self.default_reg,
            "methods": default,
            "tables": {"by_reg_weight": table},
            "n_test_goals": len(self.splits()[2]) if (self.out / "data").exists() else 0,
            "primary_metric": list(problem.primary_metric),
        }
        _write_json(self.out / "results.json", results)
        from .report import write_report

        write_report(self, problem, results)
        return results

    def _amortization_gaps(self, reg: float) -> dict[str, float]:
        """Mean over seeds of (method's surrogate cost - direct-optimization's) on the same goals.

        Only methods judged by the same (unrefined) surrogate as direct-optimization are comparable,
        and only when direct-optimization minimizes the training cost itself.
        """
        problem = self.problem(reg)
        if problem.optimization_problem() is not problem:
            return {}  # per-goal optimization minimizes another objective: no optimum of L_g to compare
        gaps: dict[str, list[float]] = {}
        for seed in self.preset.seeds:
            do_path = self.part_file(seed, reg, "direct-optimization", "surrogate_cost.npy")
            if not do_path.exists():
                continue
            optimum = np.load(do_path)
            for path in do_path.parent.glob("*.surrogate_cost.npy"):
                method = path.name.removesuffix(".surrogate_cost.npy")
                if method == "direct-optimization" or "refined" in method:
                    continue
                cost = np.load(path)[: len(optimum)]
                gaps.setdefault(method, []).append(float(np.mean(cost - optimum[: len(cost)])))
        return {m: float(np.mean(v)) for m, v in gaps.items()}

    def run(self, seeds: Sequence[int] | None = None, reg_weights: Sequence[float] | None = None,
            aggregate: bool = True) -> dict[str, Any] | None:
        self.check_preset()
        self.generate()
        todo = [s for s in self.preset.seeds if seeds is None or s in seeds]
        if self.preset.ensembles:
            self.train_ensembles(todo, reg_weights)
        self._run_jobs([("seed", seed, reg_weights) for seed in todo])  # seeds in parallel processes
        return self.aggregate() if aggregate else None


def _wanted(reg: float, reg_filter: Sequence[float] | None) -> bool:
    return reg_filter is None or any(math.isclose(reg, f) for f in reg_filter)


def _method_order(method: str) -> tuple[int, str]:
    """Report order: the paper's method and its variants, the paper's baselines, then references."""
    ranks = ["encoder", "direct-learning", "direct-optimization", "true-optimization", "nearest-neighbour",
             "no-planning"]
    head = method if method in ranks else next((r for r in ("encoder", "direct-optimization")
                                                if method.startswith(r)), "")
    return (ranks.index(head) if head in ranks else len(ranks), method)


def _mean_over_seeds(parts: list[dict]) -> dict[str, Any]:
    """Mean and standard error over seeds of every metric and timing."""
    from .report import mean_and_se

    def stats(values: list[float]) -> tuple[float, float]:
        mean, se = mean_and_se(values)
        return float(mean), float(se)

    metrics = {}
    metrics_se = {}
    for name in parts[0]["metrics"]:
        metrics[name], metrics_se[name] = stats([p["metrics"][name] for p in parts if name in p["metrics"]])
    spd, _ = stats([p["seconds_per_design"] for p in parts])
    dps, _ = stats([p["designs_per_second"] for p in parts])
    out = {"metrics": metrics, "metrics_se": metrics_se, "seconds_per_design": spd,
           "designs_per_second": dps, "seeds": sorted(p["seed"] for p in parts),
           "n_goals": parts[0]["n_goals"]}
    if all("surrogate_metrics" in p for p in parts):
        out["surrogate_metrics"] = {name: stats([p["surrogate_metrics"][name] for p in parts])[0]
                                    for name in parts[0]["surrogate_metrics"]}
        out["surrogate_cost"] = stats([p["surrogate_cost"] for p in parts])[0]
    if all(p.get("true_cost") is not None for p in parts):
        out["true_cost"] = stats([p["true_cost"] for p in parts])[0]
    return out


def _save_fit(run_dir: Path, fit: Any, problem: AbstractProblem, role: str, config: TrainConfig,
              companion: Any = None, **history: Any) -> None:
    """Save a fitted model where its parts load it, with its schedule and history."""
    from .runs import save_model

    save_model(run_dir, fit.model, problem=problem, role=role, train_config=config.to_dict(),
               architecture=config.architecture,
               history={**fit.history, "best_epoch": fit.best_epoch, "seconds": fit.seconds, **history},
               companion=companion)


def _pipeline_job(problem_name: str, preset_name: str, out: str, overrides: dict[str, Any], job: tuple) -> None:
    """One job of :meth:`Reproduction.run_job` in its own process (one thread; simulations in this process)."""
    import torch

    torch.set_num_threads(1)
    Reproduction(problem_name, preset_name, Path(out), overrides=overrides, progress=False,
                 log=lambda m: print(m, flush=True)).run_job(job)

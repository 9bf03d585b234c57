"""One reproduce run: data, surrogates, every method of the preset, each judged by the true simulator.

Every part is skipped when its output already exists (:class:`~amorsyn.store.rundir.RunDir` says where),
so rerunning the same command resumes, and ``seeds`` / ``reg_weights`` filters split a long preset
into jobs that aggregate at the end.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ADDITIVE_SETTINGS, finite_or_null, migrate_record, preset_record, without_runtime
from ..data import dataset as datamod
from ..data import generation
from ..data.dataset import Dataset
from ..data.files import atomic_save_npy, atomic_write_text
from ..judge.evaluation import Evaluation, best_of_k, evaluate, judge, optimization_method
from ..judge.exploitation import SURROGATE_ROUTE_KINDS, exploitation
from ..problem.base import AbstractProblem
from ..problem.protocols import baselines, evaluation_goals, optimization_problem, true_realization_model
from ..problem.registry import make_problem, problem_class
from ..store.environment import environment, library_versions
from ..store.rundir import RunDir, format_weight
from . import aggregate as agg
from .ensembles import EnsembleTraining
from .extras import ExtraPartRuns
from .jobs import EvaluatePart, Job, RunSeed, TrainEnsemble, TrainSurrogate, TrueOptimization, run_jobs
from .methods import TRUE_OPTIMIZATION, Method, MethodSpec, ablation_weights, method_table
from .networks import NetworkBuilding
from .report import write_report
from .status import status


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(finite_or_null(obj), indent=2, default=float))


def _wanted(reg: float, reg_filter: Sequence[float] | None) -> bool:
    return reg_filter is None or any(math.isclose(reg, f) for f in reg_filter)


class Reproduction(NetworkBuilding, EnsembleTraining, ExtraPartRuns):
    """One reproduce run of a registered problem with one of its presets, in directory ``out``.

    Args:
        problem_name: registry name or ``module:Class``.
        overrides: problem options that override the preset's (e.g. ``simulator``).
        workers: processes for simulation; several seeds also train in parallel processes.
        scheduler: Dask scheduler address for data generation and re-simulation.
        device: torch device the networks train on (not part of the preset: parts trained on any
            device belong to the same directory).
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
        device: str = "cpu",
        log: Callable[[str], None] = print,
    ):

        cls = problem_class(problem_name)
        if preset_name not in cls.presets:
            raise ValueError(f"{problem_name} has no preset {preset_name!r} (has: {', '.join(cls.presets)})")
        self.problem_name, self.preset_name, self.preset = problem_name, preset_name, cls.presets[preset_name]
        self.out = Path(out)
        self.runs = RunDir(self.out)
        self.overrides = dict(overrides or {})
        self.workers, self.scheduler, self.progress, self.log = workers, scheduler, progress, log
        self.device = device
        self.default_reg = self.problem().reg_weight
        self.reg_weights = tuple(self.preset.reg_weights) if self.preset.reg_weights else (self.default_reg,)
        self._splits: dict[Path, tuple[Dataset, Dataset, Dataset]] = {}
        self.split = {"sizes": list(self.preset.split)}
        """The data split every network of the directory trains on, as its run records it
        (:mod:`amorsyn.data.splits`), so ``amorsyn evaluate --model`` judges on the same test rows."""

    def problem(self, reg_weight: float | None = None, **extra: Any) -> AbstractProblem:

        options = {**self.preset.problem_options, **self.overrides, **extra}
        if reg_weight is not None:
            options["reg_weight"] = reg_weight
        return make_problem(self.problem_name, **options)

    def encoder_problem(self, reg_weight: float) -> AbstractProblem:
        """The problem whose cost trains the encoders (the preset's ``encoder_options`` applied)."""
        return self.problem(reg_weight, **self.preset.encoder_options)

    def method_table(self) -> dict[str, Method]:
        return method_table(self.preset, tuple(baselines(self.problem())))

    def check_filters(self, seeds: Sequence[int] | None, reg_weights: Sequence[float] | None) -> None:
        """Refuse seeds and weights the preset does not have (they would silently run nothing)."""
        for seed in seeds or ():
            if seed not in self.preset.seeds:
                raise ValueError(
                    f"seed {seed} is not one of preset {self.preset_name!r}'s seeds "
                    f"({', '.join(map(str, self.preset.seeds))})"
                )
        for reg in reg_weights or ():
            if not _wanted(reg, self.reg_weights):
                raise ValueError(
                    f"weight {reg:g} is not one of preset {self.preset_name!r}'s weights "
                    f"({', '.join(map(format_weight, self.reg_weights))})"
                )

    # ---- setup ----------------------------------------------------------------------------------
    def check_preset(self) -> None:
        """Record the preset in ``preset.json``; refuse to mix parts made under another one."""
        record = preset_record(
            self.preset, problem=self.problem_name, preset=self.preset_name, overrides=self.overrides
        )
        path = self.runs.preset_file
        written = json.loads(path.read_text()) if path.exists() else None
        if written is not None:
            # a field added after the directory was made (to Preset or to a config inside it, such
            # as TrainConfig) counts as its default there; where a fit runs is not compared
            old = migrate_record(written, self.preset)
            mine, theirs = without_runtime(migrate_record(record, self.preset)), without_runtime(old)
            changed = sorted(
                k for k in set(theirs) | set(mine) if k not in ADDITIVE_SETTINGS and theirs.get(k) != mine.get(k)
            )
            if changed:
                raise ValueError(
                    f"{self.out} was made with other settings ({', '.join(changed)} differ); use another --out"
                )
        if written != record:
            write_json(path, record)

    def data_dir(self, seed: int | None = None) -> Path:
        """The dataset of network seed ``seed`` (None: the first seed's). The preset's own data
        seed lives in ``data/``; with ``redraw_data`` another seed's in ``data-seed-K/`` (K its data seed)."""
        data_seed = self.preset.data_seed_for(self.preset.seeds[0] if seed is None else seed)
        return self.runs.data if data_seed == self.preset.data_seed else self.runs.root / f"data-seed-{data_seed}"

    def generate(self, seeds: Sequence[int] | None = None) -> None:
        """The datasets of ``seeds`` (None: every seed of the preset), each generated once."""
        dirs = {self.data_dir(s): self.preset.data_seed_for(s) for s in (seeds or self.preset.seeds)}
        for out, data_seed in dirs.items():
            summary = generation.generate(
                self.problem(),
                self.preset.n_samples,
                out,
                seed=data_seed,
                workers=self.workers,
                scheduler=self.scheduler,
                progress=self.progress,
            )
            if summary["computed"]:
                self.log(
                    f"data{'' if out == self.runs.data else f' (seed {data_seed})'}: {summary['computed']} samples "
                    f"in {summary['seconds']:.1f} s ({summary['samples_per_second']:.0f}/s), {summary['failed']} failed"
                )

    def splits(self, seed: int | None = None) -> tuple[Dataset, Dataset, Dataset]:
        """(train, val, test) of network seed ``seed``'s dataset (None: the first seed's)."""
        where = self.data_dir(seed)
        if where not in self._splits:
            self._splits[where] = datamod.load(where).split(self.preset.split)
        return self._splits[where]

    def part_keys(
        self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None
    ) -> list[tuple[int, float, str]]:
        """(seed, weight, method) of every part of the preset (true-optimization aside), in run order."""
        table = self.method_table()
        out = []
        for seed in seeds:
            for reg in self.wanted_weights(reg_filter):
                out += [(seed, reg, name) for name, m in table.items() if m.kind != "ablation"]
            out += [(seed, reg, name) for name, reg in ablation_weights(table).items() if _wanted(reg, reg_filter)]
        return out

    def wanted_weights(self, reg_filter: Sequence[float] | None) -> list[float]:
        return [r for r in self.reg_weights if _wanted(r, reg_filter)]

    # ---- parts ----------------------------------------------------------------------------------
    def evaluate_part(self, seed: int, reg: float, method: str, make: Callable[[], MethodSpec]) -> dict:
        """Evaluate one method once; its JSON (and designs, per-goal costs) make the part resumable."""
        runs = self.runs
        path = runs.part(seed, reg, method)
        if path.exists():
            return json.loads(path.read_text())
        spec = make()
        problem = self.problem(reg)
        goals = evaluation_goals(problem, self.splits(seed)[2])[: spec.n_goals]
        source = self.designs_shared_with(reg, method)
        if source is None:
            result: Evaluation = evaluate(
                problem,
                spec.synthesize,
                goals,
                batched=spec.batched,
                workers=self.workers,
                scheduler=self.scheduler,
                surrogate=spec.surrogate,
                progress=self.progress,
                timing_repeats=spec.timing_repeats,
            )
            shared: dict[str, Any] = {}
        else:  # the same designs (and their timing) as at weight `source`, judged at this weight
            designs = runs.part(seed, source, method, "theta.npy")
            if not designs.exists():  # a finished part whose designs were not kept (a fresh clone): remake it
                runs.part(seed, source, method).unlink(missing_ok=True)
            made = self.evaluate_part(
                seed, source, method, lambda: self.part_spec(seed, source, method, spec.surrogate)
            )
            theta = np.load(designs)
            result = judge(
                problem,
                theta,
                goals,
                made["seconds_per_design"],
                made["designs_per_second"],
                workers=self.workers,
                scheduler=self.scheduler,
                surrogate=spec.surrogate,
            )
            shared = {"designs_from_reg_weight": source}
        if spec.candidates is not None:  # r_K: all K designs of each goal simulated, K per goal counted
            shared["best_of_k"] = best_of_k(problem, spec.candidates(goals), goals)
        if spec.surrogate is not None and self.method_table()[method].kind in SURROGATE_ROUTE_KINDS:
            # the surrogate the row's designs were made through, at them and on the held-out split
            shared["exploitation"] = exploitation(
                problem, spec.surrogate, result.theta, result.u, goals, self.splits(seed)[2]
            ).to_dict()
        summary = {
            "method": method,
            "seed": seed,
            "reg_weight": reg,
            "n_goals": len(goals),
            **shared,
            **result.summary(),
            "versions": library_versions(),
            "environment": environment(),
        }
        atomic_save_npy(runs.part(seed, reg, method, "theta.npy"), result.theta)
        if result.true_cost is not None:
            atomic_save_npy(runs.part(seed, reg, method, "true_cost.npy"), result.true_cost)
        if result.surrogate_cost is not None:
            atomic_save_npy(runs.part(seed, reg, method, "surrogate_cost.npy"), result.surrogate_cost)
        if result.primary is not None:
            atomic_save_npy(runs.part(seed, reg, method, "primary.npy"), result.primary)
        write_json(path, summary)  # last: its existence marks the part done
        self.log(
            f"seed {seed} reg {format_weight(reg)} {method}: "
            + ", ".join(f"{k}={v:.4g}" for k, v in result.metrics.items())
            + f", {result.seconds_per_design:.2e} s/design"
        )
        return summary

    def part_spec(self, seed: int, reg: float, name: str, surrogate: Any = None) -> MethodSpec:
        """The built method of one part (``surrogate``: the seed's, if already at hand)."""
        surrogate = self.surrogate(seed) if surrogate is None else surrogate
        return self.build(seed, reg, self.method_table()[name], surrogate)

    def designs_shared_with(self, reg: float, method: str) -> float | None:
        """The first weight of the grid whose ``method`` part makes the same designs as at ``reg``,
        if it is another one. Per-goal optimization through the seed's surrogate sees the weight
        only through its objective; where that ignores it (extruder-path's L_do has its own
        lambda_do) one weight's BFGS runs serve the whole grid instead of repeating identically."""
        row = self.method_table().get(method)
        if row is None or not row.weight_shared:
            return None
        objective = optimization_problem(self.problem(reg)).config()
        for other in self.reg_weights:
            if math.isclose(other, reg):
                return None
            if optimization_problem(self.problem(other)).config() == objective:
                return other
        return None

    def run_seed(self, seed: int, reg_filter: Sequence[float] | None = None) -> None:
        """Every method of the preset for one network seed, then the problem's extra parts of the
        seed (:mod:`amorsyn.pipeline.extras`), skipping finished parts."""
        surrogate = self.surrogate(seed)
        for _, reg, name in self.part_keys([seed], reg_filter):
            self.evaluate_part(seed, reg, name, lambda reg=reg, name=name: self.part_spec(seed, reg, name, surrogate))
        if self.preset.n_true_optimize and seed == self.preset.seeds[0]:
            self.true_optimization(reg_filter)
        self.run_extra_parts([seed], reg_filter)

    def true_optimization(self, reg_filter: Sequence[float] | None = None) -> None:
        """The physical reference: BFGS through the true simulator, where the problem has gradients."""

        for reg in self.wanted_weights(reg_filter):
            problem = self.problem(reg)
            realize = true_realization_model(problem)
            if realize is None:
                return

            def make(problem=problem, realize=realize) -> MethodSpec:
                return MethodSpec(
                    optimization_method(problem, realize, **self.preset.optimize),
                    batched=False,
                    n_goals=self.preset.n_true_optimize,
                )

            self.evaluate_part(self.preset.seeds[0], reg, TRUE_OPTIMIZATION.name, make)

    # ---- jobs -----------------------------------------------------------------------------------
    def run_job(self, job: Job) -> None:
        """Do one unit of work (see :mod:`amorsyn.pipeline.jobs`)."""
        if isinstance(job, RunSeed):
            self.run_seed(job.seed, job.reg_filter)
        elif isinstance(job, TrainSurrogate):
            self.surrogate(job.seed)
        elif isinstance(job, TrainEnsemble):
            self.train_ensemble(job.method, job.keys)
        elif isinstance(job, EvaluatePart):
            self.evaluate_part(job.seed, job.reg, job.method, lambda: self.part_spec(job.seed, job.reg, job.method))
        elif isinstance(job, TrueOptimization):
            self.true_optimization(job.reg_filter)
        else:
            raise ValueError(f"unknown job {job!r}")

    def run_jobs(self, jobs: Sequence[Job]) -> None:
        run_jobs(
            jobs,
            self.run_job,
            workers=self.workers,
            worker=pipeline_job,
            worker_args=(self.problem_name, self.preset_name, str(self.out), self.overrides, self.device),
        )

    def status(self) -> list[dict[str, Any]]:
        """Every part of the preset and where it stands (see :func:`amorsyn.pipeline.status.status`)."""

        return status(self)

    # ---- aggregation ----------------------------------------------------------------------------
    def parts(self) -> list[dict]:
        return self.runs.part_records()

    def aggregate(self) -> dict[str, Any]:
        problem = self.problem()
        table = self.method_table()
        by_reg = agg.tables_by_weight(self.parts(), self.reg_weights, table)
        for reg in self.reg_weights:
            weighted = self.problem(reg)
            if optimization_problem(weighted) is not weighted:
                continue  # per-goal optimization minimizes another objective: no optimum of L_g to compare
            for method, gap in agg.amortization_gaps(self.runs, self.preset.seeds, reg, table).items():
                by_reg[format_weight(reg)][method]["amortization_gap"] = gap
        results = {
            "problem": self.problem_name,
            "preset": self.preset_name,
            "reg_weight": self.default_reg,
            "methods": by_reg.get(format_weight(self.default_reg), {}),
            "tables": {"by_reg_weight": by_reg},
            "n_test_goals": len(self.splits()[2]) if self.runs.data.exists() else 0,
            "primary_metric": list(problem.primary_metric),
            "error_bars": self.preset.error_bars(),
            "data_seeds": [self.preset.data_seed_for(s) for s in self.preset.seeds],
            "environment": environment(),
            "part_environments": agg.environments(self.parts()),
        }
        write_json(self.runs.results_json, results)

        write_report(self, problem, results)
        return results

    def run(
        self, seeds: Sequence[int] | None = None, reg_weights: Sequence[float] | None = None, aggregate: bool = True
    ) -> dict[str, Any] | None:
        self.check_filters(seeds, reg_weights)
        self.check_preset()
        todo = [s for s in self.preset.seeds if seeds is None or s in seeds]
        self.generate(todo)
        regs = tuple(reg_weights) if reg_weights is not None else None
        if self.preset.ensembles:
            self.train_ensembles(todo, regs)
        self.run_jobs([RunSeed(seed, regs) for seed in todo])  # seeds in parallel processes
        # extra parts that waited for the first seed's (seeds run in parallel processes)
        self.run_extra_parts(todo, regs)
        return self.aggregate() if aggregate else None


def pipeline_job(
    problem_name: str, preset_name: str, out: str, overrides: dict[str, Any], device: str, job: Job
) -> None:
    """One job of :meth:`Reproduction.run_job` in its own process (one thread; simulations in this process)."""
    import torch

    torch.set_num_threads(1)
    Reproduction(
        problem_name,
        preset_name,
        Path(out),
        overrides=overrides,
        progress=False,
        device=device,
        log=lambda m: print(m, flush=True),
    ).run_job(job)

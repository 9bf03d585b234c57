"""Extra parts: what a problem's report section reads beyond the method tables.

A problem lists them (:class:`amorsyn.problem.ExtraParts`, :class:`amorsyn.config.ExtraPart`);
each is one method, built like a row of the method table, judged by the true simulator on a named
goal set at the preset's default weight. They run after a seed's regular parts, each once: a
finished one is skipped, and a per-goal optimization saves its designs goal by goal, so a killed
run resumes at the next goal. Where another finished run made the same designs (the table's own
part, or an extra part on a longer prefix of the same goals) they are taken from it instead of
being made again. Their records, designs, true realizations and goals live under ``extra/``
(:meth:`amorsyn.store.rundir.RunDir.extra`), apart from the parts the tables are made of.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import STORED_DESIGNS, ExtraPart, as_record, finite_or_null
from ..data.files import atomic_save_npy, atomic_write_bytes, atomic_write_text
from ..fit.optimize import clip_to_design_space
from ..judge.evaluation import judge
from ..problem.protocols import extra_parts, goal_set, optimization_problem
from ..store.environment import environment, library_versions
from .base import ReproductionBase

if TYPE_CHECKING:
    from ..problem.base import AbstractProblem
    from .methods import Method

PER_GOAL_KINDS = ("direct-optimization",)
"""Rows whose designs are made goal by goal (one independent BFGS per goal), so they resume goal by
goal; any other row makes an extra part's designs in one call on its whole goal set."""


class ExtraPartRuns(ReproductionBase):
    """The extra-part half of :class:`~amorsyn.pipeline.Reproduction`."""

    def extra_parts(self) -> list[ExtraPart]:
        """The problem's extra parts for this preset, in run order."""
        parts = extra_parts(self.problem(), self.preset_name)
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.problem_name} lists extra parts of one name twice for preset {self.preset_name!r}")
        return parts

    def extra_keys(self, seeds: Sequence[int]) -> list[tuple[int, ExtraPart]]:
        """(seed, extra part) of these seeds, seed by seed in the problem's order."""
        first = self.preset.seeds[0]
        parts = self.extra_parts()
        return [(seed, p) for seed in seeds for p in parts if p.seeds == "all" or seed == first]

    def run_extra_parts(self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None) -> None:
        """Every extra part of these seeds not yet done (they live at the default weight only)."""
        if reg_filter is not None and not any(math.isclose(self.default_reg, r) for r in reg_filter):
            return
        for seed, extra in self.extra_keys(seeds):
            self.evaluate_extra(seed, extra)

    def extra_objective(self, extra: ExtraPart) -> dict[str, Any] | None:
        """The problem options ``extra`` is built with: its ``objective`` over that of the best of
        its ``best_of`` parts (first seed, the problem's primary metric); None while one is not done."""
        if not extra.best_of:
            return dict(extra.objective)
        first = self.preset.seeds[0]
        read = [self.runs.read_extra(first, self.default_reg, name) for name in extra.best_of]
        records = [r for r in read if r is not None]
        if len(records) < len(read):
            return None
        metric, sense = self.problem().primary_metric
        best = (min if sense == "min" else max)(records, key=lambda r: r["metrics"][metric])
        return {**best["objective"], **extra.objective}

    def objective_problem(self, objective: dict[str, Any]) -> AbstractProblem:
        """The preset's problem with an extra part's objective options (``reg_weight`` among them)."""
        options = {k: v for k, v in objective.items() if k != "reg_weight"}
        return self.problem(objective.get("reg_weight", self.default_reg), **options)

    def evaluate_extra(self, seed: int, extra: ExtraPart) -> dict[str, Any] | None:
        """Make and judge one extra part once (None: it waits for its ``best_of`` parts)."""

        runs, reg = self.runs, self.default_reg
        done = runs.read_extra(seed, reg, extra.name)
        if done is not None:
            return done
        objective = self.extra_objective(extra)
        if objective is None:
            self.log(
                f"seed {seed} extra {extra.name}: waits for {', '.join(extra.best_of)} of seed {self.preset.seeds[0]}"
            )
            return None
        judge_by = self.problem(reg)
        _, _, test = self.splits(seed)
        goals = np.asarray(goal_set(judge_by, extra.goals, test), dtype=np.float64)[: extra.n_goals]
        optimize = {**self.preset.optimize, **extra.optimize}
        if extra.method == STORED_DESIGNS:
            theta, seconds, source = test.theta[: len(goals)], np.zeros(len(goals)), "the test split"
        else:
            table = self.method_table()
            if extra.method not in table:
                raise ValueError(
                    f"extra part {extra.name!r} is built like {extra.method!r}, which is not a "
                    f"row of preset {self.preset_name!r} ({', '.join(table)})"
                )
            try:
                row = replace(table[extra.method], **extra.variant)
            except TypeError:
                raise ValueError(
                    f"extra part {extra.name!r}: variant {extra.variant} changes no field of a "
                    "method row (amorsyn.pipeline.methods.Method)"
                ) from None
            theta, seconds, source = self.extra_designs(seed, extra, row, goals, objective, optimize)
        theta = clip_to_design_space(judge_by, np.asarray(theta, dtype=np.float64))
        total = float(np.sum(seconds))
        result = judge(
            judge_by,
            theta,
            goals,
            float(np.mean(seconds)),
            len(goals) / total if total > 0 else math.nan,
            workers=self.workers,
            scheduler=self.scheduler,
        )
        for kind, array in (("theta", theta), ("u", result.u), ("g", goals), ("seconds", np.asarray(seconds))):
            atomic_save_npy(runs.extra(seed, reg, extra.name, f"{kind}.npy"), array)
        record = {
            "name": extra.name,
            "method": extra.method,
            "seed": seed,
            "reg_weight": reg,
            "goals": extra.goals,
            "n_goals": len(goals),
            "objective": objective,
            "optimize": optimize,
            "variant": extra.variant,
            **({"designs_from": source} if source else {}),
            **result.summary(),
            "versions": library_versions(),
            "environment": environment(),
        }
        atomic_write_text(
            runs.extra(seed, reg, extra.name),  # last: its existence marks the part done
            json.dumps(finite_or_null(record), indent=2, default=float),
        )
        runs.extra(seed, reg, extra.name, "partial.npz").unlink(missing_ok=True)
        self.log(f"seed {seed} extra {extra.name}: " + ", ".join(f"{k}={v:.4g}" for k, v in result.metrics.items()))
        return json.loads(runs.extra(seed, reg, extra.name).read_text())

    def extra_designs(
        self,
        seed: int,
        extra: ExtraPart,
        row: Method,
        goals: np.ndarray,
        objective: dict[str, Any],
        optimize: dict[str, Any],
    ) -> tuple[np.ndarray, np.ndarray, str | None]:
        """(designs, seconds per goal, where they came from if another run made them)."""
        n, reg = len(goals), self.default_reg
        theta, seconds, source = self.reusable_designs(seed, extra, row, objective, optimize)
        if len(theta) >= n:
            return theta[:n], seconds[:n], source
        per_goal = row.kind in PER_GOAL_KINDS
        if not per_goal:
            theta, seconds, source = theta[:0], seconds[:0], None
        spec = self.build(
            seed, reg, row, self.surrogate(seed), problem=self.objective_problem(objective), optimize=optimize
        )
        built = extra.method + "".join(f", {k} {v}" for k, v in extra.variant.items())
        self.log(f"seed {seed} extra {extra.name}: {built} on {n - len(theta)} {extra.goals} goals")
        if not per_goal:
            t0 = time.perf_counter()
            made = np.asarray(spec.synthesize(goals), dtype=np.float64)
            return made, np.full(n, (time.perf_counter() - t0) / n), None
        made_list, times = list(theta), list(seconds)
        partial = self.runs.extra(seed, reg, extra.name, "partial.npz")
        for i in range(len(made_list), n):
            t0 = time.perf_counter()
            made_list.append(np.asarray(spec.synthesize(goals[i : i + 1]), dtype=np.float64)[0])
            times.append(time.perf_counter() - t0)
            save_partial(partial, np.array(made_list), np.array(times))
        return np.array(made_list), np.array(times), source

    def reusable_designs(
        self, seed: int, extra: ExtraPart, row: Method, objective: dict[str, Any], optimize: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray, str | None]:
        """Designs already made for the first goals of ``extra``'s goal set: its own progress file
        if there is one, else the longest run of them by the same method, objective and options,
        the table's part of the same row (test goals) or another finished extra part of the seed;
        empty if none."""
        runs, reg = self.runs, self.default_reg
        partial = runs.extra(seed, reg, extra.name, "partial.npz")
        if partial.is_file():  # its own progress goes on as it started
            with np.load(partial) as z:
                return z["theta"], z["seconds"], None
        found: list[tuple[np.ndarray, np.ndarray, str | None]] = []
        mine = self.objective_problem(objective)
        preset_problem = self.problem(reg)
        same_objective = mine.config() == preset_problem.config() or (
            row.weight_shared and optimization_problem(mine).config() == optimization_problem(preset_problem).config()
        )
        record = runs.read_part(seed, reg, extra.method)
        designs = runs.part_array(seed, reg, extra.method, "theta")
        if (
            extra.goals == "test"
            and not extra.variant
            and optimize == self.preset.optimize
            and same_objective
            and record is not None
            and designs is not None
        ):
            where = runs.part(seed, reg, extra.method).relative_to(runs.root).with_suffix("").as_posix()
            found.append((designs, np.full(len(designs), record["seconds_per_design"]), where))
        for other in self.extra_parts():
            done = runs.read_extra(seed, reg, other.name)
            if (
                other.name == extra.name
                or done is None
                or done["method"] != extra.method
                or done["goals"] != extra.goals
                or done["variant"] != extra.variant
                or done["optimize"] != as_record(optimize)
                or self.objective_problem(done["objective"]).config() != mine.config()
            ):
                continue
            where = runs.extra(seed, reg, other.name).relative_to(runs.root).with_suffix("").as_posix()
            found.append(
                (
                    runs.extra_array(seed, reg, other.name, "theta"),
                    runs.extra_array(seed, reg, other.name, "seconds"),
                    where,
                )
            )
        if not found:
            shape = self.problem().design_shape
            return np.empty((0, *shape)), np.empty(0), None
        return max(found, key=lambda f: len(f[0]))


def save_partial(path: Any, theta: np.ndarray, seconds: np.ndarray) -> None:
    """The progress file of a per-goal extra part: the designs of its first goals and their seconds."""
    buf = io.BytesIO()
    np.savez(buf, theta=theta, seconds=seconds)
    atomic_write_bytes(path, buf.getvalue())

"""Verified synthesis: every returned design checked by the true simulator, failing goals escalated.

An encoder answers at once but promises nothing. :func:`synthesize_verified` simulates each goal's
design with the true simulator and applies the problem's success test
(``AbstractProblem.succeeded``); the goals that fail climb a ladder of rungs
(:mod:`amorsyn.judge.ladder`: more candidates, refinement through the surrogate, true-simulator
corrections, multi-start direct-optimization, true-optimization), each rung only for the goals
still failing, under a budget of true simulations and seconds per goal. A goal passes only when a
design passes the test on the true simulator; a goal no rung passes within its budget is reported
as failed, with its best design.
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torch import nn

from ..errors import ProblemError
from ..fit.candidates import CandidateEncoder, ranked_candidates
from ..problem.base import AbstractProblem
from ..progress import progress as bar
from .evaluation import network_method, per_goal_cost, per_goal_primary, success_test, tails
from .ladder import RUNGS, Ladder, RungSettings, available_rungs

ENCODER = "encoder"
"""The ladder's first rung: the encoder's own (first-ranked) design, verified."""


@dataclass
class RungRecord:
    """What one rung did: goals that ran it, goals it passed, true simulations and seconds it took,
    and the true simulations (and seconds, under a time budget) it was given over those goals."""

    rung: str
    tried: int
    passed: int
    simulations: int
    seconds: float
    given_simulations: int = 0
    given_seconds: float | None = None


@dataclass
class VerifiedSynthesis:
    """Per-goal designs, verdicts and costs of :func:`synthesize_verified`.

    Attributes:
        theta: each goal's best verified design ``(n, *design_shape)``: one that passes, or for a
            failed goal the best any rung found.
        u: their true realizations.
        passed: ``(n,)`` bool.
        rung: the rung each goal passed at (``"encoder"`` for the encoder's own design), or
            ``"failed"``.
        stopped: why a failed goal stopped (``"true-simulation budget"``, ``"time budget"`` or
            ``"every rung tried"``); empty for a passed goal.
        true_cost: L_g on the true realizations; primary: the primary metric per goal (NaN where
            it has none).
        simulations, seconds: true simulations and seconds spent per goal.
        failed_simulations: true simulations per goal that failed (NaN realizations).
        errors: each goal's first simulator error ('' where none failed).
        records: one per rung, in the order they ran, the encoder first.
    """

    problem: str
    primary_metric: str
    tolerance: float | None
    budget_sims: int
    budget_seconds: float | None
    theta: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    passed: np.ndarray
    rung: list[str]
    stopped: list[str]
    true_cost: np.ndarray = field(repr=False)
    primary: np.ndarray = field(repr=False)
    simulations: np.ndarray = field(repr=False)
    seconds: np.ndarray = field(repr=False)
    records: list[RungRecord]
    tails: dict[str, float]
    failed_simulations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    errors: list[str] = field(default_factory=list)

    def first_error(self) -> str:
        """The first simulator error of any goal ('' where every simulation ran)."""
        return next((e for e in self.errors if e), "")

    def summary(self) -> dict[str, Any]:
        n = len(self.passed)
        return {
            "goals": n,
            "passed": int(self.passed.sum()),
            "failed": int(n - self.passed.sum()),
            "mean_simulations": float(self.simulations.mean()) if n else 0.0,
            "max_simulations": int(self.simulations.max()) if n else 0,
            "simulations": int(self.simulations.sum()),
            "failed_simulations": int(self.failed_simulations.sum()),
            "first_error": self.first_error(),
            "mean_seconds": float(self.seconds.mean()) if n else 0.0,
            "total_seconds": float(self.seconds.sum()),
            "tails": {k: _json_float(v) for k, v in self.tails.items()},
        }

    def goal_rows(self) -> list[dict[str, Any]]:
        """One record per goal: its verdict, the rung that passed it, costs, simulations, seconds."""
        return [
            {
                "goal": i,
                "verdict": "passed" if self.passed[i] else "failed",
                "rung": self.rung[i],
                "stopped": self.stopped[i],
                "true_cost": _json_float(self.true_cost[i]),
                self.primary_metric: _json_float(self.primary[i]),
                "simulations": int(self.simulations[i]),
                "failed_simulations": int(self.failed_simulations[i]) if len(self.failed_simulations) else 0,
                "seconds": float(self.seconds[i]),
                "simulator_error": self.errors[i] if self.errors else "",
            }
            for i in range(len(self.passed))
        ]

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``synthesize --verify`` (``verdicts.json``)."""
        return {
            "problem": self.problem,
            "tolerance": self.tolerance,
            "budget": {"simulations": self.budget_sims, "seconds": self.budget_seconds},
            "rungs": [r.rung for r in self.records],
            "summary": self.summary(),
            "ladder": [vars(r) for r in self.records],
            "goals": self.goal_rows(),
        }

    def csv(self) -> str:
        """The per-goal records as CSV, a row per goal."""
        rows = self.goal_rows()
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=list(rows[0]) if rows else ["goal"], lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return out.getvalue()

    def table(self) -> str:
        """The ladder's summary: goals passed at each rung, simulations, cumulative time."""
        n = len(self.passed)
        lines = [
            f"{'rung':<20} {'tried':>6} {'passed':>7} {'passed so far':>14} {'sims given':>11} {'true sims':>10} "
            f"{'seconds':>9} {'cumulative s':>13}"
        ]
        so_far, elapsed = 0, 0.0
        for r in self.records:
            so_far += r.passed
            elapsed += r.seconds
            lines.append(
                f"{r.rung:<20} {r.tried:>6} {r.passed:>7} {f'{so_far}/{n}':>14} {r.given_simulations:>11} "
                f"{r.simulations:>10} {r.seconds:>9.3f} {elapsed:>13.3f}"
            )
        s = self.summary()
        lines.append(
            f"{s['passed']}/{n} goals pass; per goal {s['mean_simulations']:.2f} true simulations "
            f"(at most {s['max_simulations']}) and {s['mean_seconds']:.4f} s on average"
        )
        if s["failed_simulations"]:
            lines.append(
                f"{s['failed_simulations']} of {s['simulations']} true simulations failed; "
                f"the first error: {s['first_error']}"
            )
        return "\n".join(lines)


def _json_float(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def encoder_candidates(
    problem: AbstractProblem, encoder: nn.Module | Callable, goals: np.ndarray, surrogate: nn.Module | None
) -> np.ndarray:
    """The encoder's designs as ``(n, K, *design_shape)``, best first: a multi-head encoder's heads
    ranked by the surrogate's cost (in head order without one), a single design otherwise."""

    if isinstance(encoder, CandidateEncoder):
        if surrogate is not None:
            return ranked_candidates(problem, encoder, surrogate, goals)[0]
        return network_method(encoder)(goals)
    designs = network_method(encoder)(goals) if isinstance(encoder, nn.Module) else encoder(goals)
    return np.asarray(designs, dtype=np.float64)[:, None]


def check_ladder(
    problem: AbstractProblem,
    rungs: Sequence[str] | None,
    *,
    surrogate: bool,
    candidates: bool,
    budget_sims: int,
    budget_seconds: float | None,
    tolerance: float | None,
) -> tuple[str, ...]:
    """The rungs to run (default: the problem's ``verification_rungs`` else every available rung);
    raises ``ValueError`` on an unknown or unavailable rung or a bad budget or tolerance."""
    if budget_sims < 1:
        raise ValueError(f"the budget of true simulations per goal must be at least 1, got {budget_sims}")
    if budget_seconds is not None and not budget_seconds > 0:
        raise ValueError(f"the budget of seconds per goal must be positive, got {budget_seconds}")
    if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"the success tolerance must be a positive number, got {tolerance}")
    available = available_rungs(problem, surrogate=surrogate, candidates=candidates)
    if rungs is None:
        wanted = problem.verification_rungs or RUNGS
        return tuple(r for r in wanted if r in available)
    rungs = tuple(r for r in rungs if r != ENCODER)  # the encoder's own design is always verified first
    for r in rungs:
        if r not in RUNGS:
            raise ValueError(f"unknown rung {r!r} (rungs: {', '.join(RUNGS)})")
        if r not in available:
            needs = {
                "candidates": "a multi-head encoder",
                "true-optimization": f"true gradients, which {problem.name} does not declare",
            }
            raise ValueError(f"rung {r!r} needs {needs.get(r, 'a surrogate')}")
    if len(set(rungs)) != len(rungs):
        raise ValueError(f"a rung is listed twice: {', '.join(rungs)}")
    return rungs


def synthesize_verified(
    problem: AbstractProblem,
    encoder: nn.Module | Callable[[np.ndarray], np.ndarray],
    goals: np.ndarray,
    *,
    surrogate: nn.Module | None = None,
    rungs: Sequence[str] | None = None,
    budget_sims: int = 20,
    budget_seconds: float | None = None,
    tolerance: float | None = None,
    settings: RungSettings | None = None,
    progress: bool = False,
) -> VerifiedSynthesis:
    """Designs for ``goals``, each verified by the true simulator; failing goals escalated.

    Args:
        problem: judges designs (``succeeded``, metrics) and simulates them.
        encoder: a trained encoder (single or multi-head) or any goals -> designs map.
        goals: ``(n, *goal_shape)``.
        surrogate: the surrogate the refine, corrections and direct-optimization rungs descend
            (and that ranks a multi-head encoder's candidates); without one those rungs are off.
        rungs: escalation rungs in order (see :data:`amorsyn.judge.ladder.RUNGS`); default the
            problem's ``verification_rungs``, else every rung that can run.
        budget_sims: true simulations per goal at most, the encoder's verification included.
        budget_seconds: seconds per goal at most (None: no limit).
        tolerance: of the success test, in its units (None: the problem's ``success_tolerance``).
        settings: how hard each rung tries (:class:`amorsyn.judge.ladder.RungSettings`).
        progress: a progress bar per rung.
    """

    goals = problem.check_goals(goals)
    settings = settings or RungSettings()

    multi = isinstance(encoder, CandidateEncoder) and encoder.k > 1
    rungs = check_ladder(
        problem,
        rungs,
        surrogate=surrogate is not None,
        candidates=multi,
        budget_sims=budget_sims,
        budget_seconds=budget_seconds,
        tolerance=tolerance,
    )
    nan_u = np.full((1, *problem.realization_shape), np.nan)
    if success_test(problem, np.zeros((1, *problem.design_shape)), nan_u, goals[:1], tolerance=tolerance) is None:
        raise ProblemError(f"{problem.name} has no success test of its own: give a tolerance on the goal cost")
    n = len(goals)
    t0 = time.perf_counter()
    candidates = encoder_candidates(problem, encoder, goals, surrogate)
    ladder = Ladder(
        problem,
        goals,
        surrogate,
        candidates,
        settings,
        budget_sims=budget_sims,
        budget_seconds=budget_seconds,
        tolerance=tolerance,
    )
    ladder.verify_designs()
    first = time.perf_counter() - t0
    ladder.seconds += first / max(n, 1)  # one batch for every goal: each its share
    passed_at = np.where(ladder.passed, ENCODER, "failed").astype(object)
    records = [RungRecord(ENCODER, n, int(ladder.passed.sum()), n, first, n, None)]
    for k, rung in enumerate(rungs):
        todo = [i for i in range(n) if ladder.may_climb(i)]
        sims0, seconds0, passed0 = int(ladder.sims.sum()), float(ladder.seconds.sum()), ladder.passed.copy()
        given_sims, given_seconds = 0, 0.0
        for i in bar(todo, desc=rung, unit="goal", disable=not progress or not todo):
            sims, seconds = ladder.give(i, len(rungs) - k)  # an equal share of what remains
            given_sims, given_seconds = given_sims + sims, given_seconds + (seconds or 0.0)
            start = time.perf_counter()
            if ladder.can_try(i):
                ladder.run(rung, i)
            ladder.seconds[i] += time.perf_counter() - start
        newly = ladder.passed & ~passed0
        passed_at[newly] = rung
        records.append(
            RungRecord(
                rung,
                len(todo),
                int(newly.sum()),
                int(ladder.sims.sum()) - sims0,
                float(ladder.seconds.sum()) - seconds0,
                given_sims,
                given_seconds if budget_seconds is not None else None,
            )
        )
    stopped = [
        ""
        if ladder.passed[i]
        else "true-simulation budget"
        if ladder.budget_left(i) <= 0
        else "time budget"
        if budget_seconds is not None and ladder.seconds[i] >= budget_seconds
        else "every rung tried"
        for i in range(n)
    ]
    primary = per_goal_primary(problem, ladder.theta, ladder.u, goals)
    return VerifiedSynthesis(
        problem=problem.name,
        primary_metric=problem.primary_metric[0],
        tolerance=tolerance if tolerance is not None else problem.success_tolerance,
        budget_sims=int(budget_sims),
        budget_seconds=budget_seconds,
        theta=ladder.theta,
        u=ladder.u,
        passed=ladder.passed.copy(),
        rung=[str(r) for r in passed_at],
        stopped=stopped,
        true_cost=per_goal_cost(problem, ladder.theta, ladder.u, goals),
        primary=primary,
        simulations=ladder.sims.copy(),
        seconds=ladder.seconds.copy(),
        records=records,
        tails=tails(problem, ladder.theta, ladder.u, goals, tolerance=tolerance, primary=primary),
        failed_simulations=ladder.failed_sims.copy(),
        errors=list(ladder.errors),
    )

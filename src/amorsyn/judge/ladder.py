"""The rungs of verified synthesis: ways to find a working design for a goal whose design fails.

Each rung proposes designs for one goal, and the true simulator judges every proposal: a design
replaces the goal's best only if it ranks before it by :func:`amorsyn.judge.evaluation.verdict_keys`
(passes the success test first, then a lower primary error), so a proposal that lowers the cost
but fails the test (a soft robot grazing its obstacle) never passes a goal and never displaces a
design that passes. Every true simulation is counted against the goal's budget, and a rung stops
where the budget ends (the seconds are checked between true simulations; a BFGS run through the
surrogate is not interrupted).

The rungs, cheapest first (:data:`RUNGS`):

* ``candidates``: the other heads of a multi-head encoder, one simulation each;
* ``refine``: BFGS steps through the surrogate from the best design (refine after amortize), one
  simulation;
* ``corrections``: BFGS steps through the surrogate shifted by its misfit at the current design,
  each proposal simulated, with a backtracking step judged by the true simulator (as
  :func:`amorsyn.judge.refine.corrected_designs`, whose acceptance rule is the cost; here it is the
  success test first);
* ``direct-optimization``: BFGS through the surrogate from several starts (the best design, the
  problem's initial design, sampled designs), one simulation per start;
* ``true-optimization``: BFGS through the true simulator, for a problem that declares its gradients
  (:class:`amorsyn.problem.TrueGradients`), L-BFGS-B within the design bounds; every evaluation is
  a counted true simulation, and the best design it evaluated is simulated once more by the
  problem's own ``simulate`` before it is offered.

One invariant holds every verdict: a goal's design, realization and verdict change only in
:meth:`Ladder.try_designs`, which clips the designs into the bounds, simulates exactly those designs
with the true simulator and judges those realizations. The design returned is the design simulated.

Budget shares: each rung a goal climbs is given an equal share of what remains of the goal's
budget (true simulations rounded up, and seconds) among the rungs still to run, itself included;
what a rung leaves unspent passes on to the next ones. No listed rung is starved by an earlier one
while budget remains, and the last rung may spend all that is left.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import torch
from torch import Tensor, nn

from ..data import generation
from ..fit.optimize import clip_to_design_space, direct_optimize
from ..nn.input_gradient import InputGradientMap, input_gradient_map
from ..nn.nets import frozen_float64
from ..problem.base import AbstractProblem
from ..problem.bounds import periodic_mask
from ..problem.conditions import condition_args, realized
from ..problem.protocols import optimization_problem, refinement_problem, true_realization_model
from .evaluation import better, verdict_keys

RUNGS = ("candidates", "refine", "corrections", "direct-optimization", "true-optimization")
"""Every escalation rung, in the default order."""

SMALLEST_CORRECTION_STEP = 1 / 32
"""After five halvings of one proposal's step, all rejected, the corrections rung proposes again
with half the BFGS steps (giving up on a goal after one step)."""


@dataclass(frozen=True)
class RungSettings:
    """How hard each rung tries.

    Attributes:
        refine_steps: BFGS steps of ``refine``.
        correction_steps: BFGS steps behind each proposal of ``corrections``.
        corrections: proposals of ``corrections`` at most (None: until the budget ends or a
            proposal of one BFGS step has been halved to :data:`SMALLEST_CORRECTION_STEP`).
        starts: starts of ``direct-optimization``.
        optimize_steps: BFGS steps of each start of ``direct-optimization``.
        true_steps: BFGS iterations of ``true-optimization``.
        gtol: BFGS gradient tolerance.
        seed: seeds the sampled starts of ``direct-optimization`` (with the goal's row).
    """

    refine_steps: int = 30
    correction_steps: int = 10
    corrections: int | None = None
    starts: int = 3
    optimize_steps: int = 100
    true_steps: int = 30
    gtol: float = 1e-7
    seed: int = 0


def available_rungs(problem: AbstractProblem, *, surrogate: bool, candidates: bool) -> tuple[str, ...]:
    """The rungs that can run: the surrogate's need one, ``candidates`` a multi-head encoder,
    ``true-optimization`` a problem with true gradients."""
    need = {
        "candidates": candidates,
        "refine": surrogate,
        "corrections": surrogate,
        "direct-optimization": surrogate,
        "true-optimization": true_realization_model(problem) is not None,
    }
    return tuple(r for r in RUNGS if need[r])


class _BudgetSpent(Exception):
    """Raised inside an optimization when the goal's true-simulation or time budget is spent."""


class Ladder:
    """The goals' best verified designs so far, their verdicts and what each goal has spent.

    Args:
        problem: the problem (its true simulator, success test and metrics).
        goals: ``(n, *goal_shape)``.
        surrogate: the frozen surrogate of the surrogate rungs, or None.
        candidates: the encoder's designs ``(n, K, *design_shape)``, surrogate-ranked first.
        budget_sims: true simulations per goal at most.
        budget_seconds: seconds per goal at most (None: no limit).
        tolerance: of the success test (None: the problem's).
    """

    def __init__(
        self,
        problem: AbstractProblem,
        goals: np.ndarray,
        surrogate: nn.Module | None,
        candidates: np.ndarray,
        settings: RungSettings,
        *,
        budget_sims: int,
        budget_seconds: float | None,
        tolerance: float | None,
    ):
        self.problem, self.goals, self.settings = problem, np.asarray(goals, dtype=np.float64), settings
        self.surrogate = None if surrogate is None else frozen_float64(surrogate)
        # what the surrogate rungs' BFGS differentiates: the same numbers, less autograd bookkeeping
        self.realize = None if self.surrogate is None else input_gradient_map(self.surrogate) or self.surrogate
        self.candidates = clip_to_design_space(problem, np.asarray(candidates, dtype=np.float64))
        self.budget_sims, self.budget_seconds, self.tolerance = int(budget_sims), budget_seconds, tolerance
        n = len(self.goals)
        self.theta = self.candidates[:, 0].copy()
        self.u = np.full((n, *problem.realization_shape), np.nan)
        self.keys = np.full((n, 3), np.inf)
        self.passed = np.zeros(n, dtype=bool)
        self.sims = np.zeros(n, dtype=int)
        self.seconds = np.zeros(n)
        self.errors = [""] * n
        """Each goal's first simulator error ('' while none failed)."""
        self.failed_sims = np.zeros(n, dtype=int)
        # the current rung's share of each goal's budget: the simulation count and seconds it ends at
        self.sims_cap = np.full(n, self.budget_sims)
        self.seconds_cap = np.full(n, np.inf if budget_seconds is None else float(budget_seconds))

    # ---- bookkeeping -------------------------------------------------------------------------
    def sims_left(self, i: int) -> int:
        """True simulations the goal may still spend in the current rung."""
        return int(min(self.budget_sims, self.sims_cap[i])) - int(self.sims[i])

    def budget_left(self, i: int) -> int:
        """True simulations left of the goal's whole budget."""
        return self.budget_sims - int(self.sims[i])

    def time_left(self, i: int, since: float) -> bool:
        spent = self.seconds[i] + time.perf_counter() - since
        return spent < self.seconds_cap[i]

    def can_try(self, i: int) -> bool:
        """The goal still fails and has true simulations and seconds left in the current rung's share."""
        return not self.passed[i] and self.sims_left(i) > 0 and self.time_left(i, time.perf_counter())

    def may_climb(self, i: int) -> bool:
        """The goal still fails and has true simulations and seconds left of its whole budget."""
        seconds_left = self.budget_seconds is None or self.seconds[i] < self.budget_seconds
        return not self.passed[i] and self.budget_left(i) > 0 and seconds_left

    def give(self, i: int, rungs_to_run: int) -> tuple[int, float | None]:
        """Give the goal's next rung its share of what remains, one of ``rungs_to_run`` equal
        shares (simulations rounded up); returns the simulations and seconds given."""
        sims = -(-self.budget_left(i) // max(rungs_to_run, 1))
        self.sims_cap[i] = self.sims[i] + sims
        if self.budget_seconds is None:
            return sims, None
        seconds = max(self.budget_seconds - self.seconds[i], 0.0) / max(rungs_to_run, 1)
        self.seconds_cap[i] = self.seconds[i] + seconds
        return sims, seconds

    def simulate(self, rows: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """True realizations of designs, one per row of ``rows`` (goal indices), each counted; the
        first simulator error of each goal is kept."""
        np.add.at(self.sims, rows, 1)
        u, errors = generation.simulate_with_errors(self.problem, theta, goals=self.goals[rows])
        for i, error in zip(rows, errors, strict=True):
            if error:
                self.failed_sims[i] += 1
                self.errors[i] = self.errors[i] or error
        return u

    def keys_of(self, i: int, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
        goals = np.repeat(self.goals[i : i + 1], len(theta), axis=0)
        return verdict_keys(self.problem, theta, u, goals, tolerance=self.tolerance)

    def try_designs(self, i: int, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clip designs ``(m, *design_shape)`` for goal ``i`` into the bounds, simulate exactly
        those (counted), and keep the best if it ranks before the goal's best. The only place a
        goal's design, realization or verdict changes. Returns (designs, realizations, keys)."""
        theta = clip_to_design_space(self.problem, np.asarray(theta, dtype=np.float64))
        u = self.simulate(np.full(len(theta), i), theta)
        keys = self.keys_of(i, theta, u)
        j = int(np.lexsort(keys.T[::-1])[0])
        if better(keys[j : j + 1], self.keys[i : i + 1])[0]:
            self.theta[i], self.u[i], self.keys[i] = theta[j], u[j], keys[j]
            self.passed[i] = keys[j, 0] == 0
        return theta, u, keys

    def verify_designs(self) -> None:
        """Simulate the first design of every goal (one true simulation each) and judge it."""
        rows = np.arange(len(self.goals))
        self.u = self.simulate(rows, self.theta)
        self.keys = verdict_keys(self.problem, self.theta, self.u, self.goals, tolerance=self.tolerance)
        self.passed = self.keys[:, 0] == 0

    # ---- the rungs -----------------------------------------------------------------------------
    def run(self, rung: str, i: int) -> None:
        """One rung on goal ``i`` (which must be able to try)."""
        {
            "candidates": self.candidates_rung,
            "refine": self.refine_rung,
            "corrections": self.corrections_rung,
            "direct-optimization": self.direct_optimization_rung,
            "true-optimization": self.true_optimization_rung,
        }[rung](i)

    def candidates_rung(self, i: int) -> None:
        others = self.candidates[i, 1 : 1 + self.sims_left(i)]
        if len(others):
            self.try_designs(i, others)

    def _surrogate_bfgs(
        self,
        objective: AbstractProblem,
        i: int,
        start: np.ndarray,
        steps: int,
        realize: Callable[[Tensor], Tensor] | None = None,
    ) -> np.ndarray:
        """BFGS for goal ``i`` from ``start`` through ``realize`` (default: the surrogate)."""
        model = self.realize if realize is None else realize
        assert model is not None  # the surrogate rungs run only with a surrogate
        return direct_optimize(
            objective,
            model,
            self.goals[i : i + 1],
            theta0=start[None],
            maxiter=steps,
            gtol=self.settings.gtol,
        ).theta

    def refine_rung(self, i: int) -> None:
        theta = self._surrogate_bfgs(refinement_problem(self.problem), i, self.theta[i], self.settings.refine_steps)
        self.try_designs(i, theta)

    def corrections_rung(self, i: int) -> None:
        """Proposals through the surrogate shifted by its misfit at the current design, judged by the
        true simulator; a rejected proposal is retried at half the step (the current design stays)."""
        assert self.surrogate is not None
        t0, base, objective = time.perf_counter(), self.surrogate, refinement_problem(self.problem)
        plain = self.realize
        assert plain is not None
        theta, u, keys = self.theta[i].copy(), self.u[i].copy(), self.keys[i : i + 1].copy()
        rounds, steps = self.settings.corrections, self.settings.correction_steps
        proposal, step, fresh, made = theta, 1.0, True, 0
        while self.sims_left(i) > 0 and self.time_left(i, t0) and not self.passed[i]:
            if rounds is not None and made >= rounds:
                break
            if step < SMALLEST_CORRECTION_STEP:
                # the proposal's direction fails at every length: propose again with half the BFGS
                # steps, staying nearer the design where the shifted surrogate is exact
                if steps <= 1:
                    break
                steps, step, fresh = steps // 2, 1.0, True
            if fresh:
                with torch.no_grad():
                    here = condition_args(self.problem, torch.as_tensor(self.goals[i : i + 1]))
                    misfit = torch.nan_to_num(
                        torch.as_tensor(u[None]) - base(torch.as_tensor(theta[None]), *here), nan=0.0
                    )
                shifted = plain.plus(misfit) if isinstance(plain, InputGradientMap) else None
                proposal = self._surrogate_bfgs(
                    objective, i, theta, steps, realize=shifted or (lambda d, *c, m=misfit: plain(d, *c) + m)
                )[0]
            trial, u_trial, trial_keys = self.try_designs(i, (theta + step * (proposal - theta))[None])
            made += 1
            fresh = bool(better(trial_keys, keys)[0])
            if fresh:
                theta, u, keys, step = trial[0], u_trial[0], trial_keys, 1.0
                steps = min(2 * steps, self.settings.correction_steps)
            else:
                step *= 0.5

    def direct_optimization_rung(self, i: int) -> None:
        n_starts = min(self.settings.starts, self.sims_left(i))
        if n_starts < 1:
            return
        goal = torch.as_tensor(self.goals[i : i + 1])
        with torch.no_grad():
            initial = self.problem.initial_design(goal).numpy()
        sampled = self.problem.sample(max(n_starts - 2, 0), np.random.default_rng([self.settings.seed, i]))
        starts = clip_to_design_space(self.problem, np.concatenate([self.theta[i : i + 1], initial, sampled]))
        objective = optimization_problem(self.problem)
        theta = np.concatenate(
            [self._surrogate_bfgs(objective, i, s, self.settings.optimize_steps) for s in starts[:n_starts]]
        )
        self.try_designs(i, theta)

    def true_optimization_rung(self, i: int) -> None:
        """BFGS through the true simulator's own gradients, each evaluation one counted true
        simulation; within the design bounds, L-BFGS-B, whose every evaluation lies inside them
        (BFGS steps past a bound, and a clipped design is not the one it evaluated). The best
        design evaluated is then simulated by the problem's ``simulate`` (one more, kept in
        reserve) and offered: the verdict is of exactly that design and that simulation."""
        realize = true_realization_model(self.problem)
        assert realize is not None
        t0, best = time.perf_counter(), {"keys": self.keys[i : i + 1].copy(), "theta": None}
        reserve = 1  # the confirming simulation of the best design

        def counted(design: Tensor, *conditions: Tensor) -> Tensor:
            if self.sims_left(i) - reserve < len(design) or not self.time_left(i, t0):
                raise _BudgetSpent
            if best["theta"] is not None and best["keys"][0, 0] == 0:
                raise _BudgetSpent  # a design that passes has been found: confirm it
            self.sims[i] += len(design)
            out = realize(design, *conditions)
            theta, u = design.detach().numpy().copy(), out.detach().numpy().copy()
            keys = self.keys_of(i, theta, u)
            j = int(np.lexsort(keys.T[::-1])[0])
            if better(keys[j : j + 1], best["keys"])[0]:
                best["keys"], best["theta"] = keys[j : j + 1], theta[j : j + 1]
            return out

        try:
            if self.problem.design_bounds() is None:
                objective = optimization_problem(self.problem)
                self._surrogate_bfgs(objective, i, self.theta[i], self.settings.true_steps, realize=counted)
            else:
                self._bounded_bfgs(i, counted)
        except _BudgetSpent:
            pass
        if best["theta"] is not None and self.sims_left(i) > 0:
            self.try_designs(i, best["theta"])

    def _bounded_bfgs(self, i: int, realize: Callable[..., Tensor]) -> None:
        """L-BFGS-B on the optimization objective in the design space, from the goal's best design."""
        objective, shape = optimization_problem(self.problem), self.problem.design_shape
        bounds = self.problem.design_bounds()
        assert bounds is not None
        low, high = (np.broadcast_to(np.asarray(b, dtype=np.float64), shape).ravel() for b in bounds)
        goal = torch.as_tensor(self.goals[i : i + 1])

        def value_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
            theta = torch.tensor(x.reshape(1, *shape), dtype=torch.float64, requires_grad=True)
            cost = objective.cost(theta, realized(objective, realize, theta, goal), goal).sum()
            (grad,) = torch.autograd.grad(cost, theta)
            return float(cost.detach()), grad.numpy().ravel()

        periodic = periodic_mask(bounds, shape)
        limits = list(zip(low.tolist(), high.tolist(), strict=True))
        if periodic is not None:  # a periodic entry wraps: no bound to hold it at the seam
            limits = [(None, None) if p else b for p, b in zip(periodic.ravel().tolist(), limits, strict=True)]
        scipy.optimize.minimize(
            value_and_grad,
            np.clip(self.theta[i].ravel(), low, high),
            jac=True,
            method="L-BFGS-B",
            bounds=limits,
            options={"maxiter": self.settings.true_steps, "gtol": self.settings.gtol},
        )

"""Judge a goal -> design method by re-simulating its designs with the true simulator, and time it.

Before simulating, a method's designs are clipped into the problem's hard ``design_bounds()``
(never to its ``soft_design_box()``). Every goal is scored: a failed simulation is passed to the
problem's ``metrics`` as a NaN row, counted as a failure there, and reported beside the metrics as
``simulation_failures`` and ``failure_rate``.

Means hide the tails: every evaluation also reports ``tails``, the quantiles of the primary error
over the goals (p50, p90, p99 and the worst) and the share of goals whose design fails the
problem's success test (``AbstractProblem.succeeded``). For a multi-candidate encoder,
:func:`best_of_k` sets the surrogate's first choice beside the best of its K candidates by the true
simulator (r_K), which costs K true simulations per goal.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from ..data import generation
from ..errors import ProblemError
from ..fit.candidates import ranked_candidates
from ..fit.optimize import clip_to_design_space, direct_optimize, direct_optimize_batched
from ..nn.nets import predict
from ..problem.base import AbstractProblem
from ..problem.conditions import condition_args
from ..problem.protocols import goal_key, optimization_problem, true_realization_model
from ..progress import progress as bar

Synthesize = Callable[[np.ndarray], np.ndarray]
"""Everything evaluation knows about a method: goals ``(n, *goal_shape)`` -> designs."""


@dataclass
class Evaluation:
    """True-simulator quality and timing of one method on a set of goals.

    Attributes:
        metrics: the problem's metrics on the true realizations of every goal (failed
            simulations counted as failures), then ``simulation_failures`` and ``failure_rate``.
        seconds_per_design: latency of one goal at batch size 1 (after a warm-up).
        designs_per_second: throughput on the whole batch of goals.
        theta, u: the designs and their true realizations (NaN rows where simulation failed).
    """

    metrics: dict[str, float]
    seconds_per_design: float
    designs_per_second: float
    theta: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    surrogate_metrics: dict[str, float] | None = None
    surrogate_cost: np.ndarray | None = field(default=None, repr=False)
    true_cost: np.ndarray | None = field(default=None, repr=False)
    tails: dict[str, float] | None = None
    primary: np.ndarray | None = field(default=None, repr=False)
    """Each goal's primary metric on its own (NaN where it has none), behind ``tails``."""
    errors: list[str] = field(default_factory=list, repr=False)
    """Each goal's simulator error ('' where it was simulated)."""

    def first_error(self) -> str:
        """The first goal's simulator error ('' where every simulation ran)."""
        return next((e for e in self.errors if e), "")

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "metrics": {k: float(v) for k, v in self.metrics.items()},
            "seconds_per_design": float(self.seconds_per_design),
            "designs_per_second": float(self.designs_per_second),
        }
        if self.true_cost is not None:  # over the simulated goals; NaN where none was
            finite = self.true_cost[~np.isnan(self.true_cost)]
            out["true_cost"] = float(finite.mean()) if len(finite) else float("nan")
        if self.surrogate_metrics is not None:
            out["surrogate_metrics"] = {k: float(v) for k, v in self.surrogate_metrics.items()}
        if self.surrogate_cost is not None:
            out["surrogate_cost"] = float(np.mean(self.surrogate_cost))
        if self.tails is not None:
            out["tails"] = dict(self.tails)
        return out


def network_method(model: nn.Module) -> Synthesize:
    """A trained encoder or direct-learning network as a batched goal -> design map."""
    model.eval()
    dtype = next(iter(model.parameters())).dtype

    def synthesize(g: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return model(torch.as_tensor(g, dtype=dtype)).numpy().astype(np.float64)

    return synthesize


BATCHED_OPTIMIZATION_TIMING_REPEATS = 3
"""Batch-1 latency samples for batched optimization: each one is a whole BFGS run."""


def optimization_method(problem: AbstractProblem, realize: Any, *, batched: bool = False, **options: Any) -> Synthesize:
    """Per-goal BFGS through ``realize`` (direct-optimization when it is the surrogate) on the
    problem's optimization objective (``problem.optimization_problem()``, e.g. extruder-path's
    L_do); with ``batched`` all goals of a call are optimized together
    (:func:`direct_optimize_batched`)."""
    solve = direct_optimize_batched if batched else direct_optimize
    objective = optimization_problem(problem)

    def synthesize(g: np.ndarray) -> np.ndarray:
        return solve(objective, realize, g, **options).theta

    return synthesize


def required_true_realization(problem: AbstractProblem) -> Any:
    """The problem's differentiable true simulator (:class:`amorsyn.problem.TrueGradients`); a
    one-line :class:`ProblemError` where it (or its configuration) has none."""
    realize = true_realization_model(problem)
    if realize is None:
        raise ProblemError(f"{problem.name} declares no true gradients (true_realization_model)")
    return realize


def true_optimization_method(problem: AbstractProblem, **options: Any) -> Synthesize:
    """Per-goal BFGS through the true simulator itself, for a problem that declares its gradients
    (:class:`amorsyn.problem.TrueGradients`); ``options`` as :func:`optimization_method`'s."""
    return optimization_method(problem, required_true_realization(problem), **options)


def nearest_neighbour_method(
    problem: AbstractProblem,
    train: Any,
    *,
    k: int = 16,
    rerank: bool = True,
    key: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Synthesize:
    """A lookup baseline in the training data: no model, no new simulation.

    Goals are matched on ``problem.goal_key``, or ``key`` (goals ``(n, ...)`` -> ``(n, d)``: a
    space where near goals want near designs, say), each coordinate scaled by its spread in ``train``.
    With ``rerank`` (the ``nearest-neighbour`` method), among the ``k`` nearest stored goals the
    design of lowest full cost L_g (regularizer included) on its stored true realization, so
    goal-dependent constraints such as an obstacle are checked; without (``nearest-lookup``), the
    stored design of the single nearest goal.
    """
    from scipy.spatial import KDTree

    def keyed(g: np.ndarray) -> np.ndarray:
        return goal_key(problem, g) if key is None else np.asarray(key(g), dtype=np.float64)

    keys = keyed(train.g)
    scale = keys.std(0)
    scale[scale == 0] = 1.0
    tree = KDTree(keys / scale)
    k = min(k, len(train)) if rerank else 1

    def synthesize(g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, dtype=np.float64)
        _, idx = tree.query(keyed(g) / scale, k=k)
        if not rerank:
            return train.theta[np.asarray(idx).reshape(len(g))]
        idx = idx.reshape(len(g), k)
        flat = idx.ravel()
        with torch.no_grad():
            cost = (
                problem.cost(
                    torch.as_tensor(train.theta[flat]),
                    torch.as_tensor(train.u[flat]),
                    torch.as_tensor(np.repeat(g, k, axis=0)),
                )
                .numpy()
                .reshape(len(g), k)
            )
        return train.theta[idx[np.arange(len(g)), cost.argmin(1)]]

    return synthesize


def candidates_method(problem: AbstractProblem, model: nn.Module, surrogate: nn.Module) -> Synthesize:
    """The best-ranked (lowest surrogate cost) candidate of a multi-head encoder."""

    def synthesize(g: np.ndarray) -> np.ndarray:
        return ranked_candidates(problem, model, surrogate, g)[0][:, 0]

    return synthesize


def time_per_design(synthesize: Synthesize, goals: np.ndarray, repeats: int = 50) -> float:
    """Median seconds of ``synthesize`` on one goal, after one warm-up call."""
    synthesize(goals[:1])
    times = []
    for i in range(min(repeats, len(goals))):
        t0 = time.perf_counter()
        synthesize(goals[i : i + 1])
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def evaluate(
    problem: AbstractProblem,
    synthesize: Synthesize,
    goals: np.ndarray,
    *,
    batched: bool = True,
    workers: int = 1,
    scheduler: str | None = None,
    timing_repeats: int = 50,
    surrogate: nn.Module | None = None,
    progress: bool = False,
    tolerance: float | None = None,
) -> Evaluation:
    """Designs for ``goals`` from ``synthesize``, re-simulated with the true U and scored.

    Args:
        batched: the method handles a batch at once (networks). If False (per-goal optimization),
            goals are solved one at a time and the mean time per goal is both latency and 1/throughput.
        surrogate: if given, also report what the surrogate predicts for the same designs (the gap
            between surrogate and true metrics shows where a method exploits surrogate error).
        tolerance: of the success test behind the tails' failure rate (default: the problem's).
    """
    goals = np.asarray(goals, dtype=np.float64)
    if batched:
        seconds = time_per_design(synthesize, goals, timing_repeats)
        t0 = time.perf_counter()
        theta = synthesize(goals)
        throughput = len(goals) / max(time.perf_counter() - t0, 1e-12)
    else:
        synthesize(goals[:1])  # warm-up
        t0 = time.perf_counter()
        theta = np.concatenate(
            [
                synthesize(goals[i : i + 1])
                for i in bar(range(len(goals)), desc="per-goal", unit="goal", disable=not progress)
            ]
        )
        seconds = (time.perf_counter() - t0) / len(goals)
        throughput = 1.0 / seconds
    theta = clip_to_design_space(problem, np.asarray(theta, dtype=np.float64))
    return judge(
        problem,
        theta,
        goals,
        seconds,
        throughput,
        workers=workers,
        scheduler=scheduler,
        surrogate=surrogate,
        tolerance=tolerance,
    )


def judge(
    problem: AbstractProblem,
    theta: np.ndarray,
    goals: np.ndarray,
    seconds_per_design: float,
    designs_per_second: float,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    surrogate: nn.Module | None = None,
    tolerance: float | None = None,
) -> Evaluation:
    """Score designs already made (and timed) for ``goals``: re-simulate them with the true U and,
    with ``surrogate``, also report what it predicts for them."""
    u, errors = generation.simulate_with_errors(problem, theta, workers=workers, scheduler=scheduler, goals=goals)
    primary = per_goal_primary(problem, theta, u, goals)
    result = Evaluation(
        score(problem, theta, u, goals),
        seconds_per_design,
        designs_per_second,
        theta,
        u,
        true_cost=per_goal_cost(problem, theta, u, goals),
        tails=tails(problem, theta, u, goals, tolerance=tolerance, primary=primary),
        primary=primary,
        errors=errors,
    )
    if surrogate is not None:
        u_hat = predict(surrogate, theta, *condition_args(problem, np.asarray(goals, dtype=np.float64)))
        result.surrogate_metrics = score(problem, theta, u_hat, goals)
        result.surrogate_cost = per_goal_cost(problem, theta, u_hat, goals)
    return result


def per_goal_cost(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Per-goal L_g on the given realizations (NaN where the simulation failed)."""
    with torch.no_grad():
        return problem.cost(torch.as_tensor(theta), torch.as_tensor(u), torch.as_tensor(goals)).numpy()


def score(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray) -> dict[str, float]:
    """The problem's metrics over the goals whose true simulation succeeded, then the count and the
    rate of the failed ones. Failures are the core's to count: a problem's ``metrics`` never sees a
    failed row, and the success test counts each as a failure (:func:`success_test`)."""
    simulated = problem.simulated_rows(u)
    metrics = _metrics_of_rows(problem, theta, u, goals, simulated)
    metrics["simulation_failures"] = float((~simulated).sum())
    metrics["failure_rate"] = float((~simulated).mean()) if len(simulated) else 0.0
    return metrics


def _metrics_of_rows(
    problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray, rows: np.ndarray
) -> dict[str, float]:
    """``metrics`` of the chosen rows; with none, each metric NaN (a metric over no goal has no value)."""
    if rows.all():
        return dict(problem.metrics(theta, u, goals))
    if rows.any():
        return dict(problem.metrics(theta[rows], u[rows], goals[rows]))
    try:  # names only: a metric written for at least one row may refuse none
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            names = problem.metrics(theta[:0], u[:0], goals[:0])
    except Exception:  # noqa: BLE001 - any refusal of an empty batch: fall back to the primary metric
        names = {problem.primary_metric[0]: np.nan}
    return {name: float("nan") for name in names}


# ---- tails: the goals a mean hides --------------------------------------------------------------
def per_goal_primary(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The problem's primary metric of each goal on its own, ``(n,)``: NaN where the goal has none
    (a failed simulation, or a goal the metric leaves out, such as a soft-robot collision)."""
    name = problem.primary_metric[0]
    simulated = problem.simulated_rows(u)
    out = np.full(len(goals), np.nan)
    # a goal the metric leaves out alone may be a mean over nothing: NaN
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i in np.flatnonzero(simulated):
            out[i] = float(problem.metrics(theta[i : i + 1], u[i : i + 1], goals[i : i + 1]).get(name, np.nan))
    return out


def success_test(
    problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray, *, tolerance: float | None = None
) -> np.ndarray | None:
    """``problem.succeeded`` on true realizations, ``(n,)`` bool, a failed simulation always a
    failure (``succeeded`` sees only the simulated rows); None for a problem with no test of its
    own and no ``tolerance`` given."""
    simulated = problem.simulated_rows(u)
    verdict = np.zeros(len(simulated), dtype=bool)
    rows = simulated if not simulated.all() else slice(None)
    try:
        passed = problem.succeeded(theta[rows], u[rows], goals[rows], tolerance=tolerance)
    except ProblemError:
        if tolerance is None and problem.success_tolerance is None:
            return None
        raise
    except Exception:  # noqa: BLE001 - a test written for at least one row may refuse none
        if simulated.any():
            raise
        return verdict
    if simulated.any():
        verdict[rows] = np.asarray(passed, dtype=bool)
    return verdict & simulated


def tails(
    problem: AbstractProblem,
    theta: np.ndarray,
    u: np.ndarray,
    goals: np.ndarray,
    *,
    tolerance: float | None = None,
    primary: np.ndarray | None = None,
) -> dict[str, float]:
    """Quantiles of the primary error over the goals that have one, and the failure rate.

    Keys: ``p50``, ``p90``, ``p99`` and ``max`` (for a metric where higher is better ``p50``,
    ``p10``, ``p1`` and ``min``: the worst end either way), ``failure_rate`` (share of every goal
    whose design fails the success test; for a problem without one, that has no primary error)
    and ``goals_without_primary``. ``primary``: the per-goal values, if already computed.
    """
    values = per_goal_primary(problem, theta, u, goals) if primary is None else np.asarray(primary)
    finite = values[np.isfinite(values)]
    higher_is_better = problem.primary_metric[1] == "max"
    levels = (50, 10, 1) if higher_is_better else (50, 90, 99)
    out = {f"p{q}": float(np.percentile(finite, q)) if len(finite) else np.nan for q in levels}
    out["min" if higher_is_better else "max"] = (
        float(finite.min() if higher_is_better else finite.max()) if len(finite) else np.nan
    )
    passed = success_test(problem, theta, u, goals, tolerance=tolerance)
    failed = ~np.isfinite(values) if passed is None else ~passed
    out["failure_rate"] = float(failed.mean()) if len(values) else 0.0
    out["goals_without_primary"] = float((~np.isfinite(values)).sum())
    return out


def verdict_keys(
    problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray, *, tolerance: float | None = None
) -> np.ndarray:
    """Keys ordering designs for the same goals by their true realizations, ``(n, 3)``, lower first:
    fails the success test (0/1), has no primary error (0/1), then the primary error (negated for a
    metric where higher is better) or, without one, the cost L_g. Compare rows with :func:`better`."""
    primary = per_goal_primary(problem, theta, u, goals)
    if problem.primary_metric[1] == "max":
        primary = -primary
    cost = np.nan_to_num(per_goal_cost(problem, theta, u, goals), nan=np.inf)
    passed = success_test(problem, theta, u, goals, tolerance=tolerance)
    failed = np.zeros(len(goals)) if passed is None else (~passed).astype(float)
    missing = ~np.isfinite(primary)
    return np.stack([failed, missing.astype(float), np.where(missing, cost, primary)], axis=1)


def better(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Which rows of keys ``a`` come strictly before those of ``b`` (lexicographically), ``(n,)``."""
    out = np.zeros(len(a), dtype=bool)
    undecided = np.ones(len(a), dtype=bool)
    for j in range(a.shape[1]):
        out |= undecided & (a[:, j] < b[:, j])
        undecided &= a[:, j] == b[:, j]
    return out


def best_of_k(
    problem: AbstractProblem, candidates: np.ndarray, goals: np.ndarray, *, tolerance: float | None = None
) -> dict[str, Any]:
    """The surrogate-ranked first of K candidates per goal beside the best of them by the true
    simulator (r_K), which simulates all K: ``{"k", "simulations", "first", "best_of_k"}``, the
    last two :func:`tails` plus the primary metric's mean. ``candidates``: ``(n, K, *design_shape)``,
    best-ranked first."""
    goals = np.asarray(goals, dtype=np.float64)
    n, k = candidates.shape[:2]
    flat = clip_to_design_space(problem, np.asarray(candidates, dtype=np.float64).reshape(n * k, *candidates.shape[2:]))
    repeated = np.repeat(goals, k, axis=0)
    u = generation.simulate(problem, flat, goals=repeated)
    keys = verdict_keys(problem, flat, u, repeated, tolerance=tolerance).reshape(n, k, 3)
    choice = np.array([np.lexsort(keys[i].T[::-1])[0] for i in range(n)])
    rows = {"first": np.arange(n) * k, "best_of_k": np.arange(n) * k + choice}
    out: dict[str, Any] = {"k": int(k), "simulations": int(n * k)}
    for name, idx in rows.items():
        metric = problem.primary_metric[0]
        out[name] = {
            metric: float(score(problem, flat[idx], u[idx], goals)[metric]),
            **tails(problem, flat[idx], u[idx], goals, tolerance=tolerance),
        }
    return out

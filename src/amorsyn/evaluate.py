"""Judge a goal -> design method by re-simulating its designs with the true simulator, and time it.

Before simulating, a method's designs are clipped into the problem's hard ``design_bounds()``
(never to its ``soft_design_box()``). Every goal is scored: a failed simulation is passed to the
problem's ``metrics`` as a NaN row, counted as a failure there, and reported beside the metrics as
``simulation_failures`` and ``failure_rate``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from . import data
from .nets import predict
from .optimize import clip_to_design_space, direct_optimize, direct_optimize_batched
from .problem import AbstractProblem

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

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "metrics": {k: float(v) for k, v in self.metrics.items()},
            "seconds_per_design": float(self.seconds_per_design),
            "designs_per_second": float(self.designs_per_second),
        }
        if self.true_cost is not None:
            out["true_cost"] = float(np.nanmean(self.true_cost))
        if self.surrogate_metrics is not None:
            out["surrogate_metrics"] = {k: float(v) for k, v in self.surrogate_metrics.items()}
        if self.surrogate_cost is not None:
            out["surrogate_cost"] = float(np.mean(self.surrogate_cost))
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
    objective = problem.optimization_problem()

    def synthesize(g: np.ndarray) -> np.ndarray:
        return solve(objective, realize, g, **options).theta

    return synthesize


def nearest_neighbour_method(problem: AbstractProblem, train: Any, *, k: int = 16, rerank: bool = True) -> Synthesize:
    """A lookup baseline in the training data: no model, no new simulation.

    Goals are matched on ``problem.goal_key`` (each coordinate scaled by its spread in ``train``).
    With ``rerank`` (the ``nearest-neighbour`` method), among the ``k`` nearest stored goals the
    design of lowest full cost L_g (regularizer included) on its stored true realization, so
    goal-dependent constraints such as an obstacle are checked; without (``nearest-lookup``), the
    stored design of the single nearest goal.
    """
    from scipy.spatial import KDTree

    keys = problem.goal_key(train.g)
    scale = keys.std(0)
    scale[scale == 0] = 1.0
    tree = KDTree(keys / scale)
    k = min(k, len(train)) if rerank else 1

    def synthesize(g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, dtype=np.float64)
        _, idx = tree.query(problem.goal_key(g) / scale, k=k)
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
    from .candidates import ranked_candidates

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
) -> Evaluation:
    """Designs for ``goals`` from ``synthesize``, re-simulated with the true U and scored.

    Args:
        batched: the method handles a batch at once (networks). If False (per-goal optimization),
            goals are solved one at a time and the mean time per goal is both latency and 1/throughput.
        surrogate: if given, also report what the surrogate predicts for the same designs (the gap
            between surrogate and true metrics shows where a method exploits surrogate error).
    """
    goals = np.asarray(goals, dtype=np.float64)
    if batched:
        seconds = time_per_design(synthesize, goals, timing_repeats)
        t0 = time.perf_counter()
        theta = synthesize(goals)
        throughput = len(goals) / max(time.perf_counter() - t0, 1e-12)
    else:
        from tqdm.auto import tqdm

        synthesize(goals[:1])  # warm-up
        t0 = time.perf_counter()
        theta = np.concatenate(
            [
                synthesize(goals[i : i + 1])
                for i in tqdm(range(len(goals)), desc="per-goal", unit="goal", disable=not progress)
            ]
        )
        seconds = (time.perf_counter() - t0) / len(goals)
        throughput = 1.0 / seconds
    theta = clip_to_design_space(problem, np.asarray(theta, dtype=np.float64))
    return judge(problem, theta, goals, seconds, throughput, workers=workers, scheduler=scheduler, surrogate=surrogate)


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
) -> Evaluation:
    """Score designs already made (and timed) for ``goals``: re-simulate them with the true U and,
    with ``surrogate``, also report what it predicts for them."""
    u = data.simulate(problem, theta, workers=workers, scheduler=scheduler)
    result = Evaluation(
        score(problem, theta, u, goals),
        seconds_per_design,
        designs_per_second,
        theta,
        u,
        true_cost=per_goal_cost(problem, theta, u, goals),
    )
    if surrogate is not None:
        u_hat = predict(surrogate, theta)
        result.surrogate_metrics = score(problem, theta, u_hat, goals)
        result.surrogate_cost = per_goal_cost(problem, theta, u_hat, goals)
    return result


def per_goal_cost(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Per-goal L_g on the given realizations (NaN where the simulation failed)."""
    with torch.no_grad():
        return problem.cost(torch.as_tensor(theta), torch.as_tensor(u), torch.as_tensor(goals)).numpy()


def score(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray) -> dict[str, float]:
    """The problem's metrics over every goal, failed simulations passed as the NaN rows they are
    (see :meth:`AbstractProblem.metrics`), then the count and the rate of failed simulations."""
    failed = ~problem.simulated_rows(u)
    metrics = dict(problem.metrics(theta, u, goals))
    metrics["simulation_failures"] = float(failed.sum())
    metrics["failure_rate"] = float(failed.mean()) if len(failed) else 0.0
    return metrics

"""Judge a goal -> design method by re-simulating its designs with the true simulator, and time it."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from . import data
from .optimize import clip_to_design_space, direct_optimize
from .problem import AbstractProblem

Synthesize = Callable[[np.ndarray], np.ndarray]
"""Everything evaluation knows about a method: goals ``(n, *goal_shape)`` -> designs."""


@dataclass
class Evaluation:
    """True-simulator quality and timing of one method on a set of goals.

    Attributes:
        metrics: the problem's metrics on the true realizations (plus ``simulation_failures``).
        seconds_per_design: latency of one goal at batch size 1 (after a warm-up).
        designs_per_second: throughput on the whole batch of goals.
        theta, u: the designs and their true realizations (NaN rows where simulation failed).
    """

    metrics: dict[str, float]
    seconds_per_design: float
    designs_per_second: float
    theta: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "metrics": {k: float(v) for k, v in self.metrics.items()},
            "seconds_per_design": float(self.seconds_per_design),
            "designs_per_second": float(self.designs_per_second),
            **({"extra": self.extra} if self.extra else {}),
        }


def network_method(model: nn.Module) -> Synthesize:
    """A trained encoder or direct-learning network as a batched goal -> design map."""
    model.eval()
    dtype = next(iter(model.parameters())).dtype

    def synthesize(g: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return model(torch.as_tensor(g, dtype=dtype)).numpy().astype(np.float64)

    return synthesize


def optimization_method(problem: AbstractProblem, realize: Any, **options: Any) -> Synthesize:
    """Per-goal BFGS through ``realize`` (direct-optimization when it is the surrogate)."""

    def synthesize(g: np.ndarray) -> np.ndarray:
        return direct_optimize(problem, realize, g, **options).theta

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
) -> Evaluation:
    """Designs for ``goals`` from ``synthesize``, re-simulated with the true U and scored.

    Args:
        batched: the method handles a batch at once (networks). If False (per-goal optimization),
            goals are solved one at a time and the mean time per goal is both latency and 1/throughput.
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
        theta = np.concatenate([synthesize(goals[i : i + 1]) for i in range(len(goals))])
        seconds = (time.perf_counter() - t0) / len(goals)
        throughput = 1.0 / seconds
    theta = clip_to_design_space(problem, np.asarray(theta, dtype=np.float64))
    u = data.simulate(problem, theta, workers=workers, scheduler=scheduler)
    return Evaluation(score(problem, theta, u, goals), seconds, throughput, theta, u)


def score(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, goals: np.ndarray) -> dict[str, float]:
    """The problem's metrics on successfully simulated rows, plus the count of failed simulations."""
    ok = np.isfinite(u.reshape(len(u), -1)).all(axis=1)
    metrics = dict(problem.metrics(theta[ok], u[ok], goals[ok])) if ok.any() else {}
    metrics["simulation_failures"] = float((~ok).sum())
    return metrics

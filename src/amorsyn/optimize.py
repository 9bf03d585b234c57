"""Direct-optimization (Eq. 5): per-goal BFGS on L_g(theta, U_hat(theta)) through the surrogate."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import torch
from torch import Tensor, nn

from .nets import as_float64, frozen
from .problem import AbstractProblem


@dataclass(frozen=True)
class OptimizationResult:
    """Designs found per goal and how each optimization ended.

    Attributes:
        theta: designs ``(n, *design_shape)``, clipped into the design space.
        cost: final L_g on the realization model used, ``(n,)``.
        iterations: BFGS iterations per goal, ``(n,)``.
        converged: whether the gradient norm reached ``gtol``, ``(n,)``.
    """

    theta: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


def direct_optimize(
    problem: AbstractProblem,
    realize: nn.Module | Callable[[Tensor], Tensor],
    g: np.ndarray,
    *,
    theta0: np.ndarray | None = None,
    gtol: float = 1e-7,
    maxiter: int | None = None,
    method: str = "BFGS",
    progress: bool = False,
) -> OptimizationResult:
    """Minimize L_g(theta, realize(theta)) for each goal separately with SciPy.

    One ``scipy.optimize.minimize`` per goal, never a sum over goals: summing would couple the
    line searches and distort the per-goal timing the paper reports. The gradient comes from
    autograd in float64 (float32 gradients stall BFGS before gtol = 1e-7).

    Args:
        problem: supplies the cost and the starting design.
        realize: the frozen surrogate (direct-optimization) or any differentiable map theta -> u,
            e.g. the true simulator with adjoint gradients (true-optimization).
        g: goals ``(n, *goal_shape)``.
        theta0: starting designs ``(n, *design_shape)``; default ``problem.initial_design``.
            The optimization runs over ``z`` with ``theta = problem.to_design_space(z)``.
        gtol, maxiter, method: passed to ``scipy.optimize.minimize`` (paper: BFGS, gtol 1e-7).
    """
    from tqdm.auto import tqdm

    if isinstance(realize, nn.Module):
        realize = frozen(as_float64(realize))
    goals = torch.as_tensor(np.asarray(g), dtype=torch.float64)
    designs0 = problem.initial_design(goals) if theta0 is None else torch.as_tensor(theta0, dtype=torch.float64)
    with torch.no_grad():
        start = problem.from_design_space(designs0.to(torch.float64)).numpy()
    shape = problem.design_shape
    out_theta = np.empty((len(goals), *shape))
    out_cost = np.empty(len(goals))
    iterations = np.zeros(len(goals), dtype=int)
    converged = np.zeros(len(goals), dtype=bool)
    options = {"gtol": gtol}
    if maxiter is not None:
        options["maxiter"] = int(maxiter)
    for i in tqdm(range(len(goals)), desc=method, unit="goal", disable=not progress, dynamic_ncols=True):
        gi = goals[i : i + 1]

        def value_and_grad(x: np.ndarray, gi: Tensor = gi) -> tuple[float, np.ndarray]:
            z = torch.tensor(x.reshape(1, *shape), dtype=torch.float64, requires_grad=True)
            design = problem.to_design_space(z)
            cost = problem.cost(design, realize(design), gi).sum()
            (grad,) = torch.autograd.grad(cost, z)
            return float(cost.detach()), grad.numpy().ravel()

        res = scipy.optimize.minimize(value_and_grad, start[i].ravel(), jac=True, method=method,
                                      options=options)
        with torch.no_grad():
            design = problem.to_design_space(torch.as_tensor(res.x.reshape(1, *shape)))
        out_theta[i] = design[0].numpy()
        out_cost[i] = float(res.fun)
        iterations[i] = int(res.nit)
        converged[i] = bool(res.success)
    return OptimizationResult(clip_to_design_space(problem, out_theta), out_cost, iterations, converged)


def clip_to_design_space(problem: AbstractProblem, theta: np.ndarray) -> np.ndarray:
    """Clip designs into the problem's bounds (unbounded problems are returned unchanged)."""
    bounds = problem.design_bounds()
    if bounds is None:
        return theta
    return np.clip(theta, bounds[0], bounds[1])

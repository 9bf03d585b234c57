"""Direct-optimization (Eq. 5): per-goal BFGS on L_g(theta, U_hat(theta)) through the surrogate."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import scipy.optimize
import torch
from torch import Tensor, nn

from ..nn.input_gradient import InputGradientMap, input_gradient_map
from ..nn.nets import frozen_float64
from ..problem.base import AbstractProblem
from ..problem.bounds import into_bounds
from ..problem.conditions import condition_args, realized
from ..problem.protocols import (
    ReparameterizationGradient,
    Reparameterized,
    from_design_space,
    has_cost_gradient,
    to_design_space,
)
from ..progress import progress as bar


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
            e.g. the true simulator with adjoint gradients (true-optimization); (theta, c) -> u
            for a conditioned problem (:mod:`amorsyn.problem.conditions`).
        g: goals ``(n, *goal_shape)``.
        theta0: starting designs ``(n, *design_shape)``; default ``problem.initial_design``.
            The optimization runs over ``z`` with ``theta = problem.to_design_space(z)``, ``z`` of
            the shape ``from_design_space`` gives (a latent space's ``(k,)``: :mod:`amorsyn.nn.latent`).
        gtol: passed to ``scipy.optimize.minimize`` (the paper's 1e-7).
        maxiter: passed to ``scipy.optimize.minimize`` (None: SciPy's default).
        method: passed to ``scipy.optimize.minimize`` (the paper's BFGS).
        progress: show a tqdm progress bar over the goals.
    """

    realize, goals, start = _setup(problem, realize, g, theta0)
    start = start.numpy()
    # the variables' shape is from_design_space's: the design's, or fewer (a latent space's k)
    shape = start.shape[1:]
    out_theta = np.empty((len(goals), *problem.design_shape))
    out_cost = np.empty(len(goals))
    iterations = np.zeros(len(goals), dtype=int)
    converged = np.zeros(len(goals), dtype=bool)
    options = {"gtol": gtol}
    if maxiter is not None:
        options["maxiter"] = int(maxiter)
    model = (input_gradient_map(realize) if isinstance(realize, nn.Module) else None) or realize
    design_of = problem.to_design_space if isinstance(problem, Reparameterized) else None
    written_out = has_cost_gradient(problem)
    for i in bar(range(len(goals)), desc=method, unit="goal", disable=not progress):
        gi = goals[i : i + 1]
        conditions = condition_args(problem, gi)
        if isinstance(model, InputGradientMap) and written_out and not conditions:
            value_and_grad = _written_out(problem, model, design_of, gi, shape)
        else:
            value_and_grad = _recorded(problem, model, design_of, gi, conditions, shape)
        res = scipy.optimize.minimize(value_and_grad, start[i].ravel(), jac=True, method=method, options=options)
        with torch.no_grad():
            design = to_design_space(problem, torch.as_tensor(res.x.reshape(1, *shape)))
        out_theta[i] = design[0].numpy()
        out_cost[i] = float(res.fun)
        iterations[i] = int(res.nit)
        converged[i] = bool(res.success)
    return OptimizationResult(clip_to_design_space(problem, out_theta), out_cost, iterations, converged)


def _recorded(
    problem: AbstractProblem, model: Callable, design_of: Callable | None, gi: Tensor, conditions: tuple, shape: tuple
) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """The cost for goal ``gi`` and its gradient in the optimization variables, through autograd."""

    def value_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
        z = torch.tensor(x.reshape(1, *shape), dtype=torch.float64, requires_grad=True)
        design = z if design_of is None else design_of(z)
        cost = problem.cost(design, model(design, *conditions), gi).sum()
        (grad,) = torch.autograd.grad(cost, z)
        return float(cost.detach()), grad.numpy().ravel()

    return value_and_grad


def _written_out(
    problem: Any, model: InputGradientMap, design_of: Callable | None, gi: Tensor, shape: tuple
) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """As :func:`_recorded`, with the network's and the cost's backward written out (the same
    numbers bit for bit: :mod:`amorsyn.nn.input_gradient`, :class:`~amorsyn.problem.protocols.CostGradient`),
    and the map to the design space's where the problem writes it out too
    (:class:`~amorsyn.problem.protocols.ReparameterizationGradient`; autograd records it otherwise).
    Falls back to autograd where the problem declines (its ``cost_vjp`` returns None)."""
    recorded = _recorded(problem, model, design_of, gi, (), shape)
    written_map = design_of is not None and isinstance(problem, ReparameterizationGradient)
    written_map_of = cast(Any, problem).to_design_space_vjp if written_map else None
    cost_vjp = cast(Any, problem).cost_vjp

    def value_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
        recording = design_of is not None and not written_map
        z = torch.tensor(x.reshape(1, *shape), dtype=torch.float64, requires_grad=recording)
        design, map_backward = z, None
        if written_map_of is not None:
            design, map_backward = written_map_of(z)
        elif design_of is not None:
            design = design_of(z)
        theta = design.detach()
        u, network_backward = model.vjp(theta)
        written = cost_vjp(theta, u, gi)
        if written is None:
            return recorded(x)
        cost, cost_backward = written
        # the gradient autograd starts a sum's backward with: ones, one per goal
        grad_theta, grad_u = cost_backward(torch.ones_like(cost))
        through = network_backward(grad_u)
        grad_theta = through if grad_theta is None else grad_theta + through
        if map_backward is not None:
            grad_theta = map_backward(grad_theta)
        elif recording:
            (grad_theta,) = torch.autograd.grad(design, z, grad_theta)
        return float(cost.sum()), grad_theta.numpy().ravel()

    return value_and_grad


def _setup(
    problem: AbstractProblem, realize: nn.Module | Callable[[Tensor], Tensor], g: np.ndarray, theta0: np.ndarray | None
) -> tuple[Callable[[Tensor], Tensor], Tensor, Tensor]:
    """(float64 frozen realization model, goals, starting point in optimization variables z)."""
    if isinstance(realize, nn.Module):
        realize = frozen_float64(realize)
    goals = torch.as_tensor(np.asarray(g), dtype=torch.float64)
    designs0 = problem.initial_design(goals) if theta0 is None else torch.as_tensor(theta0, dtype=torch.float64)
    with torch.no_grad():
        start = from_design_space(problem, designs0.to(torch.float64))
    return realize, goals, start


def clip_to_design_space(problem: AbstractProblem, theta: np.ndarray) -> np.ndarray:
    """Clip designs into the problem's hard ``design_bounds()``, wrapping their periodic entries
    (:class:`amorsyn.problem.bounds.Bounds`; unbounded problems are returned unchanged); evaluation
    does so to every method's designs. The soft box is never clipped to."""
    return into_bounds(theta, problem.design_bounds())


def direct_optimize_batched(
    problem: AbstractProblem,
    realize: nn.Module | Callable[[Tensor], Tensor],
    g: np.ndarray,
    *,
    theta0: np.ndarray | None = None,
    gtol: float = 1e-7,
    maxiter: int | None = None,
    armijo: float = 1e-4,
    max_backtracks: int = 10,
) -> OptimizationResult:
    """Eq. (5) for many goals at once: one independent BFGS per goal, evaluated as one batch.

    Each goal keeps its own inverse-Hessian estimate, step and stopping test (gradient inf-norm
    below ``gtol``, as SciPy's BFGS); only the network evaluations are shared, so per-call torch
    overhead is paid once per iteration instead of once per goal. SciPy has no batched BFGS, hence
    this implementation; its line search is Armijo backtracking (the BFGS update is skipped when
    the curvature condition y.s > 0 fails) where SciPy uses a Wolfe search, so iteration counts
    differ slightly from :func:`direct_optimize`, which stays the paper's per-goal reference.
    ``maxiter`` None means SciPy's default, 200 x the number of variables.
    """
    realize, goals, start = _setup(problem, realize, g, theta0)
    n, shape = len(goals), start.shape[1:]  # the variables' shape, as in direct_optimize
    x = start.reshape(n, -1).clone()
    d = x.shape[1]
    maxiter = 200 * d if maxiter is None else int(maxiter)

    def value_and_grad(x: Tensor, rows: Tensor) -> tuple[Tensor, Tensor]:
        z = x.detach().reshape(len(rows), *shape).requires_grad_(True)
        design = to_design_space(problem, z)
        cost = problem.cost(design, realized(problem, realize, design, goals[rows]), goals[rows])
        # Rows are independent goals, so the gradient of the sum is each row's own gradient.
        (grad,) = torch.autograd.grad(cost.sum(), z)
        return cost.detach(), grad.reshape(len(rows), d)

    everyone = torch.arange(n)
    f, grad = value_and_grad(x, everyone)
    hess_inv = torch.eye(d, dtype=torch.float64).repeat(n, 1, 1)
    iterations = torch.zeros(n, dtype=torch.long)
    converged = grad.abs().amax(1) <= gtol
    active = ~converged
    first = torch.ones(n, dtype=torch.bool)
    for _ in range(maxiter):
        rows = torch.nonzero(active).squeeze(1)
        if not len(rows):
            break
        gr, h = grad[rows], hess_inv[rows]
        direction = -(h @ gr[:, :, None]).squeeze(2)
        slope = (direction * gr).sum(1)
        uphill = slope >= 0  # lost positive definiteness: restart from steepest descent
        if uphill.any():
            h[uphill] = torch.eye(d, dtype=torch.float64)
            direction[uphill], slope[uphill] = -gr[uphill], -(gr[uphill] ** 2).sum(1)
        # SciPy's first step, min(1, 1.01 / |g|); 1 afterwards.
        step = torch.where(
            first[rows], torch.clamp(1.01 / gr.norm(dim=1), max=1.0), torch.ones(len(rows), dtype=torch.float64)
        )
        new_f, new_grad = torch.empty_like(f[rows]), torch.empty_like(gr)
        pending = torch.ones(len(rows), dtype=torch.bool)
        for _ in range(max_backtracks):
            idx = torch.nonzero(pending).squeeze(1)
            trial = x[rows[idx]] + step[idx, None] * direction[idx]
            tf, tg = value_and_grad(trial, rows[idx])
            ok = torch.isfinite(tf) & (tf <= f[rows[idx]] + armijo * step[idx] * slope[idx])
            new_f[idx[ok]], new_grad[idx[ok]] = tf[ok], tg[ok]
            pending[idx[ok]] = False
            # Backtrack to the minimizer of the quadratic through f(0), f'(0) and f(step), kept in
            # [0.1, 0.5] x step (Nocedal & Wright 3.5); a non-finite trial just halves.
            bad = idx[~ok]
            a, fa, f0, d0 = step[bad], tf[~ok], f[rows[bad]], slope[bad]
            quad = -d0 * a * a / (2.0 * (fa - f0 - d0 * a))
            quad = torch.where(torch.isfinite(quad), quad, 0.5 * a)
            step[bad] = torch.minimum(torch.maximum(quad, 0.1 * a), 0.5 * a)
            if not pending.any():
                break
        stuck = pending  # no decrease found: precision loss, stop this goal where it is
        moved = ~stuck
        r = rows[moved]
        s = step[moved, None] * direction[moved]
        y = new_grad[moved] - grad[r]
        x[r] += s
        f[r], grad[r] = new_f[moved], new_grad[moved]
        iterations[rows] += 1
        ys = (y * s).sum(1)
        curved = ys > 1e-12 * s.norm(dim=1) * y.norm(dim=1)
        hm = h[moved]
        # Nocedal & Wright (6.20): scale the first inverse-Hessian estimate by y.s / y.y.
        scale = torch.where(first[r] & curved, ys / (y * y).sum(1).clamp_min(1e-300), torch.ones_like(ys))
        hm = hm * scale[:, None, None]
        rho = torch.where(curved, 1.0 / ys.clamp_min(1e-300), torch.zeros_like(ys))
        eye = torch.eye(d, dtype=torch.float64)
        left = eye - rho[:, None, None] * s[:, :, None] * y[:, None, :]
        updated = left @ hm @ left.transpose(1, 2) + rho[:, None, None] * s[:, :, None] * s[:, None, :]
        hess_inv[r] = torch.where(curved[:, None, None], updated, hm)
        first[r] = False
        done = grad[rows].abs().amax(1) <= gtol
        converged[rows] = done
        active[rows] = ~(done | stuck)
    with torch.no_grad():
        theta = to_design_space(problem, x.reshape(n, *shape)).numpy()
    return OptimizationResult(clip_to_design_space(problem, theta), f.numpy(), iterations.numpy(), converged.numpy())

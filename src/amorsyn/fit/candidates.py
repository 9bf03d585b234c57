"""Several solutions per goal: K encoder heads trained through the surrogate, ranked by its cost.

One feed-forward design per goal cannot switch between distinct solutions (throw high or low,
pass an obstacle left or right); near the switch it averages them and fails. K heads trained
with a relaxed winner-takes-all loss (multiple-choice learning: the best head's cost plus a small
share of every head's cost, so no head dies) and a hinge that keeps heads at least ``margin``
apart in the normalized design space learn different valid solutions. At inference every head
proposes a design and the surrogate's cost ranks them, best first.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..config import TrainConfig
from ..data.dataset import Dataset
from ..nn.nets import frozen
from ..problem.base import AbstractProblem
from ..problem.conditions import realized
from ..problem.protocols import refinement_problem, training_goals
from .optimize import clip_to_design_space, direct_optimize
from .train import FitResult, batched_mean, dataset_tensors, fit_model, initial_model, module_on, training_device


class CandidateEncoder(nn.Module):
    """K encoders side by side: goals ``(n, *goal_shape)`` -> designs ``(n, K, *design_shape)``."""

    def __init__(self, heads: list[nn.Module]):
        super().__init__()
        self.heads = nn.ModuleList(heads)

    @property
    def k(self) -> int:
        return len(self.heads)

    def forward(self, g: Tensor) -> Tensor:
        return torch.stack([head(g) for head in self.heads], dim=1)


def make_candidate_encoder(problem: AbstractProblem, data: Dataset | None, k: int, **architecture: Any):
    if k < 1:
        raise ValueError(f"the number of candidates must be at least 1, got {k}")
    return CandidateEncoder([problem.make_encoder(data, **architecture) for _ in range(k)])


def _normalized(problem: AbstractProblem, theta: Tensor) -> Tensor:
    bounds = problem.design_bounds()
    flat = theta.flatten(2)  # (n, K, D)
    if bounds is None:
        return flat
    low, high = (torch.as_tensor(b, dtype=theta.dtype, device=theta.device).flatten() for b in bounds)
    return (flat - low) / (high - low)


def candidate_costs(problem: AbstractProblem, surrogate: nn.Module, g: Tensor, theta: Tensor) -> Tensor:
    """Surrogate cost of every candidate, ``(n, K)``, for designs ``(n, K, *design_shape)``."""
    n, k = theta.shape[:2]
    flat = theta.reshape(n * k, *theta.shape[2:])
    goals = g.repeat_interleave(k, dim=0)
    return problem.cost(flat, realized(problem, surrogate, flat, goals), goals).reshape(n, k)


def spread_penalty(problem: AbstractProblem, theta: Tensor, margin: float) -> Tensor:
    """Mean over pairs of heads of max(margin - rms distance, 0)^2 in the normalized design space, ``(n,)``."""
    z = _normalized(problem, theta)
    k = z.shape[1]
    if k < 2:
        return z.new_zeros(z.shape[0])
    diff = z[:, :, None] - z[:, None, :]  # (n, K, K, D)
    rms = diff.pow(2).mean(-1).add(1e-12).sqrt()
    pairs = torch.triu_indices(k, k, offset=1)
    return torch.relu(margin - rms[:, pairs[0], pairs[1]]).pow(2).mean(1)


def fit_candidates(
    problem: AbstractProblem,
    surrogate: nn.Module,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    *,
    k: int,
    margin: float = 0.1,
    spread_weight: float = 1.0,
    relax: float = 1.0,
    init: nn.Module | None = None,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Fit a K-head encoder through the frozen surrogate (multiple-choice loss plus spread hinge).

    Loss per goal: min_k c_k + relax * mean_k c_k + spread_weight * spread_penalty, where c_k is the
    surrogate cost L_g of head k. The validation figure is the best head's cost.
    ``checkpoint``: resume file, written after every epoch (see :func:`amorsyn.fit.train.train_loop`).
    """
    device = training_device(config)
    torch.manual_seed(config.seed)
    surrogate = module_on(frozen(surrogate), device)
    model = initial_model(init, lambda: make_candidate_encoder(problem, train, k, **config.architecture))
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    val_goals = training_goals(
        problem, vtheta, vu, vg, torch.Generator().manual_seed(config.seed + 1), supervised=False
    )

    def loss(rows: Tensor, generator: torch.Generator) -> Tensor:
        goals = training_goals(problem, theta[rows], u[rows], g[rows], generator, supervised=False)
        designs = model(goals)
        costs = candidate_costs(problem, surrogate, goals, designs)
        total = costs.min(1).values + relax * costs.mean(1)
        return (total + spread_weight * spread_penalty(problem, designs, margin)).mean()

    def best_cost(rows: slice) -> Tensor:
        goals = val_goals[rows]
        return candidate_costs(problem, surrogate, goals, model(goals)).min(1).values

    return fit_model(
        model,
        loss,
        lambda: batched_mean(best_cost, len(val)),
        len(train),
        config,
        desc=f"encoder x{k}",
        progress=progress,
        checkpoint=checkpoint,
    )


def ranked_candidates(
    problem: AbstractProblem, model: nn.Module, surrogate: nn.Module, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Candidates ``(n, K, *design_shape)`` sorted by surrogate cost (best first), and the costs ``(n, K)``."""
    dtype = next(iter(model.parameters())).dtype
    with torch.inference_mode():
        goals = torch.as_tensor(g, dtype=dtype)
        designs = model(goals)
        if tuple(designs.shape[1:]) == tuple(problem.design_shape):
            designs = designs[:, None]  # a single-head encoder
        costs = candidate_costs(problem, surrogate, goals.to(designs.dtype), designs)
        order = costs.argsort(dim=1)
        designs = torch.take_along_dim(designs, order.reshape(*order.shape, *[1] * len(problem.design_shape)), 1)
        costs = torch.take_along_dim(costs, order, 1)
    return designs.double().numpy(), costs.double().numpy()


def refine_candidates(
    problem: AbstractProblem, surrogate: nn.Module, g: np.ndarray, candidates: np.ndarray, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """``steps`` BFGS iterations through the surrogate from every candidate; re-ranked, best first."""

    n, k = candidates.shape[:2]
    flat = clip_to_design_space(problem, candidates.reshape(n * k, *candidates.shape[2:]))
    result = direct_optimize(
        refinement_problem(problem), surrogate, np.repeat(g, k, axis=0), theta0=flat, maxiter=steps
    )
    theta = result.theta.reshape(candidates.shape)
    cost = result.cost.reshape(n, k)
    order = np.argsort(cost, axis=1)
    return (
        np.take_along_axis(theta, order.reshape(n, k, *[1] * (theta.ndim - 2)), 1),
        np.take_along_axis(cost, order, 1),
    )

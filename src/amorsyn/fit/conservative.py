"""A conservative surrogate, in the manner of COMs (Trabucco et al., ICML 2021): fitted to the data,
and pushed to rate worse the designs a gradient descent on its own cost finds.

A surrogate fitted by least squares (Eq. 2) is free to rate designs off the data as excellent, and
an encoder trained through it goes there. Here each training batch also takes its data designs
a few steps down the cost through the current surrogate (the designs an encoder would be drawn
to, kept in the design bounds), and the loss adds ``alpha`` times the mean cost the surrogate
gives them minus the mean cost it gives the data designs: minimizing it raises the surrogate's
cost where the descent went and holds it where the data are. ``alpha = 0`` is Eq. 2's fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from ..config import TrainConfig
from ..data.dataset import Dataset
from ..problem.base import AbstractProblem
from ..problem.conditions import realized
from ..problem.protocols import surrogate_space
from .train import FitResult, batched_mean, dataset_tensors, fit_model, initial_model, surrogate_error, training_device


def descended_designs(
    problem: AbstractProblem, surrogate: nn.Module, theta: Tensor, g: Tensor, steps: int, step_size: float
) -> Tensor:
    """``steps`` signed-gradient steps of ``step_size`` (times the bounds' width, where there are
    bounds) down the cost through ``surrogate`` from ``theta`` for goals ``g``, inside the bounds;
    returned detached (the surrogate's parameters get no gradient from the search)."""
    bounds = problem.design_bounds()
    low = high = None
    scale: Tensor | float = 1.0
    if bounds is not None:
        low, high = (torch.as_tensor(np.asarray(b), dtype=theta.dtype, device=theta.device) for b in bounds)
        scale = high - low
    x = theta.detach().clone()
    for _ in range(steps):
        x.requires_grad_(True)
        cost = problem.cost(x, realized(problem, surrogate, x, g), g).sum()
        (grad,) = torch.autograd.grad(cost, x)
        # the sign: one step size for every design, however steep the surrogate is there
        x = (x - step_size * scale * grad.sign()).detach()
        if low is not None and high is not None:
            x = torch.maximum(torch.minimum(x, high), low)
    return x


def fit_conservative_surrogate(
    problem: AbstractProblem,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    alpha: float,
    *,
    steps: int = 5,
    step_size: float = 0.05,
    init: nn.Module | None = None,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Eq. (2) plus the conservative term (module docstring), validated on the squared error alone
    (in ``problem.surrogate_space``, as :func:`amorsyn.fit.train.fit_surrogate`)."""
    if alpha < 0:
        raise ValueError(f"alpha must be >= 0 (alpha < 0 makes the surrogate optimistic), got {alpha}")
    device = training_device(config)
    torch.manual_seed(config.seed)
    model = initial_model(init, lambda: problem.make_surrogate(train, **config.architecture))
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    space = surrogate_space(problem)
    u, vu = space(u), space(vu)

    def error(theta: Tensor, g: Tensor, target: Tensor) -> Tensor:
        return surrogate_error(space(realized(problem, model, theta, g)), target)

    def loss(rows: Tensor, _: torch.Generator) -> Tensor:
        fit = error(theta[rows], g[rows], u[rows]).mean()
        if not alpha:
            return fit
        found = descended_designs(problem, model, theta[rows], g[rows], steps, step_size)
        at_found = problem.cost(found, realized(problem, model, found, g[rows]), g[rows]).mean()
        at_data = problem.cost(theta[rows], realized(problem, model, theta[rows], g[rows]), g[rows]).mean()
        return fit + alpha * (at_data - at_found)

    return fit_model(
        model,
        loss,
        lambda: batched_mean(lambda r: error(vtheta[r], vg[r], vu[r]), len(val)),
        len(train),
        config,
        desc=f"surrogate (conservative, alpha {alpha:g})",
        progress=progress,
        checkpoint=checkpoint,
    )

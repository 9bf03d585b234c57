"""A pessimistic surrogate: the encoder trained on an ensemble's mean cost plus k times its spread.

Surrogates fitted from different seeds agree where the data are and disagree where they end, and
an encoder trained through one of them (Eq. 3) is drawn to where that one is wrong in its favour.
Here the encoder's cost of a design is its cost under each member's prediction, averaged over
the members, plus ``k`` times the members' standard deviation of it: designs the members
disagree on cost more, so the encoder stays where they agree (``k = 0``: the ensemble's mean
cost). The spread is taken of the cost, not of the prediction, so the penalty points the way the
cost does for any problem. The members are fitted one by one with :func:`amorsyn.fit.train.fit_surrogate`
(:mod:`amorsyn.fit.ensemble` stacks fits, but not a conditioned problem's).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

from ..config import TrainConfig
from ..data.dataset import Dataset
from ..nn.nets import frozen
from ..problem.base import AbstractProblem
from ..problem.conditions import realized
from ..problem.protocols import training_goals
from .train import (
    FitResult,
    batched_mean,
    dataset_tensors,
    fit_model,
    fit_surrogate,
    initial_model,
    module_on,
    training_device,
)


class MeanSurrogate(nn.Module):
    """The members' mean prediction, as one surrogate (to judge an ensemble's designs by)."""

    def __init__(self, members: Sequence[nn.Module]):
        super().__init__()
        self.members = nn.ModuleList(members)

    def forward(self, theta: Tensor, *conditions: Tensor) -> Tensor:
        return torch.stack([m(theta, *conditions) for m in self.members]).mean(0)


def fit_surrogates(
    problem: AbstractProblem,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    members: int,
    *,
    progress: bool = True,
    checkpoints: Path | None = None,
) -> list[nn.Module]:
    """``members`` surrogates fitted alike but from seeds ``config.seed``, ``config.seed + 1``, ...
    (``checkpoints``: a directory of their resume files)."""
    if members < 1:
        raise ValueError(f"an ensemble needs at least one member, got {members}")
    fits = []
    for i in range(members):
        checkpoint = None if checkpoints is None else Path(checkpoints) / f"surrogate-{i}.resume.pt"
        member = dataclasses.replace(config, seed=config.seed + i)
        fits.append(fit_surrogate(problem, train, val, member, progress=progress, checkpoint=checkpoint).model)
    return fits


def pessimistic_cost(
    problem: AbstractProblem, surrogates: Sequence[nn.Module], designs: Tensor, goals: Tensor, k: float
) -> Tensor:
    """Per design, ``(n,)``: the mean over the members of the cost under each one's prediction,
    plus ``k`` times their standard deviation of it (one member: its cost, no spread)."""
    costs = torch.stack([problem.cost(designs, realized(problem, s, designs, goals), goals) for s in surrogates])
    if len(surrogates) == 1 or k == 0:
        return costs.mean(0)
    return costs.mean(0) + k * costs.std(0)


def fit_pessimistic_encoder(
    problem: AbstractProblem,
    surrogates: Sequence[nn.Module],
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    k: float,
    *,
    init: nn.Module | None = None,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Eq. (3) through the frozen ensemble's :func:`pessimistic_cost`: as
    :func:`amorsyn.fit.train.fit_encoder`, on freshly drawn goals every step (``training_goals``) and
    validated on the same cost."""
    if k < 0:
        raise ValueError(f"the pessimism k must be >= 0 (k < 0 rewards disagreement), got {k}")
    if not surrogates:
        raise ValueError("a pessimistic encoder needs at least one surrogate")
    device = training_device(config)
    torch.manual_seed(config.seed)
    members = [module_on(frozen(s), device) for s in surrogates]
    model = initial_model(init, lambda: problem.make_encoder(train, **config.architecture))
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    val_goals = training_goals(
        problem, vtheta, vu, vg, torch.Generator().manual_seed(config.seed + 1), supervised=False
    )

    def cost(goals: Tensor) -> Tensor:
        return pessimistic_cost(problem, members, model(goals), goals, k)

    def loss(rows: Tensor, generator: torch.Generator) -> Tensor:
        return cost(training_goals(problem, theta[rows], u[rows], g[rows], generator, supervised=False)).mean()

    return fit_model(
        model,
        loss,
        lambda: batched_mean(lambda r: cost(val_goals[r]), len(val)),
        len(train),
        config,
        desc=f"encoder (pessimism {k:g}, {len(members)} surrogates)",
        progress=progress,
        checkpoint=checkpoint,
    )

"""The paper's three learned maps: surrogate (Eq. 2), encoder (Eq. 3), direct-learning (Eq. 4)."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from .config import TrainConfig
from .data import Dataset, atomic_torch_save
from .nets import frozen
from .problem import AbstractProblem


@dataclass
class FitResult:
    """A trained module (eval mode, best validation epoch) and its per-epoch history."""

    model: nn.Module
    history: dict[str, list[float]]
    best_epoch: int
    seconds: float


@contextmanager
def denormals_flushed(on: bool) -> Iterator[None]:
    """Within the block, subnormal floats are flushed to zero if ``on`` (see ``TrainConfig``)."""
    if not on:
        yield
        return
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def _tensors(data: Dataset) -> tuple[Tensor, Tensor, Tensor]:
    f = torch.get_default_dtype()
    return (torch.as_tensor(data.theta, dtype=f), torch.as_tensor(data.u, dtype=f),
            torch.as_tensor(data.g, dtype=f))


def _fit(
    model: nn.Module,
    loss: Callable[[Tensor, torch.Generator], Tensor],
    n_train: int,
    val_loss: Callable[[], float],
    config: TrainConfig,
    desc: str,
    progress: bool,
    checkpoint: Path | None = None,
) -> FitResult:
    """Adam with an exponential schedule; validate every epoch and keep the best state.

    ``loss(rows, generator)`` returns the mean loss of the training rows ``rows``.
    ``checkpoint``: a file where the whole training state (weights, optimizer, schedule, random
    stream, history, best state) is written atomically after every epoch; if it exists, training
    resumes after its last epoch, and the result is the same as an uninterrupted run's.
    """
    from tqdm.auto import tqdm

    generator = torch.Generator().manual_seed(config.seed)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay,
                           fused=config.fused_adam or None)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=config.lr_decay)
    history: dict[str, list[float]] = {"train": [], "val": [], "lr": []}
    best, best_state, best_epoch = math.inf, copy.deepcopy(model.state_dict()), -1
    identity = {"desc": desc, "n_train": n_train, "config": config.to_dict()}
    first_epoch, elapsed = 0, 0.0
    if checkpoint is not None and Path(checkpoint).is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
        if state.get("identity") == identity:  # a checkpoint of another fit is ignored and replaced
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["schedule"])
            generator.set_state(state["generator"])
            history, best, best_state = state["history"], state["best"], state["best_state"]
            best_epoch, first_epoch, elapsed = state["best_epoch"], state["epoch"] + 1, state["seconds"]
    t0 = time.perf_counter() - elapsed
    bar = tqdm(range(first_epoch, config.epochs), desc=desc, unit="epoch", disable=not progress,
               dynamic_ncols=True, initial=first_epoch, total=config.epochs)
    with denormals_flushed(config.flush_denormal):
        for epoch in bar:
            model.train()
            order = torch.randperm(n_train, generator=generator)
            total, count = 0.0, 0
            for start in range(0, n_train, config.batch_size):
                rows = order[start : start + config.batch_size]
                value = loss(rows, generator)
                opt.zero_grad(set_to_none=True)
                value.backward()
                opt.step()
                total += float(value.detach()) * len(rows)
                count += len(rows)
            history["lr"].append(opt.param_groups[0]["lr"])
            sched.step()
            model.eval()
            with torch.no_grad():
                val = float(val_loss())
            history["train"].append(total / max(count, 1))
            history["val"].append(val)
            if val < best:  # NaN never counts as better
                best, best_state, best_epoch = val, copy.deepcopy(model.state_dict()), epoch
            bar.set_postfix(train=f"{history['train'][-1]:.3g}", val=f"{val:.3g}")
            if checkpoint is not None:
                atomic_torch_save(Path(checkpoint), {
                    "identity": identity, "epoch": epoch, "seconds": time.perf_counter() - t0,
                    "model": model.state_dict(), "optimizer": opt.state_dict(), "schedule": sched.state_dict(),
                    "generator": generator.get_state(), "history": history, "best": best,
                    "best_state": best_state, "best_epoch": best_epoch})
    model.load_state_dict(best_state)
    model.eval()
    return FitResult(model, history, best_epoch, time.perf_counter() - t0)


def _batched_mean(fn: Callable[[slice], Tensor], n: int, batch: int = 4096) -> float:
    total = 0.0
    for start in range(0, n, batch):
        rows = slice(start, min(n, start + batch))
        total += float(fn(rows).sum())
    return total / max(n, 1)


def _start(init: nn.Module | None, make: Callable[[], nn.Module]) -> nn.Module:
    """A fresh network, or a trainable copy of ``init`` to fine-tune (``init`` is not modified)."""
    if init is None:
        return make()
    model = copy.deepcopy(init)
    for p in model.parameters():
        p.requires_grad_(True)
    return model


def fit_surrogate(
    problem: AbstractProblem,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    *,
    init: nn.Module | None = None,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Eq. (2): fit U_hat(theta) ~ u by least squares on the true simulator's data.

    ``init``: fine-tune a copy of this surrogate instead of starting from scratch.
    ``checkpoint``: resume file, written after every epoch (see :func:`_fit`).
    """
    torch.manual_seed(config.seed)
    model = _start(init, lambda: problem.make_surrogate(train, **config.architecture))
    theta, u, _ = _tensors(train)
    vtheta, vu, _ = _tensors(val)

    def sq_error(model_theta: Tensor, target: Tensor) -> Tensor:  # per-sample mean squared error
        return (model(model_theta) - target).pow(2).flatten(1).mean(1)

    return _fit(
        model,
        lambda rows, _: sq_error(theta[rows], u[rows]).mean(),
        len(train),
        lambda: _batched_mean(lambda r: sq_error(vtheta[r], vu[r]), len(val)),
        config,
        "surrogate",
        progress,
        checkpoint,
    )


def fit_encoder(
    problem: AbstractProblem,
    surrogate: nn.Module,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    *,
    init: nn.Module | None = None,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Eq. (3): fit phi(g) minimizing L_g(phi(g), U_hat(phi(g))) through the frozen surrogate.

    The surrogate's parameters are never updated (gradients flow through it to the encoder only).
    ``init``: fine-tune a copy of this encoder instead of starting from scratch.
    """
    torch.manual_seed(config.seed)
    frozen(surrogate)
    model = _start(init, lambda: problem.make_encoder(train, **config.architecture))
    theta, u, g = _tensors(train)
    vtheta, vu, vg = _tensors(val)
    val_goals = problem.training_goals(vtheta, vu, vg, torch.Generator().manual_seed(config.seed + 1),
                                       supervised=False)

    def cost(goals: Tensor) -> Tensor:
        designs = model(goals)
        return problem.cost(designs, surrogate(designs), goals)

    def loss(rows: Tensor, generator: torch.Generator) -> Tensor:
        goals = problem.training_goals(theta[rows], u[rows], g[rows], generator, supervised=False)
        return cost(goals).mean()

    return _fit(model, loss, len(train), lambda: _batched_mean(lambda r: cost(val_goals[r]), len(val)),
                config, "encoder", progress, checkpoint)


def fit_direct(
    problem: AbstractProblem, train: Dataset, val: Dataset, config: TrainConfig, *, progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Eq. (4): direct-learning, supervised g -> theta with ||theta - phi(g)||^2 + reg_weight R(phi(g))."""
    torch.manual_seed(config.seed)
    model = problem.make_encoder(train, **config.architecture)
    theta, u, g = _tensors(train)
    vtheta, vu, vg = _tensors(val)
    val_goals = problem.training_goals(vtheta, vu, vg, torch.Generator().manual_seed(config.seed + 1),
                                       supervised=True)

    def supervised_cost(goals: Tensor, target: Tensor) -> Tensor:
        designs = model(goals)
        cost = (designs - target).pow(2).flatten(1).sum(1)
        if problem.reg_weight:
            cost = cost + problem.reg_weight * problem.regularizer(designs)
        return cost

    def loss(rows: Tensor, generator: torch.Generator) -> Tensor:
        goals = problem.training_goals(theta[rows], u[rows], g[rows], generator, supervised=True)
        return supervised_cost(goals, theta[rows]).mean()

    return _fit(model, loss, len(train),
                lambda: _batched_mean(lambda r: supervised_cost(val_goals[r], vtheta[r]), len(val)),
                config, "direct-learning", progress, checkpoint)


def parameters_snapshot(module: nn.Module) -> dict[str, np.ndarray]:
    """Copies of every parameter and buffer, for bit-identity checks."""
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}

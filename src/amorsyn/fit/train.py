"""The paper's three learned maps, surrogate (Eq. 2), encoder (Eq. 3) and direct-learning (Eq. 4),
and the one training loop every fit runs (:func:`train_loop`): a lone network, a K-head encoder
(:mod:`amorsyn.fit.candidates`) or M stacked networks trained side by side (:mod:`amorsyn.fit.ensemble`)."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..config import TrainConfig
from ..data.dataset import Dataset
from ..data.files import atomic_torch_save
from ..nn.nets import frozen
from ..problem.base import AbstractProblem
from ..problem.conditions import realized
from ..problem.protocols import surrogate_space, training_goals
from ..progress import progress as progress_bar


@dataclass
class FitResult:
    """A trained module (eval mode, on the CPU, at its best validation epoch) and its per-epoch history."""

    model: nn.Module
    history: dict[str, list[float]]
    best_epoch: int
    seconds: float


@dataclass
class LoopResult:
    """What :func:`train_loop` returns besides the trained model: per member its history
    (``train``, ``val``, ``lr`` per epoch) and best epoch, and the wall time of the whole fit."""

    histories: list[dict[str, list[float]]]
    best_epochs: list[int]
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


def training_device(config: TrainConfig) -> torch.device:
    """``config.device`` as a torch device this machine has.

    Raises:
        ValueError: (one line) a device torch does not know or has no backend for here.
    """
    try:
        device = torch.device(config.device)
        if device.type == "meta":
            raise RuntimeError("the meta device holds no data")
        torch.empty(0, device=device)
    except (RuntimeError, AssertionError) as e:  # unknown name, or torch built without that backend
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0].split(". ")[0][:200]
        raise ValueError(f"training device {config.device!r} is not available: {reason}") from None
    return device


def dataset_tensors(data: Dataset, device: torch.device | str = "cpu") -> tuple[Tensor, Tensor, Tensor]:
    """A dataset as tensors of the default dtype on ``device``.

    Returns:
        Designs ``(n, *design_shape)``, realizations ``(n, *realization_shape)``, goals ``(n, *goal_shape)``.
    """
    f = torch.get_default_dtype()
    theta, u, g = (torch.as_tensor(x, dtype=f).to(device) for x in (data.theta, data.u, data.g))
    return theta, u, g


def module_on(module: nn.Module, device: torch.device) -> nn.Module:
    """``module`` itself if all its tensors are on ``device``, else a copy moved there (the
    caller's module stays where it is)."""
    if all(t.device == device for t in (*module.parameters(), *module.buffers())):
        return module
    return copy.deepcopy(module).to(device)


def batched_mean(fn: Callable[[slice], Tensor], n: int, batch: int = 4096) -> float:
    """Mean over ``n`` rows of a per-row value, evaluated ``batch`` rows at a time (bounded memory).

    Args:
        fn: ``fn(rows)``: the values ``(len(rows),)`` of the rows in the slice ``rows``.
        n: number of rows.
        batch: rows per call.

    Returns:
        The mean, summed in float64.
    """
    total = 0.0
    for start in range(0, n, batch):
        rows = slice(start, min(n, start + batch))
        total += float(fn(rows).sum())
    return total / max(n, 1)


def initial_model(init: nn.Module | None, make: Callable[[], nn.Module]) -> nn.Module:
    """A fresh network ``make()``, or a trainable copy of ``init`` to fine-tune (``init`` is not modified)."""
    if init is None:
        return make()
    model = copy.deepcopy(init)
    for p in model.parameters():
        p.requires_grad_(True)
    return model


def _per_member(state: Mapping[str, Tensor], stacked: bool) -> Mapping[str, Tensor]:
    """Views of a state dict with the member dimension first (a lone model: one member)."""
    return state if stacked else {k: v.unsqueeze(0) for k, v in state.items()}


def _host(x: Tensor | float, dtype: torch.dtype) -> Tensor:
    """``x`` on the host in ``dtype`` (not every device has float64); a float is not rounded on the way."""
    return torch.as_tensor(x.detach().cpu() if isinstance(x, Tensor) else x, dtype=dtype)


def train_loop(
    model: nn.Module,
    loss: Callable[[Tensor, Sequence[torch.Generator]], Tensor],
    val_loss: Callable[[], Tensor | float],
    n_train: int,
    config: TrainConfig,
    *,
    desc: str,
    seeds: Sequence[int] | None = None,
    identity: Mapping[str, Any] | None = None,
    history_dtype: torch.dtype = torch.float64,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> LoopResult:
    """Adam on ``model``'s trainable parameters with an exponential schedule, validated every epoch.

    ``model`` is one network (``seeds`` None: one member, seeded by ``config.seed``) or M networks
    stacked along the leading dimension of every tensor of its ``state_dict`` (``seeds``: one per
    member). Every epoch each member's training rows are shuffled by its own generator (seeded with
    its seed) and cut into batches of ``config.batch_size``; the summed member losses are
    minimized, so each member's gradient is its own loss's. Before each epoch every submodule with a
    ``start_epoch(epoch, epochs)`` method is told which it is (continuation schedules, as
    :class:`amorsyn.nn.projection.FilteredProjection`'s). After every epoch ``val_loss`` is taken
    (eval mode, no gradients) and each member's state at its lowest validation loss is kept (NaN
    never counts as better); at the end that state is loaded and the model left in eval mode.

    Args:
        model: moved to ``config.device`` and trained there in place.
        loss: ``loss(rows, generators)``: the members' mean losses ``(M,)`` (a lone model may return
            a scalar) of their training rows ``rows`` ``(M, b)``, int64 on the device; ``generators``
            the members' random streams (for goal redraws).
        val_loss: the members' validation losses ``(M,)`` (a lone model: a float or a scalar).
        n_train: number of training rows.
        config: the schedule (epochs, batch_size, lr, lr_decay, weight_decay, fused_adam,
            flush_denormal, device); ``config.seed`` seeds a lone model's stream.
        desc: what is fitted: the progress bar's label, and part of the resume identity.
        seeds: one per stacked member; None for a lone model.
        identity: more of what makes the fit itself (e.g. the members' problems), for the resume check.
        history_dtype: dtype the epoch's training losses are summed in for the history.
        progress: show a tqdm progress bar.
        checkpoint: a file where the whole training state (weights, optimizer, schedule, random
            streams, histories, best states) is written atomically after every epoch. If it holds
            the state of the same fit (``desc``, ``n_train``, ``config.recipe()``, seeds and
            ``identity``: not the device), training resumes after its last epoch with the same result
            as an uninterrupted run; a checkpoint of another fit is ignored and replaced.

    Returns:
        The members' histories and best epochs, and the seconds spent (over all resumed runs).
    """

    device = training_device(config)
    stacked = seeds is not None
    seeds = list(seeds) if stacked else [config.seed]
    n_members = len(seeds)
    model.to(device)
    # host generators: the same batches and goal draws on every device
    generators = [torch.Generator().manual_seed(s) for s in seeds]
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay, fused=config.fused_adam or None)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=config.lr_decay)
    histories: list[dict[str, list[float]]] = [{"train": [], "val": [], "lr": []} for _ in seeds]
    best, best_epochs = [math.inf] * n_members, [-1] * n_members
    best_state = copy.deepcopy(model.state_dict())
    this_fit = {
        "desc": desc,
        "n_train": n_train,
        "recipe": config.recipe(),
        "seeds": seeds if stacked else None,
        **(identity or {}),
    }
    first_epoch, elapsed = 0, 0.0
    if checkpoint is not None and Path(checkpoint).is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
        if state.get("identity") == this_fit:  # a checkpoint of another fit is ignored and replaced
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["schedule"])
            for generator, saved in zip(generators, state["generators"], strict=True):
                generator.set_state(saved)
            histories, best, best_state = state["histories"], state["best"], state["best_state"]
            best_epochs, first_epoch, elapsed = state["best_epochs"], state["epoch"] + 1, state["seconds"]
    t0 = time.perf_counter() - elapsed
    bar = progress_bar(
        range(first_epoch, config.epochs),
        desc=desc,
        unit="epoch",
        disable=not progress,
        initial=first_epoch,
        total=config.epochs,
    )
    with denormals_flushed(config.flush_denormal):
        for epoch in bar:
            model.train()
            for module in model.modules():  # a schedule by epoch, such as amorsyn.nn.projection's continuation
                start_epoch = getattr(module, "start_epoch", None)
                if callable(start_epoch):
                    start_epoch(epoch, config.epochs)
            order = torch.stack([torch.randperm(n_train, generator=g) for g in generators]).to(device)
            total = torch.zeros(n_members, dtype=history_dtype)
            for start in range(0, n_train, config.batch_size):
                rows = order[:, start : start + config.batch_size]
                losses = loss(rows, generators).reshape(n_members)
                opt.zero_grad(set_to_none=True)
                losses.sum().backward()
                opt.step()
                total += _host(losses, history_dtype) * rows.shape[1]
            lr = opt.param_groups[0]["lr"]
            sched.step()
            model.eval()
            with torch.no_grad():
                val = _host(val_loss(), torch.float64).reshape(n_members)
            current, kept = _per_member(model.state_dict(), stacked), _per_member(best_state, stacked)
            for i, history in enumerate(histories):
                history["lr"].append(lr)
                history["train"].append(float(total[i]) / max(n_train, 1))
                history["val"].append(float(val[i]))
                if float(val[i]) < best[i]:  # NaN never counts as better
                    best[i], best_epochs[i] = float(val[i]), epoch
                    for k, v in current.items():
                        kept[k][i].copy_(v[i])
            bar.set_postfix(train=f"{float(total.mean()) / max(n_train, 1):.3g}", val=f"{float(val.mean()):.3g}")
            if not torch.isfinite(total).any() and not all(bool(torch.isfinite(p).all()) for p in params):
                # every member diverged: NaN weights stay NaN under Adam, so no later epoch can
                # improve on the states kept; stop instead of spending the remaining epochs
                break
            if checkpoint is not None:
                atomic_torch_save(
                    Path(checkpoint),
                    {
                        "identity": this_fit,
                        "epoch": epoch,
                        "seconds": time.perf_counter() - t0,
                        "model": model.state_dict(),
                        "optimizer": opt.state_dict(),
                        "schedule": sched.state_dict(),
                        "generators": [g.get_state() for g in generators],
                        "histories": histories,
                        "best": best,
                        "best_state": best_state,
                        "best_epochs": best_epochs,
                    },
                )
    model.load_state_dict(best_state)
    model.eval()
    return LoopResult(histories, best_epochs, time.perf_counter() - t0)


def fit_model(
    model: nn.Module,
    loss: Callable[[Tensor, torch.Generator], Tensor],
    val_loss: Callable[[], float],
    n_train: int,
    config: TrainConfig,
    *,
    desc: str,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """:func:`train_loop` for one network: ``loss(rows, generator)`` is the scalar mean loss of the
    training rows ``rows`` ``(b,)``; ``val_loss()`` the validation loss. The model is returned on the CPU."""
    result = train_loop(
        model,
        lambda rows, generators: loss(rows[0], generators[0]),
        val_loss,
        n_train,
        config,
        desc=desc,
        progress=progress,
        checkpoint=checkpoint,
    )
    return FitResult(model.cpu(), result.histories[0], result.best_epochs[0], result.seconds)


def surrogate_error(prediction: Tensor, target: Tensor) -> Tensor:
    """Eq. (2)'s per-sample mean squared error, ``(n,)``, of realizations ``(n, *realization_shape)``."""
    return (prediction - target).pow(2).flatten(1).mean(1)


def direct_learning_cost(problem: AbstractProblem, designs: Tensor, target: Tensor) -> Tensor:
    """Eq. (4)'s per-sample cost ||theta - phi(g)||^2 + reg_weight R(phi(g)), ``(n,)``, of designs
    ``(n, *design_shape)`` against the stored designs ``target``."""
    cost = (designs - target).pow(2).flatten(1).sum(1)
    if problem.reg_weight:
        cost = cost + problem.reg_weight * problem.regularizer(designs)
    return cost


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
    """Eq. (2): fit U_hat(theta) ~ u (U_hat(theta, c) for a conditioned problem, c from the
    stored goals) by least squares on the true simulator's data, in ``problem.surrogate_space``.

    ``init``: fine-tune a copy of this surrogate instead of starting from scratch.
    ``checkpoint``: resume file, written after every epoch (see :func:`train_loop`).
    """
    device = training_device(config)
    torch.manual_seed(config.seed)
    model = initial_model(init, lambda: problem.make_surrogate(train, **config.architecture))
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    space = surrogate_space(problem)
    u, vu = space(u), space(vu)

    def error(theta: Tensor, g: Tensor, target: Tensor) -> Tensor:
        return surrogate_error(space(realized(problem, model, theta, g)), target)

    return fit_model(
        model,
        lambda rows, _: error(theta[rows], g[rows], u[rows]).mean(),
        lambda: batched_mean(lambda r: error(vtheta[r], vg[r], vu[r]), len(val)),
        len(train),
        config,
        desc="surrogate",
        progress=progress,
        checkpoint=checkpoint,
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
    device = training_device(config)
    torch.manual_seed(config.seed)
    surrogate = module_on(frozen(surrogate), device)
    model = initial_model(init, lambda: problem.make_encoder(train, **config.architecture))
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    val_goals = training_goals(
        problem, vtheta, vu, vg, torch.Generator().manual_seed(config.seed + 1), supervised=False
    )

    def cost(goals: Tensor) -> Tensor:
        designs = model(goals)
        return problem.cost(designs, realized(problem, surrogate, designs, goals), goals)

    def loss(rows: Tensor, generator: torch.Generator) -> Tensor:
        return cost(training_goals(problem, theta[rows], u[rows], g[rows], generator, supervised=False)).mean()

    return fit_model(
        model,
        loss,
        lambda: batched_mean(lambda r: cost(val_goals[r]), len(val)),
        len(train),
        config,
        desc="encoder",
        progress=progress,
        checkpoint=checkpoint,
    )


def fit_direct(
    problem: AbstractProblem,
    train: Dataset,
    val: Dataset,
    config: TrainConfig,
    *,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> FitResult:
    """Eq. (4): direct-learning, supervised g -> theta with ||theta - phi(g)||^2 + reg_weight R(phi(g))."""
    device = training_device(config)
    torch.manual_seed(config.seed)
    model = problem.make_encoder(train, **config.architecture)
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    val_goals = training_goals(problem, vtheta, vu, vg, torch.Generator().manual_seed(config.seed + 1), supervised=True)

    def loss(rows: Tensor, generator: torch.Generator) -> Tensor:
        goals = training_goals(problem, theta[rows], u[rows], g[rows], generator, supervised=True)
        return direct_learning_cost(problem, model(goals), theta[rows]).mean()

    return fit_model(
        model,
        loss,
        lambda: batched_mean(lambda r: direct_learning_cost(problem, model(val_goals[r]), vtheta[r]), len(val)),
        len(train),
        config,
        desc="direct-learning",
        progress=progress,
        checkpoint=checkpoint,
    )


def parameters_snapshot(module: nn.Module) -> dict[str, np.ndarray]:
    """Copies of every parameter and buffer, for bit-identity checks."""
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}

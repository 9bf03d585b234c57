"""Several fits of one role trained side by side, as one ensemble, each exactly as it would be alone.

At the paper's batch of 8 a step of the soft robot's small networks costs call overhead far more
than arithmetic, so M separate fits pay M times the overhead. Here the M networks are stacked
(``torch.func.stack_module_state``) and evaluated with one ``vmap`` per step, the cost is evaluated
once on all members' samples, and one Adam (elementwise, hence per member the same update) steps
them all. What makes a fit itself is kept per member: its seed's initialization, its own random
stream for the batch order and the goal redraws, its own regularizer weight, its own validation
goals and best epoch. So a member's result does not depend on which others share its ensemble
(tested), and it follows the recipe of :func:`amorsyn.train.fit_encoder` and friends; only the
rounding of the batched kernels differs from a lone fit's.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn
from torch.func import functional_call, stack_module_state, vmap

from .data import Dataset, atomic_torch_save
from .problem import AbstractProblem
from .train import FitResult, TrainConfig, _tensors, denormals_flushed

ROLES = ("surrogate", "encoder", "direct-learning")
SHARED_SETTINGS = ("epochs", "batch_size", "lr", "lr_decay", "weight_decay", "architecture", "fused_adam",
                   "flush_denormal")


@dataclass
class Member:
    """One fit of an ensemble: its problem (cost, regularizer weight), its settings (seed) and, for an
    encoder, the frozen surrogate it is trained through."""

    problem: AbstractProblem
    config: TrainConfig
    surrogate: nn.Module | None = None


def _check(role: str, members: Sequence[Member]) -> None:
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if not members:
        raise ValueError("an ensemble needs at least one member")
    first = members[0]
    for m in members[1:]:
        for name in SHARED_SETTINGS:
            if getattr(m.config, name) != getattr(first.config, name):
                raise ValueError(f"ensemble members must share {name} (got {getattr(first.config, name)!r} "
                                 f"and {getattr(m.config, name)!r})")
        same = {k: v for k, v in m.problem.config().items() if k != "reg_weight"}
        if same != {k: v for k, v in first.problem.config().items() if k != "reg_weight"}:
            raise ValueError("ensemble members' problems may differ in reg_weight only")
    if role == "encoder" and any(m.surrogate is None for m in members):
        raise ValueError("every encoder member needs its surrogate")


def _stack(modules: Sequence[nn.Module], trainable: bool) -> tuple[dict[str, Tensor], dict[str, Tensor], nn.Module]:
    params, buffers = stack_module_state(list(modules))
    if not trainable:
        params = {k: v.detach() for k, v in params.items()}
    return params, buffers, copy.deepcopy(modules[0]).to("meta")


def fit_ensemble(
    role: str,
    members: Sequence[Member],
    train: Dataset,
    val: Dataset,
    *,
    progress: bool = True,
    checkpoint: Path | None = None,
) -> list[FitResult]:
    """Fit every member (a surrogate, an encoder through its surrogate, or direct-learning) at once.

    ``checkpoint``: the ensemble's whole training state, written atomically after every epoch; an
    existing one of the same members resumes after its last epoch.
    Returns one :class:`FitResult` per member, in order, each at its own best validation epoch.
    """
    from tqdm.auto import tqdm

    _check(role, members)
    config = members[0].config
    problem = members[0].problem
    n_members = len(members)
    theta, u, g = _tensors(train)
    vtheta, vu, vg = _tensors(val)

    def make(m: Member) -> nn.Module:  # the lone fit's initialization: seed, then construct
        torch.manual_seed(m.config.seed)
        if role == "surrogate":
            return m.problem.make_surrogate(train, **config.architecture)
        return m.problem.make_encoder(train, **config.architecture)

    params, buffers, skeleton = _stack([make(m) for m in members], trainable=True)
    if role == "encoder":
        s_params, s_buffers, s_skeleton = _stack([m.surrogate for m in members], trainable=False)
    weights = torch.tensor([m.problem.reg_weight for m in members], dtype=theta.dtype)[:, None]

    def net(p: dict[str, Tensor], b: dict[str, Tensor], x: Tensor) -> Tensor:
        return functional_call(skeleton, (p, b), (x,))

    def surrogate(p: dict[str, Tensor], b: dict[str, Tensor], x: Tensor) -> Tensor:
        return functional_call(s_skeleton, (p, b), (x,))

    def per_sample_loss(inputs: Tensor, target: Tensor | None) -> Tensor:
        """``(M, B)`` losses of the members' own samples (inputs ``(M, B, ...)``)."""
        out = vmap(net)(params, buffers, inputs)
        flat = out.flatten(0, 1)
        if role == "surrogate":
            return (out - target).pow(2).flatten(2).mean(2)
        if role == "encoder":
            realized = vmap(surrogate)(s_params, s_buffers, out).flatten(0, 1)
            goal_cost = problem.goal_cost(flat, realized, inputs.flatten(0, 1)).reshape(out.shape[:2])
            return goal_cost + weights * problem.regularizer(flat).reshape(out.shape[:2])
        cost = (out - target).pow(2).flatten(2).sum(2)
        return cost + weights * problem.regularizer(flat).reshape(out.shape[:2])

    supervised = role == "direct-learning"
    if role == "surrogate":
        val_inputs = vtheta.repeat(n_members, *[1] * vtheta.dim())
        val_target: Tensor | None = vu.repeat(n_members, *[1] * vu.dim())
    else:
        val_inputs = torch.stack([m.problem.training_goals(
            vtheta, vu, vg, torch.Generator().manual_seed(m.config.seed + 1), supervised=supervised)
            for m in members])
        val_target = vtheta.repeat(n_members, *[1] * vtheta.dim()) if supervised else None

    n_val = len(val)

    def val_losses() -> Tensor:
        total = torch.zeros(n_members, dtype=theta.dtype)
        for start in range(0, n_val, 1024):
            rows = slice(start, start + 1024)
            total += per_sample_loss(val_inputs[:, rows], None if val_target is None else val_target[:, rows]).sum(1)
        return total / max(n_val, 1)

    generators = [torch.Generator().manual_seed(m.config.seed) for m in members]
    opt = torch.optim.Adam(list(params.values()), lr=config.lr, weight_decay=config.weight_decay,
                           fused=config.fused_adam or None)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=config.lr_decay)
    histories = [{"train": [], "val": [], "lr": []} for _ in members]
    best = [math.inf] * n_members
    best_epoch = [-1] * n_members
    best_state = {k: v.detach().clone() for k, v in params.items()}
    identity = {"role": role, "n_train": len(train), "config": config.to_dict(),
                "members": [{"seed": m.config.seed, "problem": m.problem.config()} for m in members]}
    first_epoch, elapsed = 0, 0.0
    if checkpoint is not None and Path(checkpoint).is_file():
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
        if state.get("identity") == identity:  # a checkpoint of other members is ignored and replaced
            with torch.no_grad():
                for k, v in params.items():
                    v.copy_(state["params"][k])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["schedule"])
            for gen, s in zip(generators, state["generators"]):
                gen.set_state(s)
            histories, best, best_state = state["histories"], state["best"], state["best_state"]
            best_epoch, first_epoch, elapsed = state["best_epoch"], state["epoch"] + 1, state["seconds"]
    t0 = time.perf_counter() - elapsed
    bar = tqdm(range(first_epoch, config.epochs), desc=f"{role} x{n_members}", unit="epoch",
               disable=not progress, dynamic_ncols=True, initial=first_epoch, total=config.epochs)
    n = len(train)
    with denormals_flushed(config.flush_denormal):
        for epoch in bar:
            orders = [torch.randperm(n, generator=gen) for gen in generators]
            total = torch.zeros(n_members, dtype=theta.dtype)
            for start in range(0, n, config.batch_size):
                rows = [order[start : start + config.batch_size] for order in orders]
                if role == "surrogate":
                    inputs, target = torch.stack([theta[r] for r in rows]), torch.stack([u[r] for r in rows])
                else:
                    inputs = torch.stack([m.problem.training_goals(theta[r], u[r], g[r], gen, supervised=supervised)
                                          for m, r, gen in zip(members, rows, generators)])
                    target = torch.stack([theta[r] for r in rows]) if supervised else None
                # the sum's gradient with respect to a member's weights is that member's own loss gradient
                losses = per_sample_loss(inputs, target).mean(1)
                opt.zero_grad(set_to_none=True)
                losses.sum().backward()
                opt.step()
                total += losses.detach() * len(rows[0])
            lr = opt.param_groups[0]["lr"]
            sched.step()
            with torch.no_grad():
                epoch_val = val_losses()
            for i, history in enumerate(histories):
                history["lr"].append(lr)
                history["train"].append(float(total[i]) / n)
                history["val"].append(float(epoch_val[i]))
                if float(epoch_val[i]) < best[i]:  # NaN never counts as better
                    best[i], best_epoch[i] = float(epoch_val[i]), epoch
                    for k, v in params.items():
                        best_state[k][i] = v.detach()[i]
            bar.set_postfix(val=f"{float(epoch_val.mean()):.3g}")
            if checkpoint is not None:
                atomic_torch_save(Path(checkpoint), {
                    "identity": identity, "epoch": epoch, "seconds": time.perf_counter() - t0,
                    "params": {k: v.detach() for k, v in params.items()}, "optimizer": opt.state_dict(),
                    "schedule": sched.state_dict(), "generators": [gen.get_state() for gen in generators],
                    "histories": histories, "best": best, "best_state": best_state, "best_epoch": best_epoch})
    seconds = time.perf_counter() - t0
    results = []
    for i, m in enumerate(members):
        model = make(m)
        model.load_state_dict({**{k: v[i] for k, v in best_state.items()}, **{k: v[i] for k, v in buffers.items()}})
        model.eval()
        results.append(FitResult(model, histories[i], best_epoch[i], seconds))
    return results

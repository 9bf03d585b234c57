"""Several fits of one role trained side by side, as one ensemble, each exactly as it would be alone.

At the paper's batch of 8 a step of the soft robot's small networks costs call overhead far more
than arithmetic, so M separate fits pay M times the overhead. Here the M networks are stacked
(:class:`StackedModules`) and evaluated with one ``vmap`` per step, and one Adam (elementwise,
hence per member the same update) steps them all, in the loop every fit runs
(:func:`amorsyn.fit.train.train_loop`, whose per-member bookkeeping this is). What makes a fit itself is
kept per member: its seed's initialization, its own random stream for the batch order and the goal
redraws, its own problem (so its own regularizer weight) whose cost it is trained on, its own
validation goals and best epoch. So a member's result does not depend on which others share its
ensemble (tested), and it follows the recipe of :func:`amorsyn.fit.train.fit_encoder` and friends; only
the rounding of the batched kernels differs from a lone fit's.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn
from torch.func import functional_call, stack_module_state, vmap

from ..config import TrainConfig
from ..data.dataset import Dataset
from ..nn.nets import frozen
from ..problem.base import AbstractProblem
from ..problem.conditions import is_conditioned
from ..problem.protocols import surrogate_space, training_goals
from .train import FitResult, dataset_tensors, direct_learning_cost, surrogate_error, train_loop, training_device

ROLES = ("surrogate", "encoder", "direct-learning")
SHARED_SETTINGS = (
    "epochs",
    "batch_size",
    "lr",
    "lr_decay",
    "weight_decay",
    "architecture",
    "fused_adam",
    "flush_denormal",
    "device",
)
VAL_BATCH = 1024
"""Validation rows per member evaluated at once."""


@dataclass
class Member:
    """One fit of an ensemble: its problem (cost, regularizer weight), its settings (seed) and, for an
    encoder, the frozen surrogate it is trained through."""

    problem: AbstractProblem
    config: TrainConfig
    surrogate: nn.Module | None = None


class StackedModules(nn.Module):
    """M networks of one architecture as one module: inputs ``(M, B, ...)`` -> outputs ``(M, B, ...)``,
    member i's rows through network i.

    Their parameters and buffers are stacked along a leading member dimension
    (``torch.func.stack_module_state``) and evaluated with one ``vmap`` of ``functional_call``.
    """

    def __init__(self, modules: Sequence[nn.Module]):
        super().__init__()
        params, buffers = stack_module_state(list(modules))
        self.param_names, self.buffer_names = list(params), list(buffers)
        self.stacked = nn.ParameterList(nn.Parameter(v, requires_grad=v.requires_grad) for v in params.values())
        for i, b in enumerate(buffers.values()):
            self.register_buffer(f"buffer{i}", b)
        # a weightless copy to call with the stacked tensors, in a list so that it is no submodule
        # (its meta tensors stay out of parameters() and state_dict())
        self._skeleton = [copy.deepcopy(modules[0]).to("meta")]

    def train(self, mode: bool = True) -> StackedModules:
        self._skeleton[0].train(mode)
        return super().train(mode)

    def _named(self) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        buffers = [getattr(self, f"buffer{i}") for i in range(len(self.buffer_names))]
        return (
            dict(zip(self.param_names, self.stacked, strict=True)),
            dict(zip(self.buffer_names, buffers, strict=True)),
        )

    def forward(self, x: Tensor) -> Tensor:
        def call(params: dict[str, Tensor], buffers: dict[str, Tensor], xi: Tensor) -> Tensor:
            return functional_call(self._skeleton[0], (params, buffers), (xi,))

        return vmap(call)(*self._named(), x)

    def member_state(self, i: int) -> dict[str, Tensor]:
        """Member i's state dict, for a lone network of the architecture."""
        params, buffers = self._named()
        return {k: v[i].detach() for k, v in (params | buffers).items()}


def _check(role: str, members: Sequence[Member]) -> None:
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if not members:
        raise ValueError("an ensemble needs at least one member")
    first = members[0]
    for m in members[1:]:
        for name in SHARED_SETTINGS:
            if getattr(m.config, name) != getattr(first.config, name):
                raise ValueError(
                    f"ensemble members must share {name} (got {getattr(first.config, name)!r} "
                    f"and {getattr(m.config, name)!r})"
                )
        same = {k: v for k, v in m.problem.config().items() if k != "reg_weight"}
        if same != {k: v for k, v in first.problem.config().items() if k != "reg_weight"}:
            raise ValueError("ensemble members' problems may differ in reg_weight only")
    if role == "encoder" and any(m.surrogate is None for m in members):
        raise ValueError("every encoder member needs its surrogate")
    if role != "direct-learning" and is_conditioned(first.problem):
        # the stacked (vmap) call passes designs only; a conditioned problem's networks fit one by one
        raise ValueError(
            f"{first.problem.name} conditions its simulator: fit its {role}s one by one, not as an ensemble"
        )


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

    Each member's loss is its lone fit's, on its own rows with its own problem: the surrogate's
    squared error, the problem's ``cost`` through the member's surrogate, or the direct-learning cost.
    ``checkpoint``: the ensemble's whole training state, written atomically after every epoch; an
    existing one of the same members resumes after its last epoch (see :func:`amorsyn.fit.train.train_loop`).
    Returns one :class:`FitResult` per member, in order, each at its own best validation epoch, on the CPU.
    """
    _check(role, members)
    config = members[0].config
    device = training_device(config)
    n_members = len(members)
    theta, u, g = dataset_tensors(train, device)
    vtheta, vu, vg = dataset_tensors(val, device)
    supervised = role == "direct-learning"

    def make(m: Member) -> nn.Module:  # the lone fit's initialization: seed, then construct
        torch.manual_seed(m.config.seed)
        if role == "surrogate":
            return m.problem.make_surrogate(train, **config.architecture)
        return m.problem.make_encoder(train, **config.architecture)

    model = StackedModules([make(m) for m in members])
    if role == "encoder":  # frozen copies: the callers' surrogates are left as they are (_check saw each one)
        copies = [frozen(copy.deepcopy(m.surrogate)) for m in members if m.surrogate is not None]
        surrogates = frozen(StackedModules(copies)).to(device)

    def member_cost(m: Member, out: Tensor, inputs: Tensor, target: Tensor | None, realized: Tensor | None) -> Tensor:
        # which of target and realized a role has: per_sample_loss gives them by role
        if role == "surrogate":
            assert target is not None
            space = surrogate_space(m.problem)
            return surrogate_error(space(out), space(target))
        if role == "encoder":
            assert realized is not None
            return m.problem.cost(out, realized, inputs)
        assert target is not None
        return direct_learning_cost(m.problem, out, target)

    def per_sample_loss(inputs: Tensor, target: Tensor | None) -> Tensor:
        """``(M, B)`` losses of the members' own samples (inputs ``(M, B, ...)``), each on its own problem."""
        out = model(inputs)
        # unbound before the surrogate uses ``out``: autograd adds up the gradients reaching ``out``
        # in an order set by the order of its uses, and this order keeps the trained bits
        designs = out.unbind(0)
        realized = surrogates(out).unbind(0) if role == "encoder" else [None] * n_members
        targets = [None] * n_members if target is None else target.unbind(0)
        return torch.stack(
            [member_cost(*args) for args in zip(members, designs, inputs, targets, realized, strict=True)]
        )

    if role == "surrogate":
        val_inputs = vtheta.repeat(n_members, *[1] * vtheta.dim())
        val_target: Tensor | None = vu.repeat(n_members, *[1] * vu.dim())
    else:
        val_inputs = torch.stack(
            [
                training_goals(
                    m.problem, vtheta, vu, vg, torch.Generator().manual_seed(m.config.seed + 1), supervised=supervised
                )
                for m in members
            ]
        )
        val_target = vtheta.repeat(n_members, *[1] * vtheta.dim()) if supervised else None

    def val_losses() -> Tensor:
        total = torch.zeros(n_members, dtype=theta.dtype, device=device)
        for start in range(0, len(val), VAL_BATCH):
            rows = slice(start, start + VAL_BATCH)
            total += per_sample_loss(val_inputs[:, rows], None if val_target is None else val_target[:, rows]).sum(1)
        return total / max(len(val), 1)

    def loss(rows: Tensor, generators: Sequence[torch.Generator]) -> Tensor:
        if role == "surrogate":
            return per_sample_loss(theta[rows], u[rows]).mean(1)
        inputs = torch.stack(
            [
                training_goals(m.problem, theta[r], u[r], g[r], gen, supervised=supervised)
                for m, r, gen in zip(members, rows, generators, strict=True)
            ]
        )
        return per_sample_loss(inputs, theta[rows] if supervised else None).mean(1)

    identity = {"role": role, "members": [{"seed": m.config.seed, "problem": m.problem.config()} for m in members]}
    result = train_loop(
        model,
        loss,
        val_losses,
        len(train),
        config,
        desc=f"{role} x{n_members}",
        seeds=[m.config.seed for m in members],
        identity=identity,
        history_dtype=theta.dtype,  # as ever: summed in the losses' dtype (lone fits: float64)
        progress=progress,
        checkpoint=checkpoint,
    )
    fits = []
    for i, m in enumerate(members):
        member = make(m)
        member.load_state_dict(model.member_state(i))
        member.eval()
        fits.append(FitResult(member, result.histories[i], result.best_epochs[i], result.seconds))
    return fits

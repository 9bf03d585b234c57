"""Generic network blocks: MLPs, fixed normalization layers and box-bounded outputs."""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn


class Standardize(nn.Module):
    """Affine map ``(x - mean) / std`` (or its inverse) with statistics stored as buffers.

    The statistics travel with the checkpoint, so a loaded model needs no data.
    """

    # buffers: declared so that type checkers see tensors, not Module.__getattr__'s Tensor | Module
    mean: Tensor
    std: Tensor

    def __init__(self, shape: Sequence[int], *, inverse: bool = False):
        super().__init__()
        self.inverse = inverse
        self.register_buffer("mean", torch.zeros(tuple(shape)))
        self.register_buffer("std", torch.ones(tuple(shape)))

    @torch.no_grad()
    def fit(self, x: np.ndarray | Tensor, *, min_std: float = 1e-6) -> Standardize:
        """Set the statistics from samples ``(n, *shape)``."""
        x = torch.as_tensor(np.asarray(x), dtype=self.mean.dtype)
        self.mean.copy_(x.mean(0))
        self.std.copy_(x.std(0).clamp_min(min_std))
        return self

    def forward(self, x: Tensor) -> Tensor:
        if self.inverse:
            return x * self.std + self.mean
        return (x - self.mean) / self.std


class BoxOutput(nn.Module):
    """Map unbounded features to the box ``[low, high]`` with a sigmoid (the paper's output layer).

    ``periodic`` (a bool mask, e.g. ``Bounds.periodic``) marks entries that wrap instead (an angle):
    the feature is the entry itself, brought into ``[low, high)`` modulo the width, so a design can
    cross the seam (-pi/pi) the sigmoid would hold it at. The mask is rebuilt by the problem, not
    saved in checkpoints."""

    low: Tensor
    high: Tensor
    periodic: Tensor | None

    def __init__(self, low: np.ndarray | float, high: np.ndarray | float, periodic: Any = None):
        super().__init__()
        self.register_buffer("low", torch.as_tensor(np.asarray(low), dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(np.asarray(high), dtype=torch.float32))
        mask = None if periodic is None or not np.asarray(periodic).any() else torch.as_tensor(np.asarray(periodic))
        self.register_buffer("periodic", mask, persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        boxed = self.low + (self.high - self.low) * torch.sigmoid(x)
        if self.periodic is None:
            return boxed
        wrapped = self.low + torch.remainder(x - self.low, self.high - self.low)
        return torch.where(self.periodic, wrapped, boxed)


class Reshape(nn.Module):
    """Reshape the trailing dimension to ``shape`` (and flatten inputs with ``flatten_input``)."""

    def __init__(self, shape: Sequence[int]):
        super().__init__()
        self.shape = tuple(shape)

    def forward(self, x: Tensor) -> Tensor:
        return x.reshape(x.shape[0], *self.shape)


def mlp(
    n_in: int,
    n_out: int,
    hidden: Sequence[int],
    *,
    activation: type[nn.Module] = nn.ReLU,
) -> nn.Sequential:
    """A plain MLP ``n_in -> hidden... -> n_out`` with ``activation`` between layers."""
    sizes = [n_in, *hidden, n_out]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


def flat_size(shape: Sequence[int]) -> int:
    return int(np.prod(shape, dtype=np.int64))


def standardized_mlp(
    in_shape: Sequence[int],
    out_shape: Sequence[int],
    hidden: Sequence[int],
    *,
    x: np.ndarray | None = None,
    y: np.ndarray | None = None,
    output: nn.Module | None = None,
    activation: type[nn.Module] = nn.ReLU,
) -> nn.Sequential:
    """MLP from ``in_shape`` to ``out_shape`` with input standardization.

    The output is de-standardized with the statistics of ``y`` unless ``output`` (e.g. a
    :class:`BoxOutput`) maps it instead. ``x`` and ``y`` are training samples; leave them None
    when a checkpoint will be loaded.
    """
    n_in, n_out = flat_size(in_shape), flat_size(out_shape)
    inp = Standardize((n_in,))
    if x is not None:
        inp.fit(np.asarray(x).reshape(len(x), -1))
    layers: list[nn.Module] = [nn.Flatten(), inp, mlp(n_in, n_out, hidden, activation=activation)]
    if output is None:
        out = Standardize((n_out,), inverse=True)
        if y is not None:
            out.fit(np.asarray(y).reshape(len(y), -1))
        layers.append(out)
    else:
        layers.append(output)
    layers.append(Reshape(out_shape))
    return nn.Sequential(*layers)


def inputs_in_model_dtype(module: nn.Module, args: tuple[Any, ...]) -> tuple[Any, ...]:
    """Floating-point inputs cast to the parameters' dtype (a forward pre-hook of loaded models):
    float64 goals given to a float32 model would otherwise fail in its first layer with torch's
    dtype error."""
    dtype = next(iter(module.parameters()), torch.empty(0)).dtype
    return tuple(a.to(dtype) if isinstance(a, torch.Tensor) and a.is_floating_point() else a for a in args)


def frozen(module: nn.Module) -> nn.Module:
    """Put ``module`` in eval mode with gradients off for its parameters; returns it."""
    module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    return module


def predict(module: nn.Module, x: np.ndarray, *more: np.ndarray) -> np.ndarray:
    """``module(x, *more)`` without gradients, fed in the module's own dtype, as a float64 array
    (``more``: a conditioned surrogate's conditions)."""
    dtype = next(iter(module.parameters())).dtype
    with torch.no_grad():
        return (
            module(torch.as_tensor(x, dtype=dtype), *(torch.as_tensor(m, dtype=dtype) for m in more)).double().numpy()
        )


def as_float64(module: nn.Module) -> nn.Module:
    """A float64 copy of ``module`` (BFGS to gtol 1e-7 stalls on float32 gradients). A module that
    is already float64 and frozen (:func:`frozen`) is returned as it is: a copy would hold the same
    numbers, and per-goal optimizations made one per goal."""
    import copy

    tensors = [*module.parameters(), *module.buffers()]
    done = all(t.dtype == torch.float64 for t in tensors if t.is_floating_point())
    if done and not module.training and not any(p.requires_grad for p in module.parameters()):
        return module
    return copy.deepcopy(module).double()


_FROZEN_FLOAT64: weakref.WeakKeyDictionary[nn.Module, tuple[tuple[tuple[int, int], ...], nn.Module]] = (
    weakref.WeakKeyDictionary()
)


def frozen_float64(module: nn.Module) -> nn.Module:
    """``frozen(as_float64(module))``, kept for the next call while ``module``'s parameters and
    buffers are the same tensors at the same versions (none was replaced or changed in place): the
    copy of a studio's surrogate is made once, not on every request. Callers must not modify it."""
    tensors = [*module.parameters(), *module.buffers()]
    key = tuple((id(t), t._version) for t in tensors)
    kept = _FROZEN_FLOAT64.get(module)
    if kept is not None and kept[0] == key:
        return kept[1]
    copy = frozen(as_float64(module))
    if copy is not module:
        _FROZEN_FLOAT64[module] = (key, copy)
    return copy


__all__ = [
    "BoxOutput",
    "ConditionedMLP",
    "Reshape",
    "Standardize",
    "as_float64",
    "flat_size",
    "frozen",
    "frozen_float64",
    "inputs_in_model_dtype",
    "mlp",
    "predict",
    "standardized_mlp",
]


class ConditionedMLP(nn.Module):
    """A surrogate ``(theta, c) -> u`` for a conditioned problem: an MLP on the standardized design
    and conditions side by side, de-standardized to ``out_shape``."""

    def __init__(
        self,
        design_shape: Sequence[int],
        condition_dim: int,
        out_shape: Sequence[int],
        hidden: Sequence[int],
        *,
        theta: np.ndarray | None = None,
        conditions: np.ndarray | None = None,
        u: np.ndarray | None = None,
        activation: type[nn.Module] = nn.ReLU,
    ):
        super().__init__()
        n_design, n_out = flat_size(design_shape), flat_size(out_shape)
        self.design_in = Standardize((n_design,))
        self.condition_in = Standardize((condition_dim,))
        self.out = Standardize((n_out,), inverse=True)
        for layer, x in ((self.design_in, theta), (self.condition_in, conditions), (self.out, u)):
            if x is not None:
                layer.fit(np.asarray(x).reshape(len(x), -1))
        self.body = mlp(n_design + condition_dim, n_out, hidden, activation=activation)
        self.out_shape = tuple(out_shape)

    def forward(self, theta: Tensor, conditions: Tensor) -> Tensor:
        x = torch.cat([self.design_in(theta.flatten(1)), self.condition_in(conditions.flatten(1))], dim=1)
        return self.out(self.body(x)).reshape(len(theta), *self.out_shape)

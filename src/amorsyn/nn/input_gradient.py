"""A frozen standardized MLP with a hand-written input gradient, for per-goal BFGS through a surrogate.

Per-goal optimization asks a small network for one design's realization and its input gradient
thousands of times; autograd records and replays a node per layer and per standardization, and
at a batch of one that bookkeeping costs more than the arithmetic. :func:`input_gradient_map`
runs the same forward operations without recording them and a backward written out with the
operations autograd's own formulas use (``addmm``'s ``grad @ weight``, ``threshold_backward``,
the standardizations' ``mul`` and ``div``), so values and gradients are equal bit for bit
(``tests/test_input_gradient.py`` checks them against autograd). Weights get no gradient: the
module must be frozen.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import torch
from torch import Tensor, nn

from .nets import Reshape, Standardize, inputs_in_model_dtype

Backward = Callable[[Tensor], Tensor]
"""The gradient with respect to the input, given the gradient with respect to the output."""


class InputGradientMap:
    """``theta -> module(theta) + offset`` and its input gradient without autograd's bookkeeping
    (made by :func:`input_gradient_map`). Calling it records one autograd operation; :meth:`vjp`
    records none and returns the output and its backward."""

    def __init__(self, module: nn.Module, offset: Tensor | None = None):
        parts = list(module.children())
        standardize, output = cast(Standardize, parts[1]), cast(Standardize, parts[3])
        self.module, self.offset = module, offset
        self.mean, self.std = standardize.mean, standardize.std
        self.linears: list[tuple[Tensor, Tensor] | None] = [
            (m.weight, m.bias) if isinstance(m, nn.Linear) else None for m in parts[2].children()
        ]
        self.out_mean, self.out_std, self.shape = output.mean, output.std, cast(Reshape, parts[4]).shape
        self.cast = bool(module._forward_pre_hooks)  # inputs_in_model_dtype: float64 inputs as they are

    def plus(self, offset: Tensor) -> InputGradientMap:
        """``theta -> module(theta) + offset`` (the surrogate shifted by its misfit at a design)."""
        return InputGradientMap(self.module, offset)

    def vjp(self, theta: Tensor) -> tuple[Tensor, Backward]:
        """The output for ``theta`` (unrecorded) and the map from its gradient to ``theta``'s."""
        with torch.no_grad():
            x = theta.to(torch.float64) if self.cast else theta
            h = (x.flatten(1) - self.mean) / self.std
            relus = []
            for linear in self.linears:
                if linear is None:
                    h = torch.relu(h)
                    relus.append(h)
                else:
                    h = torch.nn.functional.linear(h, *linear)
            u = (h * self.out_std + self.out_mean).reshape(h.shape[0], *self.shape)
            if self.offset is not None:
                u = u + self.offset
        shape = x.shape

        def backward(grad_u: Tensor) -> Tensor:
            # called with a gradient that requires none (autograd's backward, or written-out callers)
            grad = grad_u.reshape(grad_u.shape[0], -1) * self.out_std
            k = len(relus)
            for linear in reversed(self.linears):
                if linear is None:
                    k -= 1
                    grad = torch.ops.aten.threshold_backward(grad, relus[k], 0)
                else:
                    grad = grad.mm(linear[0])  # addmm's backward for its input: grad @ weight
            return (grad / self.std).reshape(shape)

        return u, backward

    def __call__(self, theta: Tensor) -> Tensor:
        return _Recorded.apply(theta, self)


class _Recorded(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, theta: Tensor, net: InputGradientMap) -> Tensor:
        u, ctx.backward_of = net.vjp(theta)
        return u

    @staticmethod
    def backward(ctx: Any, *grads: Tensor) -> tuple[Tensor, None]:
        return ctx.backward_of(grads[0]), None


def input_gradient_map(module: nn.Module) -> InputGradientMap | None:
    """``module`` with a hand-written input gradient (the same values and gradients), for a frozen
    float64 :func:`amorsyn.nn.nets.standardized_mlp` with a de-standardized output and ReLUs;
    None for any other module, which is then called as it is."""
    parts = list(module.children()) if type(module) is nn.Sequential else []
    if len(parts) != 5 or module.training or any(p.requires_grad for p in module.parameters()):
        return None
    flatten, standardize, body, output, reshape = parts
    if not (
        type(flatten) is nn.Flatten
        and (flatten.start_dim, flatten.end_dim) == (1, -1)
        and type(standardize) is Standardize
        and not standardize.inverse
        and type(body) is nn.Sequential
        and type(output) is Standardize
        and output.inverse
        and type(reshape) is Reshape
    ):
        return None
    layers = list(body.children())
    if not layers or not all(type(layer) in (nn.Linear, nn.ReLU) for layer in layers):
        return None
    if any(isinstance(layer, nn.Linear) and layer.bias is None for layer in layers):
        return None
    tensors = [*module.parameters(), *module.buffers()]
    if any(t.dtype != torch.float64 for t in tensors) or _hooked(module):
        return None
    return InputGradientMap(module)


def _hooked(module: nn.Module) -> bool:
    """Whether a forward hook or pre-hook other than :func:`~amorsyn.nn.nets.inputs_in_model_dtype`
    on the module itself (the identity on float64 inputs, which the map casts alike) would run on a call."""
    pre = list(module._forward_pre_hooks.values())
    if any(hook is not inputs_in_model_dtype for hook in pre) or module._forward_hooks:
        return True
    if nn.modules.module._global_forward_hooks or nn.modules.module._global_forward_pre_hooks:
        return True
    return any(m._forward_hooks or m._forward_pre_hooks for m in module.modules() if m is not module)

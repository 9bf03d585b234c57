"""Density designs that spend exactly the material their goal allows, filtered as topology
optimization filters them.

A decoder trained through a cost with a volume penalty trades compliance against the penalty and
lands beside the constraint; the optimizer it is compared with meets the constraint exactly, by
bisecting the Lagrange multiplier of its update. :class:`BudgetedDecoder` does the same to a
decoder's logits z: the raw densities are ``x = sigmoid(z + mu)``, the design is their density
filter ``F x`` (a cone of radius r, r per goal or fixed), and the shift ``mu`` is bisected per goal
so that ``mean(F x)`` equals the goal's budget (the filter is linear, so that mean is a fixed
weighted sum of ``x`` and the bisection needs no filtering). The gradient of ``mu`` is the implicit one,
``dmu/dz = -(dg/dz) / (dg/dmu)`` for ``g(z, mu) = mean(F sigmoid(z + mu)) - budget``: one Newton
step from the bisected shift carries it (its value is the bisected shift to rounding).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def _cone(radii: Tensor) -> tuple[Tensor, int]:
    reach = max(math.ceil(float(radii.max())) - 1, 0)
    offsets = torch.arange(-reach, reach + 1, dtype=radii.dtype, device=radii.device)
    distance = torch.hypot(offsets[:, None], offsets[None, :])
    return (radii[:, None, None] - distance).clamp_min(0.0)[:, None], reach  # (n, 1, k, k)


def _convolved(x: Tensor, weights: Tensor, reach: int) -> Tensor:
    return torch.nn.functional.conv2d(x[None], weights, padding=reach, groups=x.shape[0])[0]


def cone_filter(x: Tensor, radius: Tensor | float) -> Tensor:
    """Topology optimization's density filter of images ``(n, H, W)``: each pixel becomes the
    mean of its neighbours weighted by ``max(0, r - distance)``, normalized over the neighbours
    inside the image (EngiBench's Beams2D filter ``H x / Hs``). ``radius``: one r, or one per image."""
    radii = torch.as_tensor(radius, dtype=x.dtype, device=x.device).reshape(-1).expand(x.shape[0])
    weights, reach = _cone(radii)
    return _convolved(x, weights, reach) / _convolved(torch.ones_like(x), weights, reach)


def filtered_mean_weights(shape: tuple[int, int], radius: Tensor | float, *, n: int = 1, dtype=torch.float64) -> Tensor:
    """Per-pixel weights ``w`` with ``mean(cone_filter(x, r)) = sum(w * x)`` for every image ``x``
    (the filter is linear: ``w = F^T 1 / N``, and its cone is symmetric, so ``F^T y = C (y / C 1)``)."""
    radii = torch.as_tensor(radius, dtype=dtype).reshape(-1).expand(n).contiguous()
    ones = torch.ones(len(radii), *shape, dtype=dtype)
    weights, reach = _cone(radii)
    return _convolved(1.0 / _convolved(ones, weights, reach), weights, reach) / (shape[0] * shape[1])


def budget_shift(logits: Tensor, budget: Tensor, weights: Tensor, *, iterations: int = 60) -> Tensor:
    """The per-image shift ``mu`` with ``sum(weights * sigmoid(logits + mu)) = budget``, ``(n,)``,
    differentiable in ``logits`` and ``budget`` (implicitly). ``weights``: per pixel, positive,
    summing to 1 per image (:func:`filtered_mean_weights`, or 1 / pixels for a plain mean).
    Budgets must lie in (0, 1)."""
    if bool(((budget <= 0) | (budget >= 1)).any()):
        raise ValueError("a density budget must lie strictly between 0 and 1")
    weights = weights.to(logits.dtype)

    def excess(mu: Tensor) -> Tensor:
        return (weights * torch.sigmoid(logits + mu[:, None, None])).flatten(1).sum(1) - budget

    with torch.no_grad():
        flat = logits.detach().flatten(1)
        low = -flat.max(1).values + torch.logit(budget.detach()) - 1.0  # every density below the budget
        high = -flat.min(1).values + torch.logit(budget.detach()) + 1.0  # every density above it
        for _ in range(iterations):  # the weighted mean is monotone in mu
            mid = 0.5 * (low + high)
            over = excess(mid) > 0
            high, low = torch.where(over, mid, high), torch.where(over, low, mid)
        mu = 0.5 * (low + high)
        s = torch.sigmoid(logits.detach() + mu[:, None, None])
        slope = (weights * s * (1 - s)).flatten(1).sum(1)  # d excess / d mu
    return mu - excess(mu) / slope.clamp_min(1e-12)


class BudgetedDecoder(nn.Module):
    """Goals ``(n, k)`` -> filtered densities ``(n, H, W)`` in [0, 1] whose mean is the goal's
    ``budget_index`` entry, from a decoder with a ``logits(g)`` method
    (:class:`amorsyn.nn.convnets.ConvDecoder`). The filter's radius is the goal's
    ``radius_index`` entry, or ``radius`` for every goal (0 with neither: no filter).
    :meth:`raw` gives the unfiltered densities, which an optimizer that filters continues from."""

    def __init__(self, decoder: nn.Module, budget_index: int, *, radius_index: int | None = None, radius: float = 0.0):
        super().__init__()
        self.decoder, self.budget_index = decoder, int(budget_index)
        self.radius_index, self.radius = (None if radius_index is None else int(radius_index)), float(radius)

    def _radii(self, g: Tensor) -> Tensor:
        if self.radius_index is not None:
            return g[:, self.radius_index].detach()  # a condition, not a design variable
        return torch.full((len(g),), self.radius, dtype=g.dtype, device=g.device)

    def _filtered(self) -> bool:
        return self.radius_index is not None or self.radius > 0

    def raw(self, g: Tensor) -> Tensor:
        logits: Tensor = getattr(self.decoder, "logits")(g)  # noqa: B009 (a method nn.Module does not declare)
        return self.raw_from_logits(logits, g)

    def raw_from_logits(self, logits: Tensor, g: Tensor) -> Tensor:
        """The raw densities ``sigmoid(logits + mu)`` of logits ``(n, H, W)``, ``mu`` bisected so
        that each goal's filtered design spends its budget."""
        shape = (logits.shape[1], logits.shape[2])
        if self._filtered():
            weights = filtered_mean_weights(shape, self._radii(g), n=len(g), dtype=logits.dtype)
        else:
            weights = torch.full_like(logits, 1.0 / (shape[0] * shape[1]))
        mu = budget_shift(logits, g[:, self.budget_index].to(logits.dtype), weights)
        return torch.sigmoid(logits + mu[:, None, None])

    def filtered(self, raw: Tensor, g: Tensor) -> Tensor:
        """The designs of raw densities ``(n, H, W)``: their density filter (none without a radius)."""
        return cone_filter(raw, self._radii(g)) if self._filtered() else raw

    def forward(self, g: Tensor) -> Tensor:
        return self.filtered(self.raw(g), g)

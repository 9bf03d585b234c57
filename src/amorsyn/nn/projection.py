"""Image designs the encoder cannot abuse: a density filter, then a Heaviside projection whose
sharpness grows during training (continuation), as topology optimization does.

An encoder trained through a surrogate finds what the surrogate cannot judge: checkerboards and
gray pixels. The filter (:func:`amorsyn.nn.convnets.density_filtered`, a cone of radius r) leaves no
feature finer than r; the projection then pushes each filtered density towards the box's ends,
``(tanh(beta eta) + tanh(beta (x - eta))) / (tanh(beta eta) + tanh(beta (1 - eta)))`` of the
density scaled into [0, 1] (Wang, Lazarov and Sigmund, 2011), so the designs become nearly
binary. A sharp projection from the start leaves almost no gradient, so ``beta`` starts small and
grows geometrically epoch by epoch (:meth:`FilteredProjection.start_epoch`, which
:func:`amorsyn.fit.train.train_loop` calls on every module that has it; the stacked fits of
:mod:`amorsyn.fit.ensemble` hide it behind their stacked state, so there ``beta`` stays at its start).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from .convnets import density_filter_kernel, density_filtered


def heaviside_projection(x: Tensor, beta: float | Tensor, eta: float = 0.5) -> Tensor:
    """The smoothed Heaviside step of densities ``x`` in [0, 1] at threshold ``eta``: 0 -> 0,
    1 -> 1, monotone, nearly a step for a large ``beta`` and nearly the identity for a small one."""
    beta = torch.as_tensor(beta, dtype=x.dtype, device=x.device)
    low, high = torch.tanh(beta * eta), torch.tanh(beta * (1.0 - eta))
    return (low + torch.tanh(beta * (x - eta))) / (low + high)


class FilteredProjection(nn.Module):
    """An image encoder's designs ``(n, H, W)`` in the box ``[low, high]``, density-filtered with
    radius ``radius`` (0: no filter) and projected with the current sharpness ``beta``, which
    :meth:`start_epoch` moves from ``beta_start`` to ``beta_end`` over the epochs of a fit."""

    beta: Tensor
    cone: Tensor

    def __init__(
        self,
        encoder: nn.Module,
        low: float | np.ndarray,
        high: float | np.ndarray,
        *,
        radius: float = 0.0,
        beta_start: float = 1.0,
        beta_end: float = 64.0,
        eta: float = 0.5,
    ):
        super().__init__()
        low_, high_ = np.unique(np.asarray(low, dtype=np.float64)), np.unique(np.asarray(high, dtype=np.float64))
        if len(low_) != 1 or len(high_) != 1 or not high_[0] > low_[0]:
            raise ValueError("a filtered projection needs a box of one low and one higher high bound")
        if not 0 < beta_start <= beta_end:
            raise ValueError(f"need 0 < beta_start <= beta_end, got {beta_start} and {beta_end}")
        if not 0 < eta < 1:
            raise ValueError(f"the projection threshold eta must lie in (0, 1), got {eta}")
        self.encoder = encoder
        self.low, self.high, self.eta = float(low_[0]), float(high_[0]), float(eta)
        self.radius, self.beta_start, self.beta_end = float(radius), float(beta_start), float(beta_end)
        # buffers: a saved model keeps the sharpness it was trained to (one entry: checkpoints
        # digest a tensor's bytes, which a 0-dimensional one has no view of)
        self.register_buffer("beta", torch.tensor([float(beta_start)], dtype=torch.float64))
        if self.radius > 0:
            self.register_buffer("cone", density_filter_kernel(self.radius))

    def start_epoch(self, epoch: int, epochs: int) -> None:
        """Continuation: ``beta`` of epoch ``epoch`` of ``epochs``, geometric from ``beta_start``
        (the first) to ``beta_end`` (the last)."""
        share = epoch / max(epochs - 1, 1)
        self.beta.fill_(self.beta_start * (self.beta_end / self.beta_start) ** share)

    def forward(self, g: Tensor) -> Tensor:
        design = self.encoder(g)
        if self.radius > 0:
            design = density_filtered(design, self.cone)
        span = self.high - self.low
        x = ((design - self.low) / span).clamp(0.0, 1.0)  # the filter keeps it in the box; rounding may not
        return self.low + span * heaviside_projection(x, self.beta.to(design.dtype), self.eta)

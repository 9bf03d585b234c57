"""Path-to-path networks of the extruder-path problem: one MLP slid along the path (appendix).

Every network here maps a batch of paths ``(b, n, 2)`` to paths ``(b, n, 2)`` point by point:
output point i = input point i + MLP(window i), where window i holds the 2m + 1 = 61 points at
arc-length steps s0 = 0.03 around input point i, as offsets from it
(:func:`~amorsyn.problems.extruder_path.geometry.sliding_windows`, clamped at the ends). The
windows of all points of all paths are built in one batched call and the MLP runs on all of them
at once: there is no per-point Python loop (the authors' per-point loop is why their encoder took
5 days to train).

The same module serves as

* surrogate (the paper's decoder): windows of the extruder path theta -> fiber offset u_i - theta_i;
* encoder and direct-learning: windows of the target fiber g -> extruder offset theta_i - g_i.

The MLP is the paper's Table 5, 122 -> 500 -> 200 -> 100 -> 50 -> 25 -> 2 with ReLU and a linear
output. One addition (``anchor=True``, the default): the offset of the first point is fixed at 0. The
fiber is anchored where the print starts, so u_0 = theta_0 for every design, and the best design
starts where the target starts (theta_0 = g_0); the networks need not learn either (an encoder that
misses it starts the whole fiber in the wrong place, as a model trained without it did on the
square; with it, validation and test figures were unchanged).

Inputs are standardized and outputs de-standardized with statistics fitted on training data and
stored as buffers, so a checkpoint rebuilds the network without data (the authors fed raw offsets;
standardizing only rescales the first and last layers' parametrization).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ...nn.nets import Standardize, mlp
from .geometry import WINDOW_HALF_LENGTH, WINDOW_STEP, sliding_windows

HIDDEN = (500, 200, 100, 50, 25)
"""Hidden layer sizes of the paper's MLP (Table 5)."""

NORMALIZATION_PATHS = 256
"""Paths whose windows set the normalization statistics (the first ones of the training data)."""


class WindowMLP(nn.Module):
    """Slide one MLP along every point of a batch of paths: ``out_i = x_i + MLP(window_i(x))``.

    Args:
        hidden: hidden layer sizes.
        half_length: m, half the window (2m + 1 points).
        step: s0, arc length between window points.
        anchor: keep the first point where it is (its offset is 0).
    """

    def __init__(
        self,
        hidden: Sequence[int] = HIDDEN,
        *,
        half_length: int = WINDOW_HALF_LENGTH,
        step: float = WINDOW_STEP,
        anchor: bool = True,
    ):
        super().__init__()
        self.half_length = int(half_length)
        self.step = float(step)
        self.anchor = bool(anchor)
        n_in = 2 * (2 * self.half_length + 1)
        self.inp = Standardize((n_in,))
        self.mlp = mlp(n_in, 2, tuple(int(h) for h in hidden))
        self.out = Standardize((2,), inverse=True)

    def windows(self, paths: Tensor) -> Tensor:
        """Flattened windows ``(b, n, 4m + 2)`` of every point (point-major, offsets from the centre)."""
        b, n, _ = paths.shape
        return sliding_windows(paths, self.half_length, self.step).reshape(b, n, -1)

    def offsets(self, paths: Tensor) -> Tensor:
        """Predicted offsets from each input point, ``(b, n, 2)`` (0 at the first point if ``anchor``)."""
        offsets = self.out(self.mlp(self.inp(self.windows(paths))))
        if self.anchor:
            offsets = torch.cat([torch.zeros_like(offsets[:, :1]), offsets[:, 1:]], dim=1)
        return offsets

    def forward(self, paths: Tensor) -> Tensor:
        return paths + self.offsets(paths)

    @torch.no_grad()
    def fit_normalization(
        self, inputs: np.ndarray, outputs: np.ndarray, max_paths: int = NORMALIZATION_PATHS
    ) -> WindowMLP:
        """Set the standardization from paired paths: ``inputs`` ``(b, n, 2)`` are fed to the network,
        ``outputs`` ``(b, n, 2)`` are what it should return (the first ``max_paths`` paths are used)."""
        x = torch.as_tensor(np.asarray(inputs)[:max_paths], dtype=torch.float64)
        y = torch.as_tensor(np.asarray(outputs)[:max_paths], dtype=torch.float64)
        self.inp.fit(self.windows(x).reshape(-1, self.inp.mean.numel()))
        self.out.fit((y - x).reshape(-1, 2))
        return self


def window_mlp(
    inputs: np.ndarray | None = None,
    outputs: np.ndarray | None = None,
    hidden: Sequence[int] = HIDDEN,
    *,
    anchor: bool = True,
) -> WindowMLP:
    """A :class:`WindowMLP`, normalized on ``(inputs, outputs)`` when given (else left for a checkpoint)."""
    net = WindowMLP(hidden, anchor=anchor)
    if inputs is not None and outputs is not None and len(inputs):
        net.fit_normalization(inputs, outputs)
    return net


__all__ = ["HIDDEN", "NORMALIZATION_PATHS", "WindowMLP", "window_mlp"]

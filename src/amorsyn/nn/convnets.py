"""Convolutional networks for image-shaped designs ``(H, W)`` (densities on a grid, say): a
surrogate (design image, conditions) -> realization and a decoder goal -> design image in a box.

They know nothing of a problem beyond shapes and samples; a problem picks them for a design of
two dimensions (the EngiBench adapter does) and may pass any other module instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn

from .nets import BoxOutput, Standardize, flat_size, mlp


def _conv_stack(channels: Sequence[int], in_channels: int = 1) -> nn.Sequential:
    """Stride-2 3x3 convolutions ``in_channels -> channels...``, each halving height and width (rounding up)."""
    layers: list[nn.Module] = []
    for a, b in zip((in_channels, *channels[:-1]), channels, strict=True):
        layers += [nn.Conv2d(a, b, 3, stride=2, padding=1), nn.GELU()]
    return nn.Sequential(*layers)


def _halved(size: int, times: int) -> int:
    for _ in range(times):
        size = math.ceil(size / 2)
    return size


class GoalFeatures(nn.Module):
    """A known function of the goals, ``(n, k) -> (n, out_dim)``, that a decoder reads instead of
    the goals themselves (a problem's own quantities, computed exactly rather than learned)."""

    out_dim: int


def goal_input(goal_dim: int, goals: np.ndarray | None, features: nn.Module | None) -> tuple[Standardize, int]:
    """(the standardization of what a decoder reads, its width): the goals themselves, or
    ``features(goals)`` (a :class:`GoalFeatures`), fitted on ``goals`` (None: left for a checkpoint)."""
    if features is not None:
        goal_dim = int(getattr(features, "out_dim"))  # noqa: B009 (GoalFeatures declares it)
        if goals is not None:
            with torch.no_grad():
                goals = features(torch.as_tensor(np.asarray(goals), dtype=torch.float32)).numpy()
    standardize = Standardize((int(goal_dim),))
    if goals is not None:
        standardize.fit(np.asarray(goals).reshape(len(goals), -1))
    return standardize, int(goal_dim)


def read_goals(g: Tensor, features: nn.Module | None) -> Tensor:
    """What a decoder reads of goals ``(n, k)``: them flattened, or their features."""
    return g.flatten(1) if features is None else features(g)


class ConditionMaps(nn.Module):
    """A known function of the conditions as images, ``(n, k) -> (n, out_channels, H, W)``, that a
    surrogate reads beside the design (where a load acts, say)."""

    out_channels: int


class ConvSurrogate(nn.Module):
    """``(theta, c) -> u`` for designs ``(n, H, W)``: strided convolutions of the (standardized)
    image, their features beside the standardized conditions into an MLP; the output is
    de-standardized, or with ``log_output`` exponentiated (for positive realizations spanning
    decades, such as a compliance). Without conditions (``condition_dim`` 0) it takes ``theta`` alone.

    ``condition_maps``: a module conditions ``(n, k)`` -> images ``(n, m, H, W)`` (``m`` its
    ``out_channels``) read by the first convolution beside the design, for a condition whose effect
    is local in the image (where a load acts, say); ``condition_features``: a module the conditions
    pass through before the MLP (conditions -> ``(n, out_dim)``), standardized on the data, like
    :class:`ConvDecoder`'s ``features``. Neither is stored: without them the network, its state
    dict and its outputs are those of a surrogate built without the options."""

    def __init__(
        self,
        design_shape: Sequence[int],
        condition_dim: int,
        out_shape: Sequence[int],
        *,
        channels: Sequence[int] = (16, 32, 64),
        hidden: Sequence[int] = (128,),
        log_output: bool = False,
        theta: np.ndarray | None = None,
        conditions: np.ndarray | None = None,
        u: np.ndarray | None = None,
        condition_maps: ConditionMaps | None = None,
        condition_features: GoalFeatures | None = None,
    ):
        super().__init__()
        if (condition_maps is not None or condition_features is not None) and not condition_dim:
            raise ValueError("condition_maps and condition_features need conditions (condition_dim > 0)")
        height, width = design_shape
        self.condition_maps, self.condition_features = condition_maps, condition_features
        read = int(condition_features.out_dim) if condition_features is not None else int(condition_dim)
        if condition_features is not None and conditions is not None:
            with torch.no_grad():
                conditions = condition_features(torch.as_tensor(np.asarray(conditions), dtype=torch.float32)).numpy()
        self.design_in = Standardize((1,))  # one mean and spread for every pixel
        self.condition_in = Standardize((max(read, 1),))
        self.out = Standardize((flat_size(out_shape),), inverse=True)
        self.log_output, self.condition_dim, self.out_shape = bool(log_output), int(condition_dim), tuple(out_shape)
        self.condition_read = read if condition_dim else 0
        if theta is not None:
            self.design_in.fit(np.asarray(theta).reshape(-1, 1))
        if conditions is not None and condition_dim:
            self.condition_in.fit(np.asarray(conditions).reshape(len(conditions), -1))
        if u is not None:
            target = np.asarray(u, dtype=np.float64).reshape(len(u), -1)
            self.out.fit(np.log(target) if self.log_output else target)
        in_channels = 1 + (0 if condition_maps is None else int(condition_maps.out_channels))
        self.features = _conv_stack(channels, in_channels)
        n_features = channels[-1] * _halved(height, len(channels)) * _halved(width, len(channels))
        self.head = mlp(n_features + self.condition_read, flat_size(out_shape), hidden, activation=nn.GELU)

    def forward(self, theta: Tensor, conditions: Tensor | None = None) -> Tensor:
        x, c = self.design_in(theta)[:, None], None
        if self.condition_dim:
            assert conditions is not None, "a conditioned surrogate needs the conditions"
            c = conditions.flatten(1)
            if self.condition_maps is not None:  # more input channels of the first convolution
                x = torch.cat([x, self.condition_maps(c).to(x.dtype)], dim=1)
        x = self.features(x).flatten(1)
        if c is not None:
            read = c if self.condition_features is None else self.condition_features(c)
            x = torch.cat([x, self.condition_in(read)], dim=1)
        y = self.out(self.head(x))
        return (y.exp() if self.log_output else y).reshape(len(theta), *self.out_shape)


class ConvDecoder(nn.Module):
    """Goals ``(n, k)`` -> designs ``(n, H, W)`` inside the box ``[low, high]``: an MLP from the
    standardized goal to a coarse feature grid, transposed convolutions doubling it up to at least
    ``(H, W)``, cropped, and a sigmoid onto the box (:class:`amorsyn.nn.nets.BoxOutput`); with
    ``filter_radius`` r > 0 the design is then density-filtered (:func:`density_filtered`), for
    a box of one low and one high bound. ``features``: a module the goals pass through first
    (goals -> ``(n, features.out_dim)``, a problem's known function of its conditions, say),
    standardized on ``features(goals)``."""

    cone: Tensor  # the density filter's weights, a buffer (with ``filter_radius`` only)

    def __init__(
        self,
        goal_dim: int,
        design_shape: Sequence[int],
        low: np.ndarray | float,
        high: np.ndarray | float,
        *,
        channels: Sequence[int] = (64, 32, 16),
        hidden: Sequence[int] = (128,),
        goals: np.ndarray | None = None,
        initial_design: float | None = None,
        filter_radius: float = 0.0,
        features: GoalFeatures | None = None,
    ):
        super().__init__()
        self.features = features
        self.design_shape = (int(design_shape[0]), int(design_shape[1]))
        self.filter_radius = float(filter_radius)
        if self.filter_radius > 0:  # a fixed buffer, in the state dict only of decoders that have it
            self.register_buffer("cone", density_filter_kernel(self.filter_radius))
        self.goal_in, goal_dim = goal_input(goal_dim, goals, features)
        levels = len(channels)
        self.coarse = (channels[0], _halved(self.design_shape[0], levels), _halved(self.design_shape[1], levels))
        self.head = nn.Sequential(mlp(goal_dim, int(np.prod(self.coarse)), hidden, activation=nn.GELU), nn.GELU())
        layers: list[nn.Module] = []
        for a, b in zip(channels, (*channels[1:], 1), strict=True):
            layers += [nn.ConvTranspose2d(a, b, 4, stride=2, padding=1), nn.GELU()]
        self.up = nn.Sequential(*layers[:-1])  # no activation after the last: its output is the logit
        self.box = BoxOutput(low, high)
        if initial_design is not None:  # start every design near one value (a volume fraction, say)
            span = float(np.max(np.asarray(high) - np.asarray(low)))
            p = min(max((initial_design - float(np.min(low))) / span, 1e-3), 1 - 1e-3)
            last = self.up[-1]
            assert isinstance(last, nn.ConvTranspose2d) and last.bias is not None
            with torch.no_grad():
                last.bias.fill_(math.log(p / (1 - p)))

    def logits(self, g: Tensor) -> Tensor:
        """The pixels' logits ``(n, H, W)``, before the box and the filter."""
        x = self.head(self.goal_in(read_goals(g, self.features))).reshape(len(g), *self.coarse)
        return self.up(x)[:, 0, : self.design_shape[0], : self.design_shape[1]]

    def forward(self, g: Tensor) -> Tensor:
        design = self.box(self.logits(g))
        return density_filtered(design, self.cone) if self.filter_radius > 0 else design


def density_filter_kernel(radius: float) -> Tensor:
    """The cone weights max(0, r - distance) of topology optimization's density filter, on the
    pixels within ``ceil(r) - 1`` of the centre (EngiBench's Beams2D filter), ``(1, 1, k, k)``."""
    reach = math.ceil(radius) - 1
    offsets = torch.arange(-reach, reach + 1, dtype=torch.float64)
    distance = torch.hypot(offsets[:, None], offsets[None, :])
    return (radius - distance).clamp_min(0.0)[None, None].float()


def density_filtered(design: Tensor, cone: Tensor) -> Tensor:
    """Each pixel the cone-weighted mean of its neighbours inside the image (H x / H 1): a
    convex combination, so a design in a uniform box stays in it, and a checkerboard, which a
    finite-element solve rewards and a surrogate cannot judge, is smoothed away."""
    reach = cone.shape[-1] // 2
    x = design[:, None].to(cone.dtype)
    weights = torch.nn.functional.conv2d(torch.ones_like(x[:1]), cone, padding=reach)
    return (torch.nn.functional.conv2d(x, cone, padding=reach) / weights)[:, 0].to(design.dtype)

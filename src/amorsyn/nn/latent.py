"""A learned low-dimensional design space: principal components of the data's designs, which an
encoder outputs into and per-goal optimization runs in.

An encoder of image designs trained through a surrogate finds patterns the data never show
(checkerboards) where the surrogate's judgement means nothing. Outputting k coordinates of the
data's principal directions instead of every pixel leaves it no such pattern to find: every
design it can give is the data's mean plus a combination of the data's own modes of variation.

:class:`PCADesignSpace` is the affine map ``z (n, k) <-> theta (n, *design_shape)``, fitted once in
float64 and kept as buffers, so a network holding it round-trips through checkpoints with no
data. :class:`LatentOutput` is an encoder's output layer through it and :func:`latent_mlp` an MLP
encoder ending in one. :class:`LatentDecoder` gives image designs' logits from a bounded region
of the space, for an output that thresholds them (a density budget,
:class:`amorsyn.nn.budget.BudgetedDecoder`). The decoded designs are not mapped into the problem's hard bounds (no
sigmoid, no clamp: either would bend the flat space, and a clamp stops gradients): evaluation clips
every method's designs into the bounds before simulating them
(:func:`amorsyn.fit.optimize.clip_to_design_space`), and a regularizer can keep training there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn

from .convnets import goal_input, read_goals
from .nets import Standardize, flat_size, mlp


class PCADesignSpace(nn.Module):
    """The mean and the top ``k`` principal directions of designs ``(n, *design_shape)``.

    ``encode(theta) -> z (n, k)`` projects onto the directions, ``decode(z) -> theta`` maps back
    (``forward`` is ``decode``); both are affine and differentiable, and ``encode(decode(z)) == z``.
    Built as ``PCADesignSpace(design_shape, k)`` it holds zeros for a checkpoint to fill;
    :meth:`fit` makes a fitted one.

    Buffers: ``mean (D,)``, ``components (k, D)`` (orthonormal rows, D the design's size),
    ``explained_variance (k,)`` (the data's variance along each direction) and ``total_variance
    (1,)`` (the data's whole variance; one entry, not a 0-dimensional tensor, which checkpoints
    cannot digest).
    """

    mean: Tensor
    components: Tensor
    explained_variance: Tensor
    total_variance: Tensor

    def __init__(self, design_shape: Sequence[int], k: int, *, dtype: torch.dtype | None = None):
        super().__init__()
        self.design_shape = tuple(int(s) for s in design_shape)
        size = flat_size(self.design_shape)
        if not 1 <= int(k) <= size:
            raise ValueError(f"a design space of {size} entries has 1 to {size} principal directions, not {k}")
        self.register_buffer("mean", torch.zeros(size, dtype=dtype))
        self.register_buffer("components", torch.zeros((int(k), size), dtype=dtype))
        self.register_buffer("explained_variance", torch.zeros(int(k), dtype=dtype))
        self.register_buffer("total_variance", torch.zeros(1, dtype=dtype))

    @classmethod
    def fit(
        cls,
        designs: np.ndarray | Tensor,
        *,
        k: int | None = None,
        variance: float | None = None,
        dtype: torch.dtype | None = None,
    ) -> PCADesignSpace:
        """The space of designs ``(n, *design_shape)``: ``k`` directions, or the fewest whose
        explained variance reaches the fraction ``variance`` of the whole (exactly one of the two).

        Computed by an SVD of the centred designs in float64; each direction's sign is fixed (its
        largest entry positive, as scikit-learn's ``svd_flip``) so the same designs give the same
        space whatever the BLAS. ``dtype``: the buffers' (torch's default if None).
        """
        x = np.asarray(designs.detach().cpu() if isinstance(designs, Tensor) else designs, dtype=np.float64)
        if x.ndim < 2 or len(x) < 2:
            raise ValueError(f"a design space is fitted on at least 2 designs (n, *design_shape), got shape {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError("the designs a design space is fitted on must be finite")
        if (k is None) == (variance is None):
            raise ValueError("give exactly one of k (the number of directions) and variance (a fraction)")
        flat = x.reshape(len(x), -1)
        mean = flat.mean(0)
        # numpy's SVD rather than scikit-learn's PCA: an SVD is all PCA is, and it needs no dependency
        _, singular, vt = np.linalg.svd(flat - mean, full_matrices=False)
        per_direction = singular**2 / (len(x) - 1)
        total = float(per_direction.sum())
        if variance is not None:
            if not 0 < variance <= 1:
                raise ValueError(f"the explained-variance fraction must lie in (0, 1], got {variance}")
            if total == 0:
                raise ValueError("the designs are all the same: no direction explains any variance")
            reached = np.cumsum(per_direction) >= variance * total * (1 - 1e-12)
            k = int(np.argmax(reached)) + 1
        assert k is not None
        if not 1 <= k <= len(per_direction):
            limit = len(per_direction)
            raise ValueError(f"{len(x)} designs of {flat.shape[1]} entries give 1 to {limit} directions, not {k}")
        top = vt[:k]
        signs = np.sign(top[np.arange(k), np.abs(top).argmax(1)])
        top = top * np.where(signs == 0, 1.0, signs)[:, None]
        space = cls(x.shape[1:], k, dtype=dtype)
        with torch.no_grad():
            space.mean.copy_(torch.from_numpy(mean))
            space.components.copy_(torch.from_numpy(np.ascontiguousarray(top)))
            space.explained_variance.copy_(torch.from_numpy(per_direction[:k].copy()))
            space.total_variance.fill_(total)
        return space

    @classmethod
    def for_designs(cls, design_shape: Sequence[int], designs: np.ndarray | Tensor | None, k: int) -> PCADesignSpace:
        """:meth:`fit` on ``designs`` with ``k`` directions, or, where ``designs`` is None (a network
        built for a checkpoint to fill: ``make_encoder(None, ...)``), an empty space of that size."""
        if designs is None:
            return cls(design_shape, k)
        space = cls.fit(designs, k=k)
        if space.design_shape != tuple(design_shape):
            expected = tuple(design_shape)
            raise ValueError(f"designs of shape {space.design_shape} given for a design space of shape {expected}")
        return space

    @property
    def k(self) -> int:
        """The number of directions (the latent dimension)."""
        return int(self.components.shape[0])

    @property
    def explained_variance_ratio(self) -> float:
        """The share of the data's variance the ``k`` directions explain, in [0, 1]."""
        total = float(self.total_variance[0])
        return float(self.explained_variance.sum()) / total if total > 0 else 1.0

    def encode(self, theta: Tensor) -> Tensor:
        """Latent coordinates ``(n, k)`` of designs ``(n, *design_shape)``: their projection."""
        return (theta.reshape(len(theta), -1) - self.mean) @ self.components.T

    def decode(self, z: Tensor) -> Tensor:
        """Designs ``(n, *design_shape)`` of latent coordinates ``(n, k)``: the mean plus them
        times the directions."""
        return (self.mean + z @ self.components).reshape(len(z), *self.design_shape)

    def forward(self, z: Tensor) -> Tensor:
        return self.decode(z)


class LatentOutput(nn.Module):
    """An encoder's output layer: ``k`` numbers per goal decoded into a design by ``space``.

    The numbers are latent coordinates in units of each direction's spread in the data (its
    standard deviation), so the network before it aims at targets of unit scale, as a
    de-standardized output does. A direction the data do not vary along (zero spread) is fixed at
    the mean. Designs are left unbounded (see the module's notes).
    """

    def __init__(self, space: PCADesignSpace):
        super().__init__()
        self.space = space

    def forward(self, x: Tensor) -> Tensor:
        return self.space.decode(x * self.space.explained_variance.sqrt())


def latent_mlp(
    in_shape: Sequence[int],
    space: PCADesignSpace,
    hidden: Sequence[int],
    *,
    x: np.ndarray | None = None,
    activation: type[nn.Module] = nn.ReLU,
) -> nn.Sequential:
    """An MLP encoder from goals ``in_shape`` (standardized with the statistics of goals ``x``;
    None when a checkpoint will be loaded) to ``space.k`` numbers, decoded by :class:`LatentOutput`.

    A problem's ``make_encoder`` (``k`` from its architecture: a rebuilt network has no data to
    choose it from)::

        designs, goals = (None, None) if data is None else (data.theta, data.g)
        return latent_mlp(self.goal_shape, PCADesignSpace.for_designs(self.design_shape, designs, k), hidden, x=goals)
    """
    n_in = flat_size(in_shape)
    inp = Standardize((n_in,))
    if x is not None:
        inp.fit(np.asarray(x).reshape(len(x), -1))
    return nn.Sequential(nn.Flatten(), inp, mlp(n_in, space.k, hidden, activation=activation), LatentOutput(space))


class LatentDecoder(nn.Module):
    """Goals ``(n, d)`` -> logits ``(n, *design_shape)`` of designs in ``space``: an MLP from the
    standardized goals (or their ``features``) to ``k`` coordinates held within ``trust`` spreads
    of the data along each direction (``trust * tanh``), decoded, and scaled about ``level`` by
    ``sharpness``: ``logits = sharpness * (decode(z) - level)``.

    The bound keeps every design near the data, where a surrogate fitted on them can judge it: the
    data's own designs lie within a few spreads, and a surrogate is trusted no further. ``forward``
    is ``sigmoid(logits)``; a budgeted output shifts the logits before the sigmoid instead.
    ``features``: a :class:`amorsyn.nn.convnets.GoalFeatures` the goals pass through first.
    """

    def __init__(
        self,
        goal_dim: int,
        space: PCADesignSpace,
        hidden: Sequence[int] = (256, 256),
        *,
        goals: np.ndarray | None = None,
        features: nn.Module | None = None,
        trust: float = 3.0,
        sharpness: float = 12.0,
        level: float = 0.5,
        activation: type[nn.Module] = nn.GELU,
    ):
        super().__init__()
        if trust <= 0 or sharpness <= 0:
            raise ValueError(f"a latent decoder's trust and sharpness must be positive, got {trust} and {sharpness}")
        self.space, self.features = space, features
        self.trust, self.sharpness, self.level = float(trust), float(sharpness), float(level)
        self.goal_in, goal_dim = goal_input(goal_dim, goals, features)
        self.net = mlp(goal_dim, space.k, hidden, activation=activation)

    def latent(self, g: Tensor) -> Tensor:
        """The coordinates ``(n, k)`` of each goal's design, each within ``trust`` spreads."""
        spread = self.space.explained_variance.sqrt().to(g.dtype)
        return self.trust * torch.tanh(self.net(self.goal_in(read_goals(g, self.features)))) * spread

    def logits(self, g: Tensor) -> Tensor:
        return self.logits_of(self.latent(g))

    def logits_of(self, z: Tensor) -> Tensor:
        """The logits ``(n, *design_shape)`` of latent coordinates ``(n, k)``."""
        return self.sharpness * (self.space.decode(z) - self.level)

    def forward(self, g: Tensor) -> Tensor:
        return torch.sigmoid(self.logits(g))


__all__ = ["LatentDecoder", "LatentOutput", "PCADesignSpace", "latent_mlp"]

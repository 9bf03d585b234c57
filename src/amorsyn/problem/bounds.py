"""Hard design bounds, some of whose entries may wrap (an angle): ``Bounds``.

``design_bounds()`` returns ``(low, high)``; a problem with periodic entries returns
``Bounds(low, high, periodic=mask)`` instead, which unpacks the same way. A periodic entry is
never outside its bounds: the design at ``high + d`` is the design at ``low + d``. Evaluation maps
designs into the bounds by :func:`into_bounds` before simulating (clipping the others), encoders
wrap their periodic outputs (:class:`amorsyn.nn.nets.BoxOutput`) and L-BFGS-B leaves them unbounded,
so no method is held at a seam such as -pi/pi that the physics does not have.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class Bounds(tuple):
    """``(low, high)`` of the design space with ``periodic``: which entries wrap, a bool array of
    the design's shape (or broadcastable to it)."""

    periodic: np.ndarray

    def __new__(cls, low: Any, high: Any, periodic: Any = False) -> Bounds:
        bounds = super().__new__(cls, (low, high))
        bounds.periodic = np.asarray(periodic, dtype=bool)
        return bounds

    def __getnewargs__(self) -> tuple[Any, ...]:  # copies and pickles keep the mask
        return (self[0], self[1], self.periodic)


def periodic_mask(bounds: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """Which entries of a design of ``shape`` wrap, or None where none does."""
    if not isinstance(bounds, Bounds) or not bounds.periodic.any():
        return None
    return np.broadcast_to(bounds.periodic, shape)


def into_bounds(theta: np.ndarray, bounds: Any) -> np.ndarray:
    """Designs ``(n, *shape)`` mapped into ``bounds``: periodic entries wrapped, the others clipped."""
    if bounds is None:
        return theta
    clipped = np.clip(theta, bounds[0], bounds[1])
    mask = periodic_mask(bounds, theta.shape[1:])
    if mask is None:
        return clipped
    low, high = (np.asarray(b, dtype=np.float64) for b in bounds)
    wrapped = low + np.mod(theta - low, high - low)
    return np.where(mask, wrapped, clipped)

"""Polylines of the extruder-path problem: lengths, uniform resampling, the shape test's goals and
the laid fibers as point sets (what the Chamfer metric compares)."""

from __future__ import annotations

import numpy as np
import torch

from . import geometry
from .shapes import SHAPES, shape

CHAMFER_SPACING = 0.01
"""Arc length between the fiber points compared with the target (the leash's element length)."""


def polyline_lengths(paths: np.ndarray) -> np.ndarray:
    """Polyline lengths ``(b,)`` of paths ``(b, k, 2)``."""
    return np.hypot(*np.moveaxis(np.diff(np.asarray(paths, dtype=np.float64), axis=1), -1, 0)).sum(1)


def uniform_resample(paths: np.ndarray, n: int) -> np.ndarray:
    """Resample polylines ``(b, k, 2)`` to ``n`` points uniformly spaced in arc length, ``(b, n, 2)``."""
    polylines = torch.as_tensor(np.asarray(paths, dtype=np.float64))
    total = geometry.arc_lengths(polylines)[:, -1:]
    s = torch.linspace(0.0, 1.0, n, dtype=polylines.dtype) * total
    with torch.no_grad():
        return geometry.resample_by_arc_length(polylines, s).numpy()


def dense_outline(points: np.ndarray) -> np.ndarray:
    """A polyline given by its corners, resampled to 2,000 points uniform in arc length: resampled
    from these to a goal's points, corners fall where the spacing puts them, not at a vertex."""
    return uniform_resample(np.asarray(points)[None], 2000)[0]


def shape_goals(n_points: int, turns: int = 1) -> np.ndarray:
    """The shape test's goals: each shape of ``shapes.SHAPES`` at the fiber length, resampled to
    ``n_points``, and turned ``turns`` times by 360 / ``turns`` degrees about its start (shape-major;
    the first turn is the paper's orientation), ``(len(SHAPES) * turns, n_points, 2)``."""

    base = np.stack([dense_outline(shape(s)) for s in SHAPES])
    a = 2 * np.pi * np.arange(turns) / turns
    rotations = np.stack([np.stack([np.cos(a), -np.sin(a)], -1), np.stack([np.sin(a), np.cos(a)], -1)], -2)
    turned = np.einsum("rij,spj->srpi", rotations, base).reshape(-1, *base.shape[1:])
    return uniform_resample(turned, n_points)


def fiber_points(u: np.ndarray, spacing: float = CHAMFER_SPACING) -> list[np.ndarray]:
    """The laid fibers as point sets: each polyline ``u[p]`` sampled every ``spacing`` and at its end."""
    out = []
    for path in np.asarray(u, dtype=np.float64):
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        s = np.append(np.arange(0.0, arc[-1], spacing), arc[-1])
        out.append(np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=1))
    return out

"""The checks of a print job: where a drawing goes on the bed, and whether each path can be laid.

Placement: with ``origin`` the drawing's origin goes to that bed position (mm). Without it the
bounding box of the selected paths is centred on the bed, so that a drawing in its own
coordinates lands on the bed with the largest margin on every side for the planned extruder
path, which swings outside the target at corners. A drawing larger than the bed, or placed off it
by ``origin``, is an error. Each path's own problems (too short, too long, crossing itself, no
area inside a closed outline, shorter than the printer lays) are reasons to skip that path.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .targets import check_target

AREA_FRACTION = 1e-6
"""A closed path enclosing less than this fraction of the square of its length encloses nothing."""

__all__ = ["check_on_printer", "path_problem", "placement"]


def placement(paths: Sequence[np.ndarray], bed: Sequence[float], origin: Sequence[float] | None) -> np.ndarray:
    """The shift (mm) that puts the drawing on the bed (see the module docstring).

    Raises:
        ValueError: an origin that is not two finite numbers, a drawing larger than the bed, or one
            ``origin`` puts off it.
    """
    bed_xy = np.asarray(bed, dtype=np.float64)
    every = np.concatenate([np.asarray(p, dtype=np.float64) for p in paths])
    every = every[np.isfinite(every).all(axis=1)]  # a path with NaN is skipped later, by its own check
    if not len(every):
        raise ValueError("the drawing has no finite coordinates")
    low, high = every.min(axis=0), every.max(axis=0)
    if origin is not None:
        shift = np.asarray(origin, dtype=np.float64)
        if shift.shape != (2,) or not np.isfinite(shift).all():
            raise ValueError(f"origin must be two finite numbers X,Y, got {origin!r}")
        hint = "move it with --origin"
    else:
        shift = 0.5 * bed_xy - 0.5 * (low + high)
        hint = "select fewer paths with --path or --layer"
    low, high = low + shift, high + shift
    if (low < -1e-9).any() or (high > bed_xy + 1e-9).any():
        raise ValueError(
            f"the drawing spans x {low[0]:.4g}..{high[0]:.4g}, y {low[1]:.4g}..{high[1]:.4g} mm on the bed, "
            f"outside the {bed_xy[0]:g} x {bed_xy[1]:g} mm bed; {hint} or scale the drawing"
        )
    return shift


def path_problem(points: np.ndarray, closed: bool, params: Any, profile: Any) -> str | None:
    """Why a drawn path (mm on the bed) cannot be laid, or None: :func:`.targets.check_target`'s
    checks, an enclosed area of nothing, or shorter than the printer lays."""
    try:
        check_target(points, params, "mm")
    except ValueError as e:
        return str(e)
    length = _length(points)
    if closed and abs(_area(points)) < AREA_FRACTION * length**2:
        return "the closed path encloses no area (its outline runs out and back)"
    shortest = profile.min_fiber_length * profile.mm_per_unit
    if length < shortest:
        return f"it is {length:.4g} mm long, shorter than the {shortest:.4g} mm printer {profile.name} can lay"
    return None


def check_on_printer(
    points: np.ndarray, label: str, profile: Any, *, planned: bool = False, hint: str = "move it with --origin"
) -> None:
    """A one-line ``ValueError`` naming ``label`` when a path (mm on the bed) is too short for the
    printer (a drawn path: its shortest fiber; a ``planned`` extruder path: its cutter offset, the
    cut comes that far before the end) or leaves its bed (``hint`` says how to move it)."""
    length = _length(points)
    if planned:
        shortest = profile.cutter_offset * profile.mm_per_unit
        if length < shortest:
            raise ValueError(
                f"{label} is {length:.4g} mm long, shorter than the {shortest:.4g} mm between cutter "
                f"and nozzle of printer {profile.name}; lengthen the path"
            )
    else:
        shortest = profile.min_fiber_length * profile.mm_per_unit
        if length < shortest:
            raise ValueError(
                f"{label} is {length:.4g} mm long, shorter than the {shortest:.4g} mm printer {profile.name} can lay"
            )
    bed = np.asarray(profile.bed_mm)
    low, high = points.min(axis=0), points.max(axis=0)
    if (low < -1e-9).any() or (high > bed + 1e-9).any():
        raise ValueError(
            f"{label} spans x {low[0]:.4g}..{high[0]:.4g}, y {low[1]:.4g}..{high[1]:.4g} mm, outside the "
            f"{bed[0]:g} x {bed[1]:g} mm bed of printer {profile.name}; {hint} or scale the drawing"
        )


def _length(points: np.ndarray) -> float:
    return float(np.hypot(*np.diff(np.asarray(points), axis=0).T).sum())


def _area(points: np.ndarray) -> float:
    x, y = np.asarray(points, dtype=np.float64).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

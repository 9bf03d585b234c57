"""Targets of ``amorsyn plan``: reading a CSV or SVG curve, its units, and whether one print can lay it.

Units: the networks work in the paper's units, 1 unit = 10 cm (the authors' 4.35 units of fiber
per print = 43.5 cm). A target file's unit is ``mm`` (default), ``cm``, ``in`` or ``unit``; SVG
user units are read as that unit, with y pointing up (SVG's y axis is flipped so the drawing is
not mirrored).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...problems.extruder_path.intersect import is_simple
from ...problems.extruder_path.leash import LeashParams

UNITS = {"mm": 0.01, "cm": 0.1, "in": 0.254, "unit": 1.0}
"""Model units (1 unit = 10 cm) per unit of a target file."""

__all__ = ["UNITS", "check_target", "read_target"]


def read_target(path: str | Path, units: str = "mm") -> np.ndarray:
    """The points of a target file, ``(k, 2)``, in ``units``.

    A ``.svg`` file gives its first path (document order; shapes such as polylines, polygons and
    rectangles count as paths, transforms applied; of a path with several subpaths, the first),
    sampled densely along curves, with y negated to point up. An SVG whose root has a ``width`` or
    ``height`` has a physical size (:mod:`.drawings`), converted to ``units``; without one its user
    units are read as ``units``. Any other file is read as CSV: one
    ``x,y`` point per line (further columns ignored), an optional header line, blank lines and
    ``#`` comments allowed.

    Raises:
        ValueError: with a one-line message if the file is missing or cannot be read as a target.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"target file {path} does not exist")
    if path.suffix.lower() == ".svg":
        if units not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
        return _read_svg(path, units)
    return _read_csv(path)


def _read_csv(path: Path) -> np.ndarray:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (UnicodeDecodeError, OSError) as e:
        raise ValueError(f"cannot read target {path} as text: {type(e).__name__}") from None
    points: list[tuple[float, float]] = []
    seen_line = False
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")] if "," in line else line.split()
        first = not seen_line
        seen_line = True
        try:
            if len(cells) < 2:
                raise ValueError
            x, y = float(cells[0]), float(cells[1])
        except ValueError:
            if first:
                continue  # a header line
            raise ValueError(f"{path}, line {number}: expected two numbers x,y, got {line[:60]!r}") from None
        points.append((x, y))
    if len(points) < 2:
        raise ValueError(f"target {path} has {len(points)} point(s); a target needs at least 2 (x,y per line)")
    return np.array(points, dtype=np.float64)


def _read_svg(path: Path, units: str) -> np.ndarray:
    from .drawings import read_svg

    paths, _, _ = read_svg(path, units, page_origin=False)
    if not paths:
        raise ValueError(f"SVG target {path} contains no path")
    first = paths[0].points
    if len(first) < 2 or not np.hypot(*np.diff(first, axis=0).T).sum() > 0:
        raise ValueError(f"the first path of SVG target {path} has no length")
    return first / (UNITS[units] / UNITS["mm"])  # mm -> the target's units


def check_target(points: np.ndarray, params: LeashParams, units: str = "mm") -> np.ndarray:
    """Validate a target and return it in model units, ``(k, 2)`` (consecutive duplicates removed).

    Raises:
        ValueError: with a one-line message if the target has NaN or infinite values, fewer than 2
            distinct points, is shorter than two free fiber spans, longer than the fiber one print
            lays, or crosses or touches itself (a closed outline whose last point is its first is fine).
    """
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"a target must be (k, 2) points, got shape {points.shape}")
    if not np.isfinite(points).all():
        bad = int(np.argmax(~np.isfinite(points).all(axis=1)))
        raise ValueError(f"the target has NaN or infinite coordinates (first at point {bad + 1})")
    keep = np.concatenate([[True], np.any(np.diff(points, axis=0) != 0, axis=1)])
    points = points[keep] * UNITS[units]
    if len(points) < 2:
        raise ValueError("the target has fewer than 2 distinct points")
    length = float(np.hypot(*np.diff(points, axis=0).T).sum())
    per_unit = UNITS[units]
    if length > params.fiber_limit * (1 + 1e-6):
        raise ValueError(
            f"the target is {length / per_unit:.4g} {units} long, more than the "
            f"{params.fiber_limit / per_unit:.4g} {units} of fiber one print lays; "
            "scale it down or check --units"
        )
    shortest = 2 * params.free_length
    if length < shortest:
        raise ValueError(
            f"the target is {length / per_unit:.4g} {units} long, shorter than the "
            f"{shortest / per_unit:.4g} {units} (two free fiber spans) a print needs; check --units"
        )
    if not is_simple(points, closed=looks_closed(points)):
        raise ValueError("the target crosses or touches itself; fiber cannot be laid over itself")
    return points


def looks_closed(points: np.ndarray) -> bool:
    """Whether a target is a loop: its ends are within two typical steps and 5 % of its length of
    each other, as when a file leaves out the closing point of a sampled loop. A loop is tested
    for crossings with its closing segment too, so the verdict does not depend on where it starts."""
    if len(points) < 3:
        return False
    steps = np.hypot(*np.diff(points, axis=0).T)
    gap = float(np.hypot(*(points[-1] - points[0])))
    return gap <= min(2 * float(np.median(steps)), 0.05 * float(steps.sum()))

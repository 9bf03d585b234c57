"""Targets of ``amorsyn plan``: reading a CSV or SVG curve, its units, and whether one print can lay it.

Units: the networks work in the paper's units, 1 unit = 10 cm (the authors' 4.35 units of fiber
per print = 43.5 cm). A target file's unit is ``mm`` (default), ``cm``, ``in`` or ``unit``; SVG
user units are read as that unit, with y pointing up (SVG's y axis is flipped so the drawing is
not mirrored).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ...problems.extruder_path.intersect import is_simple
from ...problems.extruder_path.leash import LeashParams

UNITS = {"mm": 0.01, "cm": 0.1, "in": 0.254, "unit": 1.0}
"""Model units (1 unit = 10 cm) per unit of a target file."""

__all__ = ["UNITS", "check_target", "read_target"]


def read_target(path: str | Path) -> np.ndarray:
    """The points of a target file, ``(k, 2)``, in the file's own units.

    A ``.svg`` file gives its first path (document order; shapes such as polylines, polygons and
    rectangles count as paths, transforms applied; of a path with several subpaths, the first),
    sampled densely along curves, with y flipped to point up. Any other file is read as CSV: one
    ``x,y`` point per line (further columns ignored), an optional header line, blank lines and
    ``#`` comments allowed.

    Raises:
        ValueError: with a one-line message if the file is missing or cannot be read as a target.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"target file {path} does not exist")
    if path.suffix.lower() == ".svg":
        return _read_svg(path)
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


def _read_svg(path: Path) -> np.ndarray:
    try:
        from svgpathtools import Document, Line
        from svgpathtools.document import CONVERSIONS
    except ImportError:  # pragma: no cover - a dependency
        raise ValueError("reading SVG targets needs svgpathtools: pip install svgpathtools") from None
    try:
        document = Document(str(path))
        # svgpathtools flattens group by group; pick the first drawable element in document order.
        elements = [
            e for e in document.tree.iter() if isinstance(e.tag, str) and e.tag.rsplit("}", 1)[-1] in CONVERSIONS
        ]
        paths = []
        for element in elements:
            paths = [p for p in document.paths(path_filter=lambda e, element=element: e is element) if len(p)]
            if paths:
                break
        if not paths:  # drawable elements outside plain groups
            paths = [p for p in document.paths() if len(p)]
    except Exception as e:
        message = str(e).strip().splitlines()[0][:120] if str(e).strip() else type(e).__name__
        raise ValueError(f"cannot read SVG target {path}: {message}") from None
    if not paths:
        raise ValueError(f"SVG target {path} contains no path")
    first = paths[0].continuous_subpaths()[0]
    total = float(first.length())
    if not total > 0 or not math.isfinite(total):
        raise ValueError(f"the first path of SVG target {path} has no length")
    points = [first[0].start]
    for segment in first:
        if isinstance(segment, Line):
            points.append(segment.end)
            continue
        k = max(8, int(math.ceil(2000 * float(segment.length()) / total)))
        points += [segment.point(t) for t in np.linspace(0.0, 1.0, k + 1)[1:]]
    z = np.array(points, dtype=np.complex128)
    return np.stack([z.real, -z.imag], axis=1)  # SVG's y axis points down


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
    if not is_simple(points, closed=False):
        raise ValueError("the target crosses or touches itself; fiber cannot be laid over itself")
    return points

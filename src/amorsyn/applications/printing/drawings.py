"""Drawings for ``amorsyn plan``: every fiber path of an SVG, DXF or CSV file, in millimetres, y up.

* **SVG**: :mod:`.svg` (svgelements; every visible shape with its whole transform chain, clones too);
* **DXF**: :mod:`.dxf` (ezdxf; blocks expanded, curves flattened, pieces chained);
* **CSV** (any other suffix): one path of x,y points, in ``units`` (see :func:`.targets.read_target`).

:func:`load_drawing` gives the paths and what was skipped (text, invisible or degenerate elements,
elements larger than the bed) with the reason; :func:`read_drawing` the paths alone.
:func:`crossings` finds the pairs of paths that cross each other (allowed: layups cross).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .dxf import JOIN_TOLERANCE_MM
from .svg import CURVE_TOLERANCE_MM, MM_PER_PX, read_svg
from .targets import UNITS

CLOSED_TOLERANCE_MM = 1e-6
"""A path whose ends are this close is closed."""

CROSSING_SAMPLES = 600
"""Paths are compared for crossings at most this many segments each (vertices kept evenly)."""

__all__ = [
    "CURVE_TOLERANCE_MM",
    "JOIN_TOLERANCE_MM",
    "MM_PER_PX",
    "Drawing",
    "DrawingPath",
    "Skipped",
    "crossings",
    "load_drawing",
    "read_drawing",
    "read_svg",
    "select_paths",
]


@dataclass
class DrawingPath:
    """One fiber path of a drawing: its name (SVG id, DXF handle or index), points ``(k, 2)`` in mm."""

    name: str
    points: np.ndarray
    layers: tuple[str, ...] = ()
    closed: bool = field(init=False)

    def __post_init__(self) -> None:
        ends = np.asarray(self.points)[[0, -1]] if len(self.points) else np.zeros((2, 2))
        self.closed = bool(len(self.points) > 2 and np.all(np.abs(ends[0] - ends[1]) <= CLOSED_TOLERANCE_MM))

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(np.asarray(self.points), axis=0).T).sum()) if len(self.points) > 1 else 0.0


@dataclass(frozen=True)
class Skipped:
    """An element of a drawing that is not a fiber path: its name, kind (``text``, ``shape``, a
    DXF entity type), why it is skipped, its layers, and whether it is a contour that cannot be
    laid (larger than the bed, degenerate: ``unlayable``, an error with ``--strict``) rather than
    something that is not a contour (text, an invisible element)."""

    name: str
    kind: str
    reason: str
    layers: tuple[str, ...] = ()
    unlayable: bool = False

    def to_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "reason": self.reason, "layers": list(self.layers)}


@dataclass
class Drawing:
    """The paths of a drawing (mm, y up) and the elements skipped while reading it."""

    paths: list[DrawingPath]
    skipped: list[Skipped]


def load_drawing(path: str | Path, units: str = "mm", *, max_extent_mm: float | None = None) -> Drawing:
    """The paths and skipped elements of a drawing (see the module docstring).

    ``units`` is the unit of a CSV file and of drawings without a physical size;
    ``max_extent_mm``: an element wider or taller is skipped before it is sampled (the bed's size).

    Raises:
        ValueError: with a one-line message naming the file if it is missing or unreadable.
    """
    path = Path(path)
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    if not path.is_file():
        raise ValueError(f"drawing {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".svg":
        paths, _, skipped = read_svg(path, units, max_extent_mm=max_extent_mm)
    elif suffix == ".dxf":
        from .dxf import read_dxf

        paths, skipped = read_dxf(path, units, max_extent_mm=max_extent_mm)
    else:
        from .targets import read_target

        mm = UNITS[units] / UNITS["mm"]
        paths, skipped = [DrawingPath("1", read_target(path) * mm)], []
    seen: dict[str, int] = {}
    for p in paths:  # names are unique: a clone's several shapes, or ids a file repeats, get -2, -3, ...
        seen[p.name] = seen.get(p.name, 0) + 1
        if seen[p.name] > 1:
            p.name = f"{p.name}-{seen[p.name]}"
    return Drawing(paths, skipped)


def read_drawing(path: str | Path, units: str = "mm") -> list[DrawingPath]:
    """Every fiber path of a drawing, in millimetres with y up (:func:`load_drawing`'s paths).

    Raises:
        ValueError: with a one-line message naming the file if it is missing, unreadable or has no path.
    """
    paths = load_drawing(path, units).paths
    if not paths:
        raise ValueError(f"drawing {path} contains no path")
    return paths


def select_paths(paths: list[DrawingPath], ids: list[str] | None, layers: list[str] | None) -> list[DrawingPath]:
    """The paths named in ``ids`` or lying in one of ``layers`` (all of them when both are empty).

    Raises:
        ValueError: an id or layer that names no path.
    """
    if not ids and not layers:
        return paths
    names = {p.name for p in paths}
    known_layers = {layer for p in paths for layer in p.layers}
    for wanted, known, what in ((ids or [], names, "path id"), (layers or [], known_layers, "layer")):
        missing = [w for w in wanted if w not in known]
        if missing:
            some = ", ".join(sorted(known)[:8]) or "none"
            raise ValueError(f"no {what} {missing[0]!r} in the drawing (it has: {some})")
    return [p for p in paths if p.name in (ids or []) or set(p.layers) & set(layers or [])]


def crossings(paths: list[np.ndarray]) -> list[tuple[int, int]]:
    """The pairs ``(i, j)``, ``i < j``, of polylines (mm) that cross or touch each other.

    Hand-written (no runtime geometry library): bounding boxes first, then every segment pair of
    the two paths at once (each path thinned to ``CROSSING_SAMPLES`` segments, its ends kept).
    """
    thin = [_thinned(np.asarray(p, dtype=np.float64)) for p in paths]
    boxes = np.array([[*p.min(axis=0), *p.max(axis=0)] for p in thin])
    found = []
    for i in range(len(thin)):
        for j in range(i + 1, len(thin)):
            a, b = boxes[i], boxes[j]
            if a[0] > b[2] or b[0] > a[2] or a[1] > b[3] or b[1] > a[3]:
                continue
            if _polylines_meet(thin[i], thin[j]):
                found.append((i, j))
    return found


def _thinned(points: np.ndarray) -> np.ndarray:
    if len(points) <= CROSSING_SAMPLES + 1:
        return points
    keep = np.unique(np.linspace(0, len(points) - 1, CROSSING_SAMPLES + 1).round().astype(int))
    return points[keep]


def _polylines_meet(p: np.ndarray, q: np.ndarray) -> bool:
    a, b = p[:-1, None, :], p[1:, None, :]  # (n, 1, 2)
    c, d = q[None, :-1, :], q[None, 1:, :]  # (1, m, 2)

    def orient(u, v, w):
        return np.sign(
            (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])
        )

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return bool(((o1 * o2 <= 0) & (o3 * o4 <= 0) & ~((o1 == 0) & (o2 == 0) & (o3 == 0) & (o4 == 0))).any())

"""Drawings for ``amorsyn plan``: every fiber path of an SVG, DXF or CSV file, in millimetres, y up.

* **SVG** (svgelements): the file's physical size is honoured. When the root ``<svg>`` has a
  ``width`` or ``height``, user units are mapped through the ``viewBox`` to that size (CSS units:
  ``mm``, ``cm``, ``in``, ``pt``, ``pc``, and ``px`` or no unit = 1/96 in); nested transforms are
  applied. Without ``width`` and ``height`` the file has no physical size and user units are read
  as ``units``. Every shape element (``path``, ``polyline``, ``polygon``, ``rect``, ``circle``,
  ``ellipse``, ``line``) is a fiber path; a path with several subpaths gives one per subpath (named
  ``id``, ``id.2``, ...). A path's layers are the ``id`` and ``inkscape:label`` of its enclosing
  groups. y is flipped to point up: ``y = page height - y_svg``, so the page's lower-left corner
  is the origin (the legacy single-target reader, :func:`.targets.read_target`, negates y instead).
* **DXF** (ezdxf): LWPOLYLINE, POLYLINE, SPLINE, ARC, CIRCLE, ELLIPSE and LINE entities of the
  modelspace, curves flattened; open pieces of one layer are chained end to end where their ends
  meet within ``JOIN_TOLERANCE_MM``. Units from the header's ``$INSUNITS`` (unitless: ``units``).
  A path is named by its entity handle (its first entity's, for a chain); its layer is the DXF layer.
* **CSV** (any other suffix): one path of x,y points, in ``units`` (see :func:`.targets.read_target`).

XML is parsed by the standard library's expat through svgelements; expat (>= 2.4) refuses
entity-expansion bombs ("limit on input amplification factor"), which is reported as an
unreadable file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .targets import UNITS

MM_PER_PX = 1.0 / (96.0 * 0.0393701)
"""CSS pixel, 1/96 inch, as svgelements converts millimetres (0.0393701 in/mm): a drawing sized in
mm or cm comes back exact, one in inches or px within 5e-7 of its size."""

CURVE_TOLERANCE_MM = 0.05
"""Largest distance between a curve and the polyline it is flattened to."""

JOIN_TOLERANCE_MM = 0.01
"""DXF pieces whose ends are this close are chained into one path."""

CLOSED_TOLERANCE_MM = 1e-6
"""A path whose ends are this close is closed."""

INKSCAPE_LABEL = "{http://www.inkscape.org/namespaces/inkscape}label"
"""The attribute naming an Inkscape layer (a group), as svgelements keys it."""

_DXF_MM_PER_UNIT = {1: 25.4, 2: 304.8, 4: 1.0, 5: 10.0, 6: 1000.0, 14: 100.0}
"""``$INSUNITS`` codes: inch, foot, mm, cm, m, dm."""

__all__ = ["DrawingPath", "read_drawing", "select_paths"]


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


def read_drawing(path: str | Path, units: str = "mm") -> list[DrawingPath]:
    """Every fiber path of a drawing, in millimetres with y up (see the module docstring).

    ``units`` is the unit of a CSV file and of drawings without a physical size.

    Raises:
        ValueError: with a one-line message naming the file if it is missing, unreadable or has no path.
    """
    path = Path(path)
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    if not path.is_file():
        raise ValueError(f"drawing {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".svg":
        paths = read_svg(path, units)[0]
    elif suffix == ".dxf":
        paths = _read_dxf(path, units)
    else:
        from .targets import read_target

        mm = UNITS[units] / UNITS["mm"]
        paths = [DrawingPath("1", read_target(path) * mm)]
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


# ---- SVG ----------------------------------------------------------------------------------------
def read_svg(path: Path, units: str = "mm", *, page_origin: bool = True) -> tuple[list[DrawingPath], bool]:
    """(paths, physical): the paths of an SVG in mm, y up, and whether the file has a physical size.

    ``page_origin``: y is measured up from the page's lower edge (False: y is the SVG's y negated).
    """
    from svgelements import SVG, Group, Shape
    from svgelements import Path as SvgPath

    try:
        svg = SVG.parse(str(path), reify=True, ppi=96.0)
    except Exception as e:  # expat's ParseError, and whatever svgelements raises on bad attributes
        raise ValueError(f"cannot read SVG {path}: {_first_line(e)}") from None
    root = svg.values or {}
    physical = root.get("width") is not None or root.get("height") is not None
    mm = MM_PER_PX if physical else UNITS[units] / UNITS["mm"]
    page_height = float(svg.height) if physical and svg.height and page_origin else 0.0
    paths: list[DrawingPath] = []

    def walk(group, layers: tuple[str, ...]) -> None:
        for element in group:
            if isinstance(element, Group):
                label = (element.values or {}).get(INKSCAPE_LABEL)
                names = (element.id, label)
                walk(element, layers + tuple(n for n in names if n and n not in layers))
            elif isinstance(element, Shape):
                try:
                    subpaths = list(SvgPath(element).as_subpaths())
                except Exception as e:
                    raise ValueError(f"cannot read SVG {path}: element {element.id!r}: {_first_line(e)}") from None
                base = element.id or str(len(paths) + 1)
                for k, sub in enumerate(s for s in subpaths if len(s)):
                    xy = _svg_points(sub, CURVE_TOLERANCE_MM / mm)
                    if len(xy) == 0:
                        continue
                    xy = np.stack([xy[:, 0], page_height - xy[:, 1]], axis=1) * mm
                    paths.append(DrawingPath(base if k == 0 else f"{base}.{k + 1}", xy, layers))

    walk(svg, ())
    return paths, physical


def _svg_points(subpath, tolerance: float) -> np.ndarray:
    """A subpath's vertices, curves sampled so the chord error stays below ``tolerance`` (user units)."""
    from svgelements import Close, Line, Move

    points: list[complex] = []
    for segment in subpath:
        if isinstance(segment, Move):
            if segment.end is not None:
                points.append(_complex(segment.end))
            continue
        if segment.start is None or segment.end is None:
            continue
        if not points:
            points.append(_complex(segment.start))
        if isinstance(segment, (Line, Close)):
            points.append(_complex(segment.end))
            continue
        # a point every 20 tolerances: the chord error h^2 / 8r stays within it for radii >= 50 tolerances
        count = max(8, min(4000, int(math.ceil(float(segment.length()) / (20 * tolerance)))))
        ts = np.linspace(0.0, 1.0, count + 1)[1:]
        points += [_complex(segment.point(t)) for t in ts]
    z = np.array(points, dtype=np.complex128)
    return np.stack([z.real, z.imag], axis=1)


def _complex(point: Any) -> complex:
    return complex(float(point.x), float(point.y))


# ---- DXF ----------------------------------------------------------------------------------------
def _read_dxf(path: Path, units: str) -> list[DrawingPath]:
    from ezdxf import path as dxf_path
    from ezdxf.filemanagement import readfile

    try:
        document = readfile(str(path))
    except Exception as e:  # ezdxf's DXFStructureError, IOError, UnicodeDecodeError
        raise ValueError(f"cannot read DXF {path}: {_first_line(e)}") from None
    code = int(document.header.get("$INSUNITS", 0))
    mm = _DXF_MM_PER_UNIT.get(code, UNITS[units] / UNITS["mm"])
    kinds = ("LWPOLYLINE", "POLYLINE", "SPLINE", "ARC", "CIRCLE", "ELLIPSE", "LINE")
    pieces: list[tuple[str, str, np.ndarray]] = []  # (handle, layer, points in mm)
    for entity in document.modelspace().query(" ".join(kinds)):
        try:
            flat = np.array([(v.x, v.y) for v in dxf_path.make_path(entity).flattening(CURVE_TOLERANCE_MM / mm)])
        except Exception as e:
            raise ValueError(f"cannot read DXF {path}: entity {entity.dxf.handle}: {_first_line(e)}") from None
        if len(flat):
            pieces.append((str(entity.dxf.handle), str(entity.dxf.layer), flat * mm))
    return _chain(pieces)


def _chain(pieces: list[tuple[str, str, np.ndarray]]) -> list[DrawingPath]:
    """Open pieces of one layer joined end to end (either direction) where their ends meet.

    Hand-written: ezdxf has no joining of separate entities into polylines; the pieces of a
    drawing are few, so a quadratic scan is fine.
    """

    def gap(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.hypot(*(a - b)))

    left = list(pieces)
    paths: list[DrawingPath] = []
    while left:
        handle, layer, points = left.pop(0)
        grown = True
        while grown and gap(points[-1], points[0]) > JOIN_TOLERANCE_MM:
            grown = False
            for i, (_, other_layer, other) in enumerate(left):
                if other_layer != layer:
                    continue
                for candidate in (other, other[::-1]):
                    if gap(candidate[0], points[-1]) <= JOIN_TOLERANCE_MM:
                        points = np.concatenate([points, candidate[1:]])
                    elif gap(candidate[-1], points[0]) <= JOIN_TOLERANCE_MM:
                        points = np.concatenate([candidate[:-1], points])
                    else:
                        continue
                    left.pop(i)
                    grown = True
                    break
                if grown:
                    break
        if len(points) > 2 and gap(points[-1], points[0]) <= JOIN_TOLERANCE_MM:
            points = np.concatenate([points[:-1], points[:1]])  # closed exactly
        paths.append(DrawingPath(handle, points, (layer,)))
    return paths


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0][:160] if text else type(error).__name__

"""SVG drawings for ``amorsyn plan`` (svgelements): every visible shape, its whole transform chain applied.

The file's physical size is honoured: when the root ``<svg>`` has a ``width`` or ``height``, user
units are mapped through the ``viewBox`` to that size (CSS units: ``mm``, ``cm``, ``in``, ``pt``,
``pc``, and ``px`` or no unit = 1/96 in). Without ``width`` and ``height`` user units are read as
``units``. Every shape element (``path``, ``polyline``, ``polygon``, ``rect``, ``circle``,
``ellipse``, ``line``), also inside ``<use>`` clones, is a fiber path with every transform of its
chain (the element's, its groups', the clone's, the viewBox scale) applied; a path with several
subpaths gives one per subpath (``id``, ``id.2``, ...; a clone's shapes are named after the
``<use>``). Elements that draw nothing (``opacity`` 0 on them or a group, ``visibility: hidden``,
neither stroked nor filled), text and raster images are listed as skipped; svgelements itself drops
``display: none``. y is flipped to point up: ``y = page height - y_svg``.

XML is parsed by the standard library's expat through svgelements; expat (>= 2.4) refuses
entity-expansion bombs ("limit on input amplification factor"), reported as an unreadable file.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .targets import UNITS

MM_PER_PX = 1.0 / (96.0 * 0.0393701)
"""CSS pixel, 1/96 inch, as svgelements converts millimetres (0.0393701 in/mm): a drawing sized in
mm or cm comes back exact, one in inches or px within 5e-7 of its size."""

CURVE_TOLERANCE_MM = 0.05
"""Largest distance between a curve and the polyline it is flattened to."""

INKSCAPE_LABEL = "{http://www.inkscape.org/namespaces/inkscape}label"
"""The attribute naming an Inkscape layer (a group), as svgelements keys it."""

TEXT_HINT = "text: convert it to paths (Inkscape: Path > Object to Path)"

__all__ = ["CURVE_TOLERANCE_MM", "MM_PER_PX", "read_svg"]


def read_svg(
    path: Path, units: str = "mm", *, page_origin: bool = True, max_extent_mm: float | None = None
) -> tuple[list[Any], bool, list[Any]]:
    """(paths, physical, skipped): the fiber paths of an SVG in mm, y up, whether the file has a
    physical size, and the elements skipped with their reasons (:class:`.drawings.Skipped`).

    ``page_origin``: y is measured up from the page's lower edge (False: the SVG's y negated).
    ``max_extent_mm``: a shape whose bounding box is wider or taller is skipped before it is sampled.
    """
    try:
        import svgelements  # noqa: F401 - the printing extra
    except ModuleNotFoundError:
        raise ValueError("reading drawings needs the printing extra: pip install 'amorsyn[printing]'") from None
    from svgelements import SVG, Group, Image, Shape, Text, Use
    from svgelements import Path as SvgPath

    from .drawings import DrawingPath, Skipped

    try:
        svg = SVG.parse(str(path), reify=True, ppi=96.0)
    except Exception as e:  # expat's ParseError, and whatever svgelements raises on bad attributes
        raise ValueError(f"cannot read SVG {path}: {first_line(e)}") from None
    root = svg.values or {}
    physical = root.get("width") is not None or root.get("height") is not None
    mm = MM_PER_PX if physical else UNITS[units] / UNITS["mm"]
    page_height = float(svg.height) if physical and svg.height and page_origin else 0.0
    paths: list[DrawingPath] = []
    skipped: list[Skipped] = []

    def walk(group, layers: tuple[str, ...], hidden: bool, clone: str | None) -> None:
        for element in group:
            values = element.values or {}
            gone = hidden or _opacity(values.get("opacity")) <= 0
            if isinstance(element, (Group, Use)):
                label = values.get(INKSCAPE_LABEL)
                names = (element.id, label) if isinstance(element, Group) else ()
                inner = clone or (element.id if isinstance(element, Use) else None)
                walk(element, layers + tuple(n for n in names if n and n not in layers), gone, inner)
                continue
            name = clone or getattr(element, "id", None) or str(len(paths) + len(skipped) + 1)
            if isinstance(element, Text):
                skipped.append(Skipped(name, "text", TEXT_HINT, layers))
            elif isinstance(element, Image):
                skipped.append(
                    Skipped(name, "image", "a raster image: trace it to paths (Inkscape: Path > Trace Bitmap)", layers)
                )
            elif isinstance(element, Shape):
                reason = "invisible: " + why if (why := _invisible(element, values, gone)) else None
                if reason:
                    skipped.append(Skipped(name, "shape", reason, layers))
                    continue
                reason = None if max_extent_mm is None else _too_large(element, mm, max_extent_mm)
                if reason:
                    skipped.append(Skipped(name, "shape", reason, layers, unlayable=True))
                    continue
                try:
                    # sampled in the shape's own coordinates, then mapped through its whole transform
                    # chain: svgelements leaves rotated or skewed rects, circles and ellipses unreified
                    # (their Path keeps the transform aside), and its Arc under a skew loses the axes'
                    # rotation, so the transform is applied to the points here
                    matrix = element.transform
                    subpaths = list(SvgPath(element).as_subpaths())
                except Exception as e:
                    raise ValueError(f"cannot read SVG {path}: element {name!r}: {first_line(e)}") from None
                linear = np.array([[matrix.a, matrix.c], [matrix.b, matrix.d]], dtype=np.float64)
                stretch = max(float(np.linalg.norm(linear, 2)), 1e-12)
                for k, sub in enumerate(s for s in subpaths if len(s)):
                    local = _svg_points(sub, CURVE_TOLERANCE_MM / mm / stretch)
                    if len(local) == 0:
                        continue
                    xy = local @ linear.T + [matrix.e, matrix.f]
                    xy = np.stack([xy[:, 0], page_height - xy[:, 1]], axis=1) * mm
                    paths.append(DrawingPath(name if k == 0 else f"{name}.{k + 1}", xy, layers))

    walk(svg, (), False, None)
    return paths, physical, skipped


def _opacity(value: Any) -> float:
    try:
        return float(value) if value is not None else 1.0
    except (TypeError, ValueError):
        return 1.0


def _invisible(element: Any, values: dict, hidden: bool) -> str:
    """Why a shape draws nothing ("" when it is visible)."""
    if hidden:
        return "opacity 0"
    if str(values.get("visibility", "")).strip() in ("hidden", "collapse"):
        return "visibility hidden"
    stroke, fill = getattr(element, "stroke", None), getattr(element, "fill", None)
    stroked = stroke is not None and stroke.value is not None and stroke.alpha > 0
    stroked = stroked and _opacity(values.get("stroke-opacity")) > 0
    stroked = stroked and float(getattr(element, "stroke_width", 1.0) or 0.0) > 0
    filled = fill is not None and fill.value is not None and fill.alpha > 0
    filled = filled and _opacity(values.get("fill-opacity")) > 0
    return "" if stroked or filled else "neither stroked nor filled"


def _too_large(element: Any, mm: float, limit: float) -> str | None:
    """A skip reason when the shape's bounding box (computed from its segments, not sampled) exceeds ``limit`` mm."""
    try:
        box = element.bbox(transformed=True)
    except Exception:
        return None
    if box is None:
        return None
    width, height = (float(box[2]) - float(box[0])) * mm, (float(box[3]) - float(box[1])) * mm
    if not (math.isfinite(width) and math.isfinite(height)):
        return "non-finite coordinates"
    if max(width, height) > limit:
        return f"spans {width:.4g} x {height:.4g} mm, larger than the bed ({limit:g} mm)"
    return None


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


def first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0][:160] if text else type(error).__name__

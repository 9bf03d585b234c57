"""DXF drawings for ``amorsyn plan`` (ezdxf): the modelspace's curves, blocks expanded, pieces chained.

LWPOLYLINE (bulges too), POLYLINE, SPLINE, ARC, CIRCLE, ELLIPSE and LINE entities are read; block
references (INSERT) are expanded into their entities with the insert's position, scale and
rotation, nested blocks too, through ezdxf's virtual entities (an entity on layer ``0`` of a block
takes the insert's layer). Each entity's extent is taken from the control points of its curve
(which enclose it) before it is flattened, so an entity larger than the bed is skipped at once.
Open pieces of one layer are chained end to end where their ends meet within
``JOIN_TOLERANCE_MM``. Units from the header's ``$INSUNITS`` (unitless: ``units``). A path is
named by its entity handle (a chain: its first entity's; a block's entity: ``INSERT.k``); its layer
is the DXF layer. TEXT, MTEXT, ATTRIB and HATCH are listed as skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .svg import CURVE_TOLERANCE_MM, TEXT_HINT, first_line
from .targets import UNITS

JOIN_TOLERANCE_MM = 0.01
"""DXF pieces whose ends are this close are chained into one path."""

CURVES = ("LWPOLYLINE", "POLYLINE", "SPLINE", "ARC", "CIRCLE", "ELLIPSE", "LINE")
TEXTS = ("TEXT", "MTEXT", "ATTRIB", "HATCH", "MLEADER", "DIMENSION")
MAX_BLOCK_DEPTH = 16
"""Deeper nesting of block references is refused (a block that inserts itself never ends)."""

_DXF_MM_PER_UNIT = {1: 25.4, 2: 304.8, 4: 1.0, 5: 10.0, 6: 1000.0, 14: 100.0}
"""``$INSUNITS`` codes: inch, foot, mm, cm, m, dm."""

__all__ = ["JOIN_TOLERANCE_MM", "chain", "read_dxf"]


def read_dxf(path: Path, units: str, *, max_extent_mm: float | None = None) -> tuple[list[Any], list[Any]]:
    """(paths, skipped) of a DXF file, in mm (see the module docstring)."""
    try:
        import ezdxf  # noqa: F401 - the printing extra
    except ModuleNotFoundError:
        raise ValueError("reading drawings needs the printing extra: pip install 'amorsyn[printing]'") from None
    from ezdxf.filemanagement import readfile

    from .drawings import Skipped

    try:
        document = readfile(str(path))
    except Exception as e:  # ezdxf's DXFStructureError, IOError, UnicodeDecodeError
        raise ValueError(f"cannot read DXF {path}: {first_line(e)}") from None
    code = int(document.header.get("$INSUNITS", 0))
    mm = _DXF_MM_PER_UNIT.get(code, UNITS[units] / UNITS["mm"])
    pieces: list[tuple[str, str, np.ndarray]] = []  # (name, layer, points in mm)
    skipped: list[Skipped] = []

    def visit(entity: Any, name: str, layer: str, depth: int) -> None:
        kind = entity.dxftype()
        own_layer = str(entity.dxf.get("layer", "0"))
        layer = own_layer if own_layer != "0" or depth == 0 else layer
        if kind == "INSERT":
            if depth >= MAX_BLOCK_DEPTH:
                raise ValueError(f"cannot read DXF {path}: blocks nested more than {MAX_BLOCK_DEPTH} deep at {name}")
            try:
                inner = list(entity.virtual_entities())
            except Exception as e:
                raise ValueError(f"cannot read DXF {path}: block reference {name}: {first_line(e)}") from None
            for k, child in enumerate(inner, 1):
                visit(child, f"{name}.{k}", layer, depth + 1)
        elif kind in TEXTS:
            skipped.append(Skipped(name, kind.lower(), TEXT_HINT, (layer,)))
        elif kind in CURVES:
            reason, points = _flatten(entity, mm, max_extent_mm)
            if reason:
                skipped.append(Skipped(name, kind.lower(), reason, (layer,), unlayable=True))
            elif points is not None and len(points):
                pieces.append((name, layer, points))
        else:  # POINT, SOLID, 3DFACE, IMAGE, ...: nothing a fiber can follow
            skipped.append(Skipped(name, kind.lower(), f"a {kind} entity is not a curve", (layer,)))

    for entity in document.modelspace():
        handle = str(entity.dxf.handle)
        try:
            visit(entity, handle, "0", 0)
        except ValueError:
            raise
        except Exception as e:
            raise ValueError(f"cannot read DXF {path}: entity {handle}: {first_line(e)}") from None
    return chain(pieces), skipped


def _flatten(entity: Any, mm: float, max_extent_mm: float | None) -> tuple[str | None, np.ndarray | None]:
    """(skip reason, points in mm) of one curve entity; the extent is checked before flattening."""
    if entity.dxftype() == "LINE":  # the bulk of CAD exports: no curve to build
        ends = np.array([[entity.dxf.start.x, entity.dxf.start.y], [entity.dxf.end.x, entity.dxf.end.y]]) * mm
        return _extent_reason(ends, max_extent_mm), ends
    if entity.dxftype() == "ELLIPSE" and abs(float(entity.dxf.ratio)) < 1e-9:
        return "a degenerate ellipse (axis ratio 0)", None
    from ezdxf import path as dxf_path

    curve = dxf_path.make_path(entity)
    hull = np.array([(v.x, v.y) for v in curve.control_vertices()], dtype=np.float64) * mm
    if len(hull) == 0:
        return None, None
    reason = _extent_reason(hull, max_extent_mm)
    if reason:
        return reason, None
    flat = np.array([(v.x, v.y) for v in curve.flattening(CURVE_TOLERANCE_MM / mm)], dtype=np.float64)
    return None, flat * mm


def _extent_reason(points: np.ndarray, limit: float | None) -> str | None:
    if not np.isfinite(points).all():
        return "non-finite coordinates"
    size = np.ptp(points, axis=0)
    if limit is not None and float(size.max()) > limit:
        return f"spans {size[0]:.4g} x {size[1]:.4g} mm, larger than the bed ({limit:g} mm)"
    return None


def chain(pieces: list[tuple[str, str, np.ndarray]], tolerance: float = JOIN_TOLERANCE_MM) -> list[Any]:
    """Open pieces of one layer joined end to end (either direction) where their ends meet.

    Hand-written: ezdxf has no joining of separate entities into polylines. Near-linear: the
    meeting ends are found by a k-d tree (scipy) over all ends of a layer; each end is joined to at
    most one other (the closest first), and the chains are then walked from their open ends (a
    loop: from its first piece). A chain is named by its first piece in the file.
    """
    from scipy.spatial import KDTree

    from .drawings import DrawingPath

    paths: list[tuple[int, DrawingPath]] = []
    layers = sorted({layer for _, layer, _ in pieces})
    for layer in layers:
        index = [i for i, (_, other, _) in enumerate(pieces) if other == layer]
        points = [pieces[i][2] for i in index]
        ends = np.array([p[[0, -1]] for p in points]).reshape(-1, 2)  # node 2k: start of piece k, 2k+1: end
        loop = np.array([len(p) > 2 and np.hypot(*(p[0] - p[-1])) <= tolerance for p in points])
        match = np.full(len(ends), -1)
        pairs = KDTree(ends).query_pairs(tolerance, output_type="ndarray")
        if len(pairs):
            pairs = pairs[(pairs[:, 0] // 2 != pairs[:, 1] // 2) & ~loop[pairs[:, 0] // 2] & ~loop[pairs[:, 1] // 2]]
            gaps = np.hypot(*(ends[pairs[:, 0]] - ends[pairs[:, 1]]).T)
            for a, b in pairs[np.argsort(gaps, kind="stable")]:
                if match[a] < 0 and match[b] < 0:
                    match[a], match[b] = b, a
        seen = np.zeros(len(points), dtype=bool)
        ends_open = [k for k in range(len(points)) if match[2 * k] < 0 or match[2 * k + 1] < 0]
        # a chain from its open end (entered at its start unless only its end is free), then the loops left
        runs = [_walk(k, 2 * k + int(match[2 * k] >= 0), match, seen) for k in ends_open if not seen[k]]
        runs += [_walk(k, 2 * k, match, seen) for k in range(len(points)) if not seen[k]]
        for run in runs:
            parts = [points[k][::-1] if flipped else points[k] for k, flipped in run]
            xy = np.concatenate([parts[0], *(p[1:] for p in parts[1:])])
            if len(xy) > 2 and np.hypot(*(xy[-1] - xy[0])) <= tolerance:
                xy = np.concatenate([xy[:-1], xy[:1]])  # closed exactly
            first = min(index[k] for k, _ in run)
            paths.append((first, DrawingPath(pieces[first][0], xy, (layer,))))
    return [p for _, p in sorted(paths, key=lambda item: item[0])]


def _walk(first: int, entry: int, match: np.ndarray, seen: np.ndarray) -> list[tuple[int, bool]]:
    """The pieces of one chain from piece ``first`` entered at end node ``entry``, each with whether
    it is laid reversed (entered at its end); marks them ``seen``."""
    run, piece, node = [], first, entry
    while not seen[piece]:
        seen[piece] = True
        run.append((piece, node % 2 == 1))
        node = int(match[node ^ 1])
        if node < 0:
            break
        piece = node // 2
    return run

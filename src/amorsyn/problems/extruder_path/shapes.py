"""The shape test of the paper's appendix: a square, a five-point star and an "H".

Each shape is a closed polyline, shifted so that its first point is the origin and scaled to total
length exactly 4.35, the fiber one print lays (``leash.FIBER_LIMIT``). The exact vertices follow
the authors' test code:

* square: (0, 0) -> (1.1, 0) -> (1.1, 1.1) -> (0, 1.1) -> (0, 0);
* star: 10 vertices alternating between (1, cot 36 deg) and (0, cot 36 deg + cot 18 deg), each pair
  rotated by 72 deg from the previous (a regular pentagram outline, inner/outer radius 0.382),
  closed;
* "H": from (0, 3), eight quarter/half arcs of radius 0.5 (50 points each) joined by straight
  lines and back to (0, 3): centred (-5, 2.5) 90 -> 270 deg, (-1, 1.5) 90 -> 0, (-1, -1.5)
  0 -> -90, (-5, -2.5) 90 -> 270, (5, -2.5) -90 -> 90, (1, -1.5) 270 -> 180, (1, 1.5) 180 -> 90,
  (5, 2.5) -90 -> 90. (It is an H lying on its side: two bars joined by a narrow waist.)
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from .leash import FIBER_LIMIT

__all__ = ["SHAPES", "h_shape", "normalize_shape", "random_polygons", "random_rectilinear", "shape", "square", "star"]


def normalize_shape(points: np.ndarray, length: float = FIBER_LIMIT) -> np.ndarray:
    """Shift a polyline so that it starts at the origin and scale it to total ``length``."""
    points = np.asarray(points, dtype=np.float64)
    points = points - points[0]
    total = float(np.hypot(*np.diff(points, axis=0).T).sum())
    return points * (length / total)


def square(length: float = FIBER_LIMIT) -> np.ndarray:
    """The square of side 1.1, counter-clockwise from the origin, ``(5, 2)``."""
    side = 1.1
    return normalize_shape(np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]]), length)


def star(length: float = FIBER_LIMIT, points: int = 5) -> np.ndarray:
    """The five-point star outline, closed, ``(11, 2)``."""
    inner = np.array([1.0, 1.0 / math.tan(math.radians(36))])
    outer = np.array([0.0, 1.0 / math.tan(math.radians(36)) + 1.0 / math.tan(math.radians(18))])
    vertices = []
    for k in range(points):
        a = math.radians(360.0 / points * k)
        rotation = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        vertices += [rotation @ inner, rotation @ outer]
    vertices.append(vertices[0])
    return normalize_shape(np.array(vertices), length)


_H_ARCS = (  # (centre x, centre y, start deg, end deg)
    (-5.0, 2.5, 90.0, 270.0),
    (-1.0, 1.5, 90.0, 0.0),
    (-1.0, -1.5, 0.0, -90.0),
    (-5.0, -2.5, 90.0, 270.0),
    (5.0, -2.5, -90.0, 90.0),
    (1.0, -1.5, 270.0, 180.0),
    (1.0, 1.5, 180.0, 90.0),
    (5.0, 2.5, -90.0, 90.0),
)


def h_shape(length: float = FIBER_LIMIT, arc_points: int = 50, radius: float = 0.5) -> np.ndarray:
    """The "H" outline: arcs of radius 0.5 joined by straight lines, closed at (0, 3)."""
    parts = [np.array([[0.0, 3.0]])]
    for cx, cy, start, end in _H_ARCS:
        a = np.radians(np.linspace(start, end, arc_points))
        parts.append(np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a)], axis=1))
    parts.append(np.array([[0.0, 3.0]]))
    return normalize_shape(np.concatenate(parts), length)


SHAPES = {"square": square, "star": star, "H": h_shape}
"""The shape test's shapes by name, each a function of the total length (default 4.35)."""


def shape(name: str, length: float = FIBER_LIMIT) -> np.ndarray:
    """A shape of the shape test by name (``square``, ``star`` or ``H``)."""
    try:
        return SHAPES[name](length)
    except KeyError:
        raise ValueError(f"unknown shape {name!r}; known: {', '.join(SHAPES)}") from None


def random_polygons(
    n: int,
    rng: np.random.Generator,
    length: float = FIBER_LIMIT,
    vertices: tuple[int, int] = (3, 12),
    rounded: float = 0.0,
) -> list[np.ndarray]:
    """``n`` random closed polygons, a family the shape test's outlines belong to (none of them is
    one of its shapes): between ``vertices`` corners at evenly spaced angles about a centre, each
    jittered by up to a third of the spacing, at random radii in [0.3, 1] (so star-like spikes as
    well as convex corners), starting at a random corner, each of total ``length``. A fraction
    ``rounded`` of them have about half their corners filleted, with radii log-uniform in
    [0.02, 0.2] (printed outlines' fillets, and U-turns tighter than a fiber can bend)."""
    polygons = []
    for _ in range(n):
        k = int(rng.integers(vertices[0], vertices[1] + 1))
        angles = 2 * np.pi * (np.arange(k) + rng.uniform(-1 / 3, 1 / 3, k)) / k
        radii = rng.uniform(0.3, 1.0, k)
        corners = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
        polygons.append(_finished_outline(corners, rng, length, rounded))
    return polygons


def random_rectilinear(
    n: int, rng: np.random.Generator, length: float = FIBER_LIMIT, grid: tuple[int, int] = (3, 5), rounded: float = 0.5
) -> list[np.ndarray]:
    """``n`` random closed rectilinear outlines, turned by a random angle: unions of cells of a
    random grid of 3-5 columns and rows whose widths vary 7-fold (log-uniform in [0.15, 1]), so
    narrow slots and waists beside wide bars, U-turns where a slot ends. The cells are grown from
    one at random through edge neighbours, holes filled; outlines that touch themselves at a corner
    are drawn again. Starting at a random corner, each of total ``length``; a fraction ``rounded``
    with fillets as in :func:`random_polygons`."""
    polygons: list[np.ndarray] = []
    while len(polygons) < n:
        cols, rows = (int(rng.integers(grid[0], grid[1] + 1)) for _ in range(2))
        xs = np.concatenate([[0.0], np.cumsum(np.exp(rng.uniform(np.log(0.15), 0.0, cols)))])
        ys = np.concatenate([[0.0], np.cumsum(np.exp(rng.uniform(np.log(0.15), 0.0, rows)))])
        cells = _grown_cells(cols, rows, int(rng.integers(3, cols * rows)), rng)
        loop = _outline(cells)
        if loop is None:
            continue
        corners = np.array([[xs[i], ys[j]] for i, j in loop])
        a = rng.uniform(0.0, 2 * np.pi)
        corners = corners @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        polygons.append(_finished_outline(corners, rng, length, rounded))
    return polygons


def _grown_cells(cols: int, rows: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """A ``(cols, rows)`` mask of ``size`` edge-connected cells grown from a random one, holes filled."""
    mask = np.zeros((cols, rows), dtype=bool)
    mask[int(rng.integers(cols)), int(rng.integers(rows))] = True
    while mask.sum() < size:
        frontier = np.argwhere(ndimage.binary_dilation(mask) & ~mask)  # cells sharing a side with the mask
        mask[tuple(frontier[int(rng.integers(len(frontier)))])] = True
    # scipy's stub allows None (returned only when an output array is passed)
    return ndimage.binary_fill_holes(mask)  # pyright: ignore[reportReturnType]


def _outline(mask: np.ndarray) -> list[tuple[int, int]] | None:
    """The counter-clockwise corners (grid vertex indices) of a hole-free cell mask's boundary, or
    None where the boundary passes a vertex twice (cells touching only at a corner)."""
    edges: dict[tuple[int, int], tuple[int, int]] = {}
    cells = {tuple(c) for c in np.argwhere(mask)}
    for i, j in cells:  # each cell's sides counter-clockwise; a side shared by two cells is inside
        for a, b, neighbour in (
            ((i, j), (i + 1, j), (i, j - 1)),
            ((i + 1, j), (i + 1, j + 1), (i + 1, j)),
            ((i + 1, j + 1), (i, j + 1), (i, j + 1)),
            ((i, j + 1), (i, j), (i - 1, j)),
        ):
            if neighbour not in cells:
                if a in edges:
                    return None
                edges[a] = b
    start = next(iter(edges))
    loop, v = [start], edges[start]
    while v != start:
        loop.append(v)
        v = edges[v]
    if len(loop) != len(edges):
        return None
    # keep the corners only
    k = len(loop)
    return [
        loop[m]
        for m in range(k)
        if (loop[m][0] - loop[m - 1][0]) * (loop[(m + 1) % k][1] - loop[m][1])
        != (loop[m][1] - loop[m - 1][1]) * (loop[(m + 1) % k][0] - loop[m][0])
    ]


def _finished_outline(corners: np.ndarray, rng: np.random.Generator, length: float, rounded: float) -> np.ndarray:
    """A closed outline through ``corners`` from a random one of them, of total ``length``; with
    probability ``rounded`` about half its corners filleted."""
    corners = np.roll(corners, -int(rng.integers(len(corners))), axis=0)
    outline = normalize_shape(np.concatenate([corners, corners[:1]]), length)[:-1]
    if rng.uniform() < rounded:
        outline = _randomly_filleted(outline, rng)
    return normalize_shape(np.concatenate([outline, outline[:1]]), length)


def _randomly_filleted(corners: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """About half the corners filleted, radii log-uniform in [0.02, 0.2]."""
    k = len(corners)
    radii = np.where(rng.uniform(size=k) < 0.5, np.exp(rng.uniform(np.log(0.02), np.log(0.2), k)), 0.0)
    return _filleted(corners, radii)


def _filleted(corners: np.ndarray, radii: np.ndarray, arc_points: int = 12) -> np.ndarray:
    """A closed polygon's corners (without the repeated first) with corner i replaced by a circular
    arc of radius ``radii[i]`` tangent to both sides (0: kept sharp; shrunk where a side is short)."""
    out = []
    k = len(corners)
    for i, (p, r) in enumerate(zip(corners, radii, strict=True)):
        a, b = corners[i - 1], corners[(i + 1) % k]
        la, lb = np.linalg.norm(a - p), np.linalg.norm(b - p)
        ua, ub = (a - p) / la, (b - p) / lb
        half = 0.5 * math.acos(float(np.clip(ua @ ub, -1.0, 1.0)))
        if r == 0.0 or half > math.radians(89):
            out.append(p[None])
            continue
        t = min(r / math.tan(half), 0.45 * la, 0.45 * lb)  # tangent points stay on the sides
        r = t * math.tan(half)
        bisector = (ua + ub) / np.linalg.norm(ua + ub)
        centre = p + bisector * (r / math.sin(half))
        start, end = p + t * ua - centre, p + t * ub - centre
        a0 = math.atan2(start[1], start[0])
        sweep = (math.atan2(end[1], end[0]) - a0 + math.pi) % (2 * math.pi) - math.pi
        s = a0 + sweep * np.linspace(0.0, 1.0, arc_points)
        out.append(centre + r * np.stack([np.cos(s), np.sin(s)], axis=1))
    return np.concatenate(out)

"""Fast and exact test whether a 2-D polyline is simple (has no self-intersection).

The random extruder paths are drawn by elliptical slice sampling whose likelihood is "the closed
curve does not cross itself"; a path costs thousands of such tests on 1,000 vertices, so the test is the
bottleneck of data generation. It is compiled with numba and, on smooth curves, runs in
O(n + c log c) for c monotone chains (the scheme of GEOS's MonotoneChain noder):

1. consecutive duplicate vertices are dropped (zero-length segments do not count);
2. the polyline is cut into monotone chains (dx and dy keep their signs); a chain cannot cross
   itself, and consecutive chains can only conflict by folding back at their joint;
3. each chain is checked against the few chains before it as soon as it has been read, which
   finds the local curls that make most of the sampler's proposals non-simple early;
4. the other chains whose bounding boxes overlap are found by a sweep in x; pairs of chains are
   searched by bisection, the box of a piece of a monotone chain being the box of its ends.

Predicates are exact. Orientation signs come from Shewchuk's floating-point filter, which is
right whenever it answers; the rare triples it cannot decide are reported back to Python and
decided with rational arithmetic (``fractions.Fraction``), so touching, collinear overlap and
near-misses are all classified exactly. The only assumption is that products of coordinate
differences do not underflow (differences larger than ~1e-150).

Semantics (the same as shapely/GEOS ``is_simple``): a polyline is simple iff no two segments meet
except consecutive segments at their shared vertex (and, for a closed polyline, the last and the
first segment at the first vertex). Touching, collinear overlap and folding back all count as
self-intersection. An open polyline whose first and last points coincide is a closed loop.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

try:
    import numba
except ModuleNotFoundError:  # an optional engine: the extruder extra
    raise ModuleNotFoundError("extruder-path needs numba: pip install 'amorsyn[extruder]'") from None

# Shewchuk's bound for orient2d: a computed |det| above this times (|left| + |right|) has the
# true sign (J. R. Shewchuk, "Adaptive precision floating-point arithmetic", 1997).
_EPS = np.finfo(np.float64).eps / 2
_CCW_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
UNDECIDED = 2  # orientation or pair test the float filter cannot settle

_DISJOINT = 0
_TOUCHING = 1

_STATUS_SIMPLE = 0  # no contact found (there may be undecided pairs)
_STATUS_CROSSING = 1  # a certain self-intersection was found
_STATUS_DEGENERATE = 2  # a loop of < 3 distinct vertices, or a zero-length segment

_LOCAL_CHAINS = 3  # chains checked against their predecessors while the polyline is read

__all__ = ["is_simple", "loop_is_simple_strict"]


@numba.njit(cache=True, inline="always")
def _orientation(ax, ay, bx, by, cx, cy):
    """Sign of the signed area of triangle (a, b, c): +1 ccw, -1 cw, 0 collinear, or UNDECIDED."""
    left = (ax - cx) * (by - cy)
    right = (ay - cy) * (bx - cx)
    if left > 0.0:
        if right <= 0.0:
            return 1
        magnitude = left + right
    elif left < 0.0:
        if right >= 0.0:
            return -1
        magnitude = -left - right
    else:
        # left is exactly zero (a difference is zero), so the sign is that of -right.
        return 1 if right < 0.0 else (-1 if right > 0.0 else 0)
    det = left - right
    if abs(det) >= _CCW_ERRBOUND * magnitude and det != 0.0:
        return 1 if det > 0.0 else -1
    return UNDECIDED


@numba.njit(cache=True, inline="always")
def _within_box(px, py, qx, qy, rx, ry):
    """Whether r lies in the closed bounding box of p and q (r is known to be on line pq)."""
    return min(px, qx) <= rx <= max(px, qx) and min(py, qy) <= ry <= max(py, qy)


@numba.njit(cache=True)
def _segments_touch(ax, ay, bx, by, cx, cy, dx, dy):
    """Whether closed segments ab and cd share a point: _TOUCHING, _DISJOINT or UNDECIDED."""
    if max(ax, bx) < min(cx, dx) or max(cx, dx) < min(ax, bx) or max(ay, by) < min(cy, dy) or max(cy, dy) < min(ay, by):
        return _DISJOINT
    o1 = _orientation(ax, ay, bx, by, cx, cy)
    o2 = _orientation(ax, ay, bx, by, dx, dy)
    if o1 != UNDECIDED and o2 != UNDECIDED and o1 * o2 > 0:
        return _DISJOINT  # c and d strictly on one side of line ab
    o3 = _orientation(cx, cy, dx, dy, ax, ay)
    o4 = _orientation(cx, cy, dx, dy, bx, by)
    if o3 != UNDECIDED and o4 != UNDECIDED and o3 * o4 > 0:
        return _DISJOINT
    if o1 == UNDECIDED or o2 == UNDECIDED or o3 == UNDECIDED or o4 == UNDECIDED:
        return UNDECIDED
    if o1 * o2 < 0 and o3 * o4 < 0:
        return _TOUCHING  # proper crossing
    if (
        (o1 == 0 and _within_box(ax, ay, bx, by, cx, cy))
        or (o2 == 0 and _within_box(ax, ay, bx, by, dx, dy))
        or (o3 == 0 and _within_box(cx, cy, dx, dy, ax, ay))
        or (o4 == 0 and _within_box(cx, cy, dx, dy, bx, by))
    ):
        return _TOUCHING
    return _DISJOINT


@numba.njit(cache=True, inline="always")
def _same_side_on_line(ax, ay, bx, by, cx, cy):
    """For collinear a, b, c with a != b != c: whether a and c lie on the same side of b."""
    if ax != bx:
        return (ax > bx) == (cx > bx)
    return (ay > by) == (cy > by)


@numba.njit(cache=True)
def _folds_back(ax, ay, bx, by, cx, cy):
    """Whether consecutive segments ab, bc overlap beyond b: _TOUCHING, _DISJOINT or UNDECIDED."""
    o = _orientation(ax, ay, bx, by, cx, cy)
    if o == UNDECIDED:
        return UNDECIDED
    if o == 0 and _same_side_on_line(ax, ay, bx, by, cx, cy):
        return _TOUCHING
    return _DISJOINT


@numba.njit(cache=True)
def _distinct_vertices(x, y, closed):
    """Drop consecutive duplicates; for a loop, append a copy of vertex 0 as the last vertex.

    Returns:
        ``(vx, vy, closed)`` with segment s joining vertex s to vertex s + 1; ``closed`` becomes
        True for an open polyline that ends where it starts.
    """
    n = x.shape[0]
    vx = np.empty(n + 1)
    vy = np.empty(n + 1)
    count = 0
    for i in range(n):
        if count == 0 or x[i] != vx[count - 1] or y[i] != vy[count - 1]:
            vx[count] = x[i]
            vy[count] = y[i]
            count += 1
    if count >= 2 and vx[count - 1] == vx[0] and vy[count - 1] == vy[0]:
        closed = True  # the closing copy is already there
    elif closed and count >= 2:
        vx[count] = vx[0]
        vy[count] = vy[0]
        count += 1
    return vx[:count], vy[:count], closed


@numba.njit(cache=True, inline="always")
def _sign(value):
    return int(value > 0.0) - int(value < 0.0)


@numba.njit(cache=True, inline="always")
def _advance_alike(vx, vy, chain_start, c, d):
    """Whether monotone chains c and d move the same nonzero way in x, or in y.

    Consecutive chains for which this holds lie on opposite sides of their joint in that
    coordinate, so they meet only at the joint.
    """
    c0, c1, d0, d1 = chain_start[c], chain_start[c + 1], chain_start[d], chain_start[d + 1]
    sign_x = _sign(vx[c1] - vx[c0])
    sign_y = _sign(vy[c1] - vy[c0])
    return (sign_x != 0 and sign_x == _sign(vx[d1] - vx[d0])) or (sign_y != 0 and sign_y == _sign(vy[d1] - vy[d0]))


@numba.njit(cache=True, inline="always")
def _record(undecided, n_undecided, i, j):
    """Store undecided segment pair (i, j) if there is room; return the new count."""
    if n_undecided < undecided.shape[0]:
        undecided[n_undecided, 0] = i
        undecided[n_undecided, 1] = j
    return n_undecided + 1


@numba.njit(cache=True)
def _chain_pair_crosses(vx, vy, a0, a1, b0, b1, closed, stack, undecided, n_undecided):
    """Search two monotone chains (vertex ranges a0..a1 and b0..b1) for a contact.

    A monotone sub-chain's bounding box is the box of its two end vertices, so halving the longer
    chain until the boxes separate or single segments remain costs O(log length) per near pass.

    Returns:
        ``(crossing, n_undecided)``.
    """
    last = vx.shape[0] - 2
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = a0, a1, b0, b1
    depth = 1
    while depth > 0:
        depth -= 1
        p0, p1, q0, q1 = stack[depth, 0], stack[depth, 1], stack[depth, 2], stack[depth, 3]
        if (
            max(vx[p0], vx[p1]) < min(vx[q0], vx[q1])
            or max(vx[q0], vx[q1]) < min(vx[p0], vx[p1])
            or max(vy[p0], vy[p1]) < min(vy[q0], vy[q1])
            or max(vy[q0], vy[q1]) < min(vy[p0], vy[p1])
        ):
            continue
        if p1 - p0 == 1 and q1 - q0 == 1:
            i, j = min(p0, q0), max(p0, q0)
            if j == i + 1 or (closed and i == 0 and j == last):
                continue  # consecutive segments: only folding back, tested at the joints
            verdict = _segments_touch(vx[p0], vy[p0], vx[p1], vy[p1], vx[q0], vy[q0], vx[q1], vy[q1])
            if verdict == _TOUCHING:
                return True, n_undecided
            if verdict == UNDECIDED:
                n_undecided = _record(undecided, n_undecided, i, j)
            continue
        if p1 - p0 >= q1 - q0:
            mid = (p0 + p1) // 2
            stack[depth, 0], stack[depth, 1], stack[depth, 2], stack[depth, 3] = p0, mid, q0, q1
            stack[depth + 1, 0], stack[depth + 1, 1] = mid, p1
            stack[depth + 1, 2], stack[depth + 1, 3] = q0, q1
        else:
            mid = (q0 + q1) // 2
            stack[depth, 0], stack[depth, 1], stack[depth, 2], stack[depth, 3] = p0, p1, q0, mid
            stack[depth + 1, 0], stack[depth + 1, 1] = p0, p1
            stack[depth + 1, 2], stack[depth + 1, 3] = mid, q1
        depth += 2
    return False, n_undecided


@numba.njit(cache=True, inline="always")
def _direction(vx, vy, s):
    """Direction class of segment s, 3 sign(dy) + sign(dx); 0 iff the segment has zero length."""
    return 3 * _sign(vy[s + 1] - vy[s]) + _sign(vx[s + 1] - vx[s])


@numba.njit(cache=True)
def _scan(vx, vy, closed, undecided):
    """Search a polyline for a self-intersection with monotone chains.

    The polyline is cut into maximal chains along which the signs of dx and dy stay constant.
    Such a chain is monotone in both coordinates, hence simple, and the box of any piece of it is
    the box of the piece's end vertices. Consecutive segments of different chains meet at a joint
    where the only possible conflict is folding back. Each chain is checked against the
    ``_LOCAL_CHAINS`` chains before it as soon as it has been read, which finds the small curls
    that make most sampler proposals non-simple after reading a tenth of the polyline (median);
    then the remaining pairs of chains with overlapping boxes are found by a sweep in x. Pairs of
    chains are searched by :func:`_chain_pair_crosses`.

    Args:
        vx, vy: vertices ``(k,)``; segment s joins vertex s to s + 1 (a loop's last vertex repeats
            the first). A zero-length segment makes the polyline ``_STATUS_DEGENERATE``: remove
            repeats first (:func:`_distinct_vertices`).
        closed: whether the last segment closes a loop (it then meets segment 0 at vertex 0).
        undecided: ``(capacity, 2)`` int64 buffer receiving segment pairs the float filter could
            not decide.

    Returns:
        ``(status, n_undecided)``; ``n_undecided`` may exceed the buffer capacity (the extra pairs
        are counted, not stored). Stops at the first certain intersection.
    """
    n_seg = vx.shape[0] - 1
    if closed and n_seg < 3:
        return _STATUS_DEGENERATE, 0
    if n_seg < 1:
        return _STATUS_SIMPLE, 0
    n_undecided = 0

    chain_start = np.empty(n_seg + 1, np.int64)  # chain c spans vertices [c] .. [c + 1]
    box_x0 = np.empty(n_seg)
    box_x1 = np.empty(n_seg)
    box_y0 = np.empty(n_seg)
    box_y1 = np.empty(n_seg)
    stack = np.empty((2 * 64 + 2, 4), np.int64)  # bisection depth <= 2 log2(n) + 2
    chain_start[0] = 0
    n_chains = 0
    direction = _direction(vx, vy, 0)
    if direction == 0:
        return _STATUS_DEGENERATE, 0
    for s in range(1, n_seg + 1):
        if s < n_seg:
            following = _direction(vx, vy, s)
            if following == direction:
                continue
            if following == 0:
                return _STATUS_DEGENERATE, n_undecided
            verdict = _folds_back(vx[s - 1], vy[s - 1], vx[s], vy[s], vx[s + 1], vy[s + 1])
            if verdict == _TOUCHING:
                return _STATUS_CROSSING, n_undecided
            if verdict == UNDECIDED:
                n_undecided = _record(undecided, n_undecided, s - 1, s)
            direction = following
        # Chain c is complete (it ends at vertex s): check it against its predecessors.
        c = n_chains
        p = chain_start[c]
        chain_start[c + 1] = s
        n_chains += 1
        box_x0[c], box_x1[c] = min(vx[p], vx[s]), max(vx[p], vx[s])
        box_y0[c], box_y1[c] = min(vy[p], vy[s]), max(vy[p], vy[s])
        for d in range(max(0, c - _LOCAL_CHAINS), c):
            if box_x1[d] < box_x0[c] or box_x1[c] < box_x0[d] or box_y1[d] < box_y0[c] or box_y1[c] < box_y0[d]:
                continue
            if d == c - 1 and _advance_alike(vx, vy, chain_start, c, d):
                continue  # separated by their joint
            crossing, n_undecided = _chain_pair_crosses(
                vx,
                vy,
                chain_start[d],
                chain_start[d + 1],
                p,
                s,
                closed,
                stack,
                undecided,
                n_undecided,
            )
            if crossing:
                return _STATUS_CROSSING, n_undecided
    if closed:
        verdict = _folds_back(vx[n_seg - 1], vy[n_seg - 1], vx[0], vy[0], vx[1], vy[1])
        if verdict == _TOUCHING:
            return _STATUS_CROSSING, n_undecided
        if verdict == UNDECIDED:
            n_undecided = _record(undecided, n_undecided, 0, n_seg - 1)

    order = np.argsort(box_x0[:n_chains], kind="mergesort")
    for rank in range(n_chains):
        c = order[rank]
        for later in range(rank + 1, n_chains):
            d = order[later]
            if box_x0[d] > box_x1[c]:
                break
            if abs(c - d) <= _LOCAL_CHAINS:
                continue  # tested above
            if box_y1[d] < box_y0[c] or box_y1[c] < box_y0[d]:
                continue
            wrapped = closed and min(c, d) == 0 and max(c, d) == n_chains - 1
            if wrapped and _advance_alike(vx, vy, chain_start, c, d):
                continue  # separated by their joint, vertex 0
            crossing, n_undecided = _chain_pair_crosses(
                vx,
                vy,
                chain_start[c],
                chain_start[c + 1],
                chain_start[d],
                chain_start[d + 1],
                closed,
                stack,
                undecided,
                n_undecided,
            )
            if crossing:
                return _STATUS_CROSSING, n_undecided
    return _STATUS_SIMPLE, n_undecided


@numba.njit(cache=True)
def loop_is_simple_strict(x, y):
    """Fast compiled test of a loop given with its closing vertex, for the sampler.

    Args:
        x, y: ``(n + 1,)`` float64 with ``x[n] == x[0]`` and ``y[n] == y[0]``.

    Returns:
        True only if the loop is certainly simple; a repeated consecutive vertex or a contact the
        float filter cannot decide counts as not simple.
    """
    status, n_undecided = _scan(x, y, True, np.empty((0, 2), np.int64))
    return status == _STATUS_SIMPLE and n_undecided == 0


def _exact_orientation(a, b, c) -> int:
    det = (Fraction(a[0]) - Fraction(c[0])) * (Fraction(b[1]) - Fraction(c[1])) - (Fraction(a[1]) - Fraction(c[1])) * (
        Fraction(b[0]) - Fraction(c[0])
    )
    return (det > 0) - (det < 0)


def _exact_segments_touch(a, b, c, d) -> bool:
    o1, o2 = _exact_orientation(a, b, c), _exact_orientation(a, b, d)
    o3, o4 = _exact_orientation(c, d, a), _exact_orientation(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return bool(
        (o1 == 0 and _within_box(*a, *b, *c))
        or (o2 == 0 and _within_box(*a, *b, *d))
        or (o3 == 0 and _within_box(*c, *d, *a))
        or (o4 == 0 and _within_box(*c, *d, *b))
    )


def _exact_pair_conflicts(vertices: np.ndarray, closed: bool, i: int, j: int) -> bool:
    """Exact verdict on segments i < j of a :func:`_distinct_vertices` polyline."""
    last = len(vertices) - 2
    if j == i + 1:
        a, b, c = vertices[i], vertices[j], vertices[j + 1]
    elif closed and (i, j) == (0, last):
        a, b, c = vertices[last], vertices[0], vertices[1]
    else:
        return _exact_segments_touch(vertices[i], vertices[i + 1], vertices[j], vertices[j + 1])
    return _exact_orientation(a, b, c) == 0 and bool(_same_side_on_line(*a, *b, *c))


def is_simple(points: np.ndarray, closed: bool = True) -> bool:
    """Whether a polyline has no self-intersection (exact; same semantics as shapely).

    Args:
        points: vertices ``(n, 2)``, any real dtype; finite.
        closed: if True the last vertex joins the first (a loop; a repeated closing vertex is
            allowed). An open polyline whose ends coincide is treated as closed.

    Returns:
        True iff no two segments meet except consecutive ones at their shared vertex. Zero-length
        segments are ignored. A closed polyline with fewer than 3 distinct vertices is not simple.

    Raises:
        ValueError: if ``points`` is not ``(n, 2)`` or holds non-finite values.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("points must be finite")
    if len(points) == 0:
        return not closed
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    vx, vy, closed = _distinct_vertices(x, y, bool(closed))
    capacity = 64
    while True:
        buffer = np.empty((capacity, 2), np.int64)
        status, n_undecided = _scan(vx, vy, closed, buffer)
        if status != _STATUS_SIMPLE:
            return False
        if n_undecided <= capacity:
            break
        capacity = n_undecided  # rare: rescan to collect every undecided pair
    if n_undecided == 0:
        return True
    vertices = np.stack([vx, vy], axis=1)
    return not any(
        _exact_pair_conflicts(vertices, closed, int(min(i, j)), int(max(i, j))) for i, j in buffer[:n_undecided]
    )

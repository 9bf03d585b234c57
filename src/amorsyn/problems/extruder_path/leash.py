"""Taut-fiber leash: the default true simulator U of the extruder-path problem.

The model is kinematic and quasi-static, in plan view (the bed's x-y plane). Nozzle speed,
friction, the third dimension and fiber-fiber contact are not modelled.

**Fiber and nozzle.** The nozzle N(s) follows the commanded extruder path, with s the nozzle's
arc length. The fiber is inextensible and under tension between the last bonded point P and
the nozzle. The taut free span touches down a horizontal distance ``free_length`` = l behind
the nozzle.

**Laying.** The fiber is laid in elements of fixed length d (``element_length``). While
|N - P| < l + d, nothing is laid. At the nozzle position where |N - P| reaches l + d (found
exactly, as the exit point of the nozzle's polyline from that circle), one element bonds:
P <- P + d h.

**Heading.** h is the fiber's tangent at its bonded end. It relaxes toward the chord
c = (N - P) / |N - P| over the bending length lambda_b (``bending_length``), with
dh/ds_f = (c - h) / lambda_b along the fiber's own arc length s_f. Integrated exactly over
one element with c held fixed, this gives

    h <- normalize(exp(-d/lambda_b) h + (1 - exp(-d/lambda_b)) c).

With lambda_b = 0 the heading is the chord, and the fiber is the discrete tractrix (the
pursuit curve of a towed trailer). The first element has no previous heading, so it follows
the chord. If the relaxed heading would not shorten the free span, the element follows the
chord instead (a kink). Without this guard a stiff heading can orbit the nozzle and lay
fiber without end.

**Linear response.** For a small lateral deflection y (fiber y_f, nozzle y_n) along a line,
the model obeys l lambda_b y_f'' + l y_f' + y_f = y_n(x + l). For wavenumber k, the paired
transfer function is

    H(k) = 1 / (1 + i k l - k^2 l lambda_b).

Its modulus is |H| < 1 for every k exactly when lambda_b <= l / 2. Larger lambda_b
resonates, giving amplitude gains above 1 and outward bulges at corners. Up to l / 4 the
system is critically damped, so the fiber never overshoots a corner. Between l / 4 and l / 3
it overshoots by at most about 1 % of l. ``LeashParams`` enforces lambda_b <= l / 3 for margin.

**Start, end and fiber budget.**
- The fiber is anchored at the path's first point, under the nozzle. The authors' simulator
  requires that point to be the origin. This model is translation-equivariant, so any start
  works.
- When the nozzle reaches the path's last point, the remaining free span is pulled straight
  toward that point, one element at a time, while at least d of span remains.
- Laying stops once ``fiber_limit`` of fiber has bonded, i.e. floor(fiber_limit / d)
  elements. The authors used ``simulationLengthLimit = 4.35``. After that the nozzle may move
  on, but no more fiber bonds.

**Pairing (the authors' data contract).** ``lay_fiber`` returns k index-paired rows:
- Row 0 is (path start, path start): the anchor.
- Row j >= 1 is (extruder point j = the nozzle position when element j bonded, fiber point
  j = the far end of element j, where it lands).
- Consecutive fiber points are exactly d apart, and the fiber length is (k - 1) d.

**Fixed-size contract (``simulate_paths``).** Used by the learning pipeline.
- Each input row ``paths[p]`` (n, 2) is the complete commanded path of one print, in order.
- ``u[p, i]`` is the fiber point paired with the design's own point ``paths[p, i]``: the
  fiber's touchdown (bonding) point at the moment the nozzle is at ``paths[p, i]``. This is
  the same relation as ``lay_fiber``, sampled at the design points instead of at the bonding
  events.
- Between bonding events the touchdown point is interpolated linearly in nozzle arc length.
  This approximates a continuously bonding fiber, is exact at the events, and does not depend
  on how d compares with the design's point spacing. So ``u[p, i]`` always lies on the laid
  fiber, and its arc length along the fiber never decreases with i.
- ``u[p, i]`` is the start point while the span is still slack (|N - start| < l). The anchor
  is paired with the moment the span goes taut.
- ``u[p, n-1]`` is the end of the laid fiber, because the final pull bonds while the nozzle
  sits at the last point.
- If the fiber budget runs out before the nozzle reaches ``paths[p, i]``, then ``u[p, i]`` is
  the end of the fiber. ``printed_prefix`` cuts a path to the part the nozzle travels before
  the budget runs out. Designs built from it use up the budget at their last point and have no
  unprinted tail.
- A row whose input has a non-finite value, or on which not even one element can be laid (for
  example a zero-length path), is returned as NaN.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "FIBER_LIMIT",
    "LaidFiber",
    "LeashParams",
    "lay_fiber",
    "lay_fibers",
    "printed_prefix",
    "simulate_paths",
]

FIBER_LIMIT = 4.35
"""Fiber laid per print, in units (authors' ``simulationLengthLimit``; 1 unit ~ 10 cm)."""

# Batches of paths simulated together. This bounds the event arrays (elements x batch x 5
# floats) to tens of MB.
_CHUNK = 1024
# How far a relaxed heading must shorten the free span to be kept. The margin is relative to
# the span and only absorbs rounding error.
_SHORTEN_TOL = 1e-12
# Segments tested per pass of the disc-exit search. The exit is usually within a few
# segments, but tight crests of densely sampled paths can need dozens. Testing several at once
# costs little next to NumPy's per-call overhead.
_WALK_WIDTHS = (4, 16, 64)


@dataclass(frozen=True)
class LeashParams:
    """Parameters of the taut-fiber leash model. All lengths are in the bed's units.

    Attributes:
        free_length: l, the horizontal distance between the touchdown point and the nozzle
            when the free span is taut. Must be >= 0; a value of 0 lays the fiber on the path.
        bending_length: lambda_b, the length over which the fiber heading relaxes toward the
            chord. Must satisfy 0 <= lambda_b <= l / 3 (see the module docstring).
        element_length: d, the length of one laid fiber element (the output resolution).
        fiber_limit: fiber laid per print. Laying stops after floor(fiber_limit / d) elements.
    """

    free_length: float
    bending_length: float = 0.0
    element_length: float = 0.01
    fiber_limit: float = FIBER_LIMIT

    def __post_init__(self) -> None:
        for name in ("free_length", "bending_length", "element_length", "fiber_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"LeashParams.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"LeashParams.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.free_length < 0:
            raise ValueError(f"free_length must be >= 0, got {self.free_length}")
        if self.bending_length < 0:
            raise ValueError(f"bending_length must be >= 0, got {self.bending_length}")
        # The relative slack lets ratio * l with ratio = 1/3 pass despite rounding.
        if self.bending_length > self.free_length / 3 * (1 + 1e-9):
            raise ValueError(
                f"bending_length must be <= free_length / 3 (the leash resonates above "
                f"free_length / 2), got {self.bending_length} with free_length {self.free_length}"
            )
        if self.element_length <= 0:
            raise ValueError(f"element_length must be > 0, got {self.element_length}")
        if self.fiber_limit < self.element_length:
            raise ValueError(f"fiber_limit must be >= element_length, got {self.fiber_limit} < {self.element_length}")

    @property
    def max_elements(self) -> int:
        """Elements laid before the fiber budget runs out."""
        # The epsilon keeps e.g. 4.35 / 0.01 = 434.99999999999994 from losing an element.
        return int(math.floor(self.fiber_limit / self.element_length + 1e-9))

    @property
    def heading_weight(self) -> float:
        """How far the heading turns toward the chord per element: 1 - exp(-d / lambda_b)."""
        if self.bending_length == 0.0:
            return 1.0
        return -math.expm1(-self.element_length / self.bending_length)


@dataclass(frozen=True, eq=False)
class LaidFiber:
    """The laid fiber of one print, index-paired with the nozzle positions.

    Attributes:
        extruder: nozzle position when element j bonded; row 0 is the path start, `(k, 2)`.
        fiber: far end of element j; row 0 is the anchor (the path start), `(k, 2)`.
        extruder_arclength: nozzle arc length along the commanded path at each row, `(k,)`.
        ran_out_of_fiber: laying stopped at ``fiber_limit`` before the whole path was laid.
    """

    extruder: np.ndarray
    fiber: np.ndarray
    extruder_arclength: np.ndarray
    ran_out_of_fiber: bool

    @property
    def fiber_length(self) -> float:
        """Length of the laid fiber: (k - 1) elements of length d."""
        return float(np.hypot(*np.diff(self.fiber, axis=0).T).sum())


@dataclass(frozen=True, eq=False)
class _Events:
    """Bonding events of a batch, element-major. Entries past ``count[p]`` are NaN."""

    extruder: np.ndarray  # (m + 1, b, 2); row 0 is the path start
    arclength: np.ndarray  # (m + 1, b); nozzle arc length at each event
    fiber: np.ndarray  # (m + 1, b, 2); row 0 is the anchor
    count: np.ndarray  # (b,) elements laid
    taut_arclength: np.ndarray  # (b,) nozzle arc length where |N - start| first reaches l
    ran_out: np.ndarray  # (b,) bool
    path_arclength: np.ndarray  # (b, n) arc length of every input point


def lay_fiber(extruder_path: np.ndarray, params: LeashParams) -> LaidFiber:
    """Lay fiber along one commanded extruder path.

    One path per call pays NumPy's per-call overhead on every element. For many paths use
    ``lay_fibers`` or ``simulate_paths``, which share that overhead across a batch of paths.

    Args:
        extruder_path: commanded nozzle path, `(n, 2)`, n >= 2, starting where the fiber is
            anchored (the origin in the authors' convention).
        params: model parameters.

    Returns:
        The laid fiber, index-paired with the nozzle positions (see the module docstring).

    Raises:
        ValueError: if the path is not `(n, 2)` with n >= 2, is not finite, or is too short to
            lay a single element.
    """
    path = np.asarray(extruder_path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2:
        raise ValueError(f"extruder_path must have shape (n >= 2, 2), got {path.shape}")
    if not np.isfinite(path).all():
        raise ValueError("extruder_path has non-finite values")
    (laid,) = lay_fibers(path[None], params)
    if laid.fiber.shape[0] < 2:
        raise ValueError(f"extruder_path is too short to lay one element of length {params.element_length}")
    return laid


def lay_fibers(paths: np.ndarray, params: LeashParams | Sequence[LeashParams]) -> list[LaidFiber]:
    """Lay fiber along a batch of commanded paths with the same number of points.

    Args:
        paths: commanded nozzle paths, `(b, n, 2)`, n >= 2, all finite.
        params: one parameter set for all paths, or one per path (length b).

    Returns:
        One ``LaidFiber`` per path. A path too short for one element gives a single anchor row.

    Raises:
        ValueError: on a bad shape, non-finite values, or a params sequence of the wrong length.
    """
    paths = _check_paths(paths)
    if not np.isfinite(paths).all():
        raise ValueError("paths have non-finite values")
    params_list = _params_per_path(params, paths.shape[0])
    laid = []
    for lo in range(0, paths.shape[0], _CHUNK):
        events = _simulate_chunk(paths[lo : lo + _CHUNK], params_list[lo : lo + _CHUNK])
        for p in range(events.count.shape[0]):
            rows = slice(0, events.count[p] + 1)
            laid.append(
                LaidFiber(
                    extruder=events.extruder[rows, p].copy(),
                    fiber=events.fiber[rows, p].copy(),
                    extruder_arclength=events.arclength[rows, p].copy(),
                    ran_out_of_fiber=bool(events.ran_out[p]),
                )
            )
    return laid


def simulate_paths(paths: np.ndarray, params: LeashParams | Sequence[LeashParams]) -> np.ndarray:
    """The true realization U: extruder paths -> paired fiber points (fixed-size contract).

    Args:
        paths: commanded extruder paths, `(b, n, 2)`, n >= 2. Each row is one complete print.
        params: one parameter set for all paths, or one per path (length b).

    Returns:
        u, `(b, n, 2)`: ``u[p, i]`` is the fiber's touchdown point when the nozzle is at
        ``paths[p, i]`` (interpolated between bonding events in nozzle arc length), and
        ``u[p, -1]`` is the end of the laid fiber. Rows with non-finite input or no laid
        element are NaN. See the module docstring for the full contract.

    Raises:
        ValueError: on a bad shape or a params sequence of the wrong length.
    """
    paths = _check_paths(paths)
    params_list = _params_per_path(params, paths.shape[0])
    u = np.full(paths.shape, np.nan)
    valid = np.flatnonzero(np.isfinite(paths).all(axis=(1, 2)))
    for lo in range(0, valid.size, _CHUNK):
        rows = valid[lo : lo + _CHUNK]
        chunk = paths[rows]
        events = _simulate_chunk(chunk, [params_list[p] for p in rows])
        u[rows] = _touchdown_at_design_points(events)
        u[rows[events.count == 0]] = np.nan  # nothing was laid: no realization
    return u


def printed_prefix(extruder_path: np.ndarray, params: LeashParams) -> np.ndarray:
    """Cut a commanded path to the part the nozzle travels before the fiber budget runs out.

    If the budget lasts the whole path, the path is returned unchanged. Otherwise the result is
    the path's points up to the last bonding event, followed by the nozzle position at that
    event. Printing the result lays the same fiber as printing the whole path (the last
    element up to rounding), and the budget runs out at its last point.

    Args:
        extruder_path: commanded nozzle path, `(n, 2)`.
        params: model parameters (``fiber_limit`` sets the budget).

    Returns:
        The printed part of the path, `(m, 2)`, m >= 2.
    """
    path = np.asarray(extruder_path, dtype=float)
    laid = lay_fiber(path, params)
    if not laid.ran_out_of_fiber:
        return path.copy()
    cut = laid.extruder_arclength[-1]
    before = _cumulative_arclength(path[None])[0] < cut
    return np.concatenate([path[before], laid.extruder[-1:]], axis=0)


# ---- engine -------------------------------------------------------------------------------------


def _check_paths(paths: np.ndarray) -> np.ndarray:
    paths = np.asarray(paths, dtype=float)
    if paths.ndim != 3 or paths.shape[2] != 2 or paths.shape[1] < 2:
        raise ValueError(f"paths must have shape (b, n >= 2, 2), got {paths.shape}")
    return paths


def _params_per_path(params: LeashParams | Sequence[LeashParams], batch: int) -> list[LeashParams]:
    if isinstance(params, LeashParams):
        return [params] * batch
    params_list = list(params)
    if len(params_list) != batch:
        raise ValueError(f"got {len(params_list)} LeashParams for {batch} paths")
    if not all(isinstance(p, LeashParams) for p in params_list):
        raise ValueError("params must be LeashParams or a sequence of LeashParams")
    return params_list


def _cumulative_arclength(paths: np.ndarray) -> np.ndarray:
    """Arc length from the start to each point, `(b, n)`."""
    seg = np.hypot(*np.moveaxis(np.diff(paths, axis=1), -1, 0))  # (b, n - 1)
    return np.concatenate([np.zeros((paths.shape[0], 1)), np.cumsum(seg, axis=1)], axis=1)


class _Nozzle:
    """Nozzle positions of a batch along their polylines: segment index and fraction on it."""

    def __init__(self, paths: np.ndarray, arclength: np.ndarray):
        b = arclength.shape[0]
        self.starts = paths[:, :-1]  # (b, n - 1, 2)
        self.steps = np.diff(paths, axis=1)  # (b, n - 1, 2)
        self.flat_starts = self.starts.reshape(-1, 2)  # (b * (n - 1), 2), row-major
        self.flat_steps = self.steps.reshape(-1, 2)
        self.cum = arclength  # (b, n)
        self.seg = np.zeros(b, dtype=np.intp)
        self.frac = np.zeros(b)

    def restarted(self) -> _Nozzle:
        """A second set of nozzles at the path starts, sharing this one's geometry."""
        other = copy.copy(self)
        other.seg = np.zeros_like(self.seg)
        other.frac = np.zeros_like(self.frac)
        return other

    def position(self, rows: np.ndarray) -> np.ndarray:
        s, f = self.seg[rows], self.frac[rows]
        return self.starts[rows, s] + f[:, None] * self.steps[rows, s]  # (k, 2)

    def arclength(self, rows: np.ndarray) -> np.ndarray:
        s = self.seg[rows]
        return self.cum[rows, s] + self.frac[rows] * (self.cum[rows, s + 1] - self.cum[rows, s])

    def walk_out_of(self, rows: np.ndarray, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Move nozzles forward to where they first leave a disc. They must start inside it.

        Args:
            rows: batch indices to move, `(k,)`.
            centre: disc centres, `(k, 2)`.
            radius: disc radii, `(k,)`.

        Returns:
            Mask `(k,)` of the rows that reached the end of their path without leaving the
            disc. Those rows are left at the path end.
        """
        n_seg = self.steps.shape[1]
        ran_off = np.zeros(rows.size, dtype=bool)
        pending = np.arange(rows.size)  # positions in `rows` still searching
        for width in itertools.chain(_WALK_WIDTHS, itertools.repeat(_WALK_WIDTHS[-1])):
            if not pending.size:
                break
            p = rows[pending]
            segs = self.seg[p, None] + np.arange(width)  # (k, w): the next w segments
            real = segs < n_seg
            flat = p[:, None] * n_seg + np.minimum(segs, n_seg - 1)
            step = self.flat_steps[flat]  # (k, w, 2)
            rel = self.flat_starts[flat] - centre[pending, None]  # (k, w, 2)
            # Solve |rel + tau step|^2 = radius^2. Each segment up to the first exit starts
            # inside the disc, so its exit is the larger root. The quadratic formula is
            # written in its stable form for both signs of beta.
            a = np.einsum("ijk,ijk->ij", step, step)
            beta = np.einsum("ijk,ijk->ij", rel, step)
            gamma = np.einsum("ijk,ijk->ij", rel, rel) - radius[pending, None] ** 2
            disc = beta * beta - a * gamma
            with np.errstate(divide="ignore", invalid="ignore"):
                root = np.sqrt(disc)
                tau = np.where(beta > 0, -gamma / (beta + root), (root - beta) / a)
            exits = real & (a > 0) & (disc >= 0) & (tau <= 1.0)
            hit = exits.any(axis=1)
            first = np.argmax(exits, axis=1)  # first exiting segment of the block

            h, k = p[hit], first[hit]
            later = k > 0  # the exit is on a later segment, which starts at fraction 0
            self.frac[h] = np.maximum(tau[hit, k], np.where(later, 0.0, self.frac[h]))
            self.seg[h] = segs[hit, k]

            moved = p[~hit]
            beyond = self.seg[moved] + width >= n_seg
            self.seg[moved] = np.where(beyond, n_seg - 1, self.seg[moved] + width)
            self.frac[moved] = np.where(beyond, 1.0, 0.0)
            ran_off[pending[~hit][beyond]] = True
            pending = pending[~hit][~beyond]
        return ran_off


def _lay_toward(
    bonded: np.ndarray,
    heading: np.ndarray,
    nozzle: np.ndarray,
    weight: np.ndarray,
    length: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Bond one element from ``bonded`` with a heading relaxed toward the nozzle.

    Args:
        bonded: last bonded points, `(k, 2)`.
        heading: fiber headings at those points, unit or zero (no heading yet), `(k, 2)`.
        nozzle: nozzle positions, `(k, 2)`, at distance l + d from ``bonded``.
        weight: per-element relaxation weights 1 - exp(-d/lambda_b), `(k,)`.
        length: element lengths d, `(k,)`.

    Returns:
        The new bonded points `(k, 2)` and headings `(k, 2)`.
    """
    chord = nozzle - bonded
    span = np.hypot(chord[:, 0], chord[:, 1])
    chord /= span[:, None]
    blend = (1.0 - weight)[:, None] * heading + weight[:, None] * chord
    norm = np.hypot(blend[:, 0], blend[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        relaxed = blend / norm[:, None]
    trial = bonded + length[:, None] * relaxed
    shortens = (norm > 1e-12) & (np.hypot(*(nozzle - trial).T) < span * (1.0 - _SHORTEN_TOL))
    heading = np.where(shortens[:, None], relaxed, chord)
    return bonded + length[:, None] * heading, heading


def _simulate_chunk(paths: np.ndarray, params: list[LeashParams]) -> _Events:
    """Run the leash on a batch of finite paths, `(b, n, 2)`, one params per path."""
    b = paths.shape[0]
    free = np.array([p.free_length for p in params])
    length = np.array([p.element_length for p in params])
    weight = np.array([p.heading_weight for p in params])
    max_elements = np.array([p.max_elements for p in params])
    reach = free + length  # a new element bonds when |N - P| reaches l + d
    everyone = np.arange(b)
    end_point = paths[:, -1]
    arclength = _cumulative_arclength(paths)  # (b, n)
    path_length = arclength[:, -1]
    nozzle = _Nozzle(paths, arclength)
    start = paths[:, 0].copy()

    # Where the span first goes taut (|N - start| = l): the anchor's knot in the fixed-size map.
    taut = np.zeros(b)
    slack = everyone[free > 0]
    if slack.size:
        probe = nozzle.restarted()
        never = probe.walk_out_of(slack, start[slack], free[slack])
        taut[slack] = np.where(never, path_length[slack], probe.arclength(slack))

    bonded = start.copy()
    heading = np.zeros((b, 2))  # zero: the first element follows the chord
    tracking = np.ones(b, dtype=bool)  # the nozzle has not reached the path end yet
    done = np.zeros(b, dtype=bool)
    ran_out = np.zeros(b, dtype=bool)
    count = np.zeros(b, dtype=np.intp)
    extruder_rows, arclength_rows, fiber_rows = [start.copy()], [np.zeros(b)], [start.copy()]

    while not done.all():
        ext = np.full((b, 2), np.nan)
        arc = np.full(b, np.nan)

        rows = everyone[tracking & ~done]
        if rows.size:
            ran_off = nozzle.walk_out_of(rows, bonded[rows], reach[rows])
            tracking[rows[ran_off]] = False
            hit = rows[~ran_off]
            ext[hit] = nozzle.position(hit)
            arc[hit] = nozzle.arclength(hit)
            bonded[hit], heading[hit] = _lay_toward(bonded[hit], heading[hit], ext[hit], weight[hit], length[hit])

        # At the path end the nozzle stops and the rest of the span is pulled straight.
        rows = everyone[~tracking & ~done]
        if rows.size:
            gap = end_point[rows] - bonded[rows]
            dist = np.hypot(gap[:, 0], gap[:, 1])
            finished = dist < length[rows] * (1.0 - 1e-9)
            done[rows[finished]] = True
            pull = rows[~finished]
            bonded[pull] += (length[pull] / dist[~finished])[:, None] * gap[~finished]
            heading[pull] = gap[~finished] / dist[~finished, None]
            ext[pull] = end_point[pull]
            arc[pull] = path_length[pull]

        laid = np.isfinite(arc)  # rows that bonded an element in this pass
        if not laid.any():
            break
        count[laid] += 1
        extruder_rows.append(ext)
        arclength_rows.append(arc)
        fiber_rows.append(np.where(laid[:, None], bonded, np.nan))

        exhausted = everyone[laid & (count >= max_elements)]
        if exhausted.size:
            gap = end_point[exhausted] - bonded[exhausted]
            more_span = np.hypot(gap[:, 0], gap[:, 1]) >= length[exhausted] * (1.0 - 1e-9)
            ran_out[exhausted] = tracking[exhausted] | more_span
            done[exhausted] = True

    return _Events(
        extruder=np.stack(extruder_rows),
        arclength=np.stack(arclength_rows),
        fiber=np.stack(fiber_rows),
        count=count,
        taut_arclength=taut,
        ran_out=ran_out,
        path_arclength=arclength,
    )


def _touchdown_at_design_points(events: _Events) -> np.ndarray:
    """Fiber touchdown point at each input point's nozzle arc length (fixed-size contract).

    Returns:
        Touchdown points `(b, n, 2)`. They are interpolated linearly in nozzle arc length
        between events. Before the span goes taut they are the anchor, and after the last
        event they are the fiber end.
    """
    s = events.path_arclength  # (b, n)
    b, n = s.shape
    m = events.arclength.shape[0]
    row = np.arange(b)
    last = events.count[:, None]  # (b, 1) index of each row's last event
    # Event knots per row; the anchor is paired with the moment the span goes taut.
    knots = events.arclength.T.copy()  # (b, m)
    knots[:, 0] = events.taut_arclength
    # Past its last event a row repeats that knot, so every row is sorted (no NaN).
    knots = np.where(np.arange(m) > last, knots[row, events.count][:, None], knots)

    # Row-wise search in one call: shift each row by more than any arc length.
    shift = (max(knots.max(), s.max()) + 1.0) * row[:, None]
    after = np.searchsorted((knots + shift).ravel(), (s + shift).ravel(), side="right")
    after = after.reshape(b, n) - m * row[:, None]  # first knot beyond s, local index
    lo = np.clip(after - 1, 0, last)  # (b, n); lo == hi before taut and past the end
    hi = np.clip(after, 0, last)

    flat_knots = knots.ravel()
    flat_points = events.fiber.transpose(1, 0, 2).reshape(b * m, 2)
    g_lo, g_hi = lo + m * row[:, None], hi + m * row[:, None]
    k_lo, k_hi = flat_knots[g_lo], flat_knots[g_hi]
    gap = k_hi - k_lo
    frac = np.clip((s - k_lo) / np.where(gap > 0, gap, 1.0), 0.0, 1.0) * (gap > 0)
    p_lo, p_hi = flat_points[g_lo], flat_points[g_hi]
    return p_lo + frac[..., None] * (p_hi - p_lo)

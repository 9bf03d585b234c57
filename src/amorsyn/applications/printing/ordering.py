"""The printing order of a job's paths: short travel between them.

Each path is printed from one end to the other: an open path from either end (its fiber is the
same shape laid the other way), a closed path from any of its vertices round to it again (the
fiber is anchored at the first point wherever that is, and a closed outline has no preferred
start). The order starts at the bed's origin (where the printer homes) and is found by
nearest-neighbour on the path ends, improved by 2-opt (reversing a run of the order flips the
direction of its open paths) until no reversal shortens the travel, with each closed path's start
vertex then re-chosen between its neighbours. Hand-written: the instances are small (tens of
paths), and the choice of entry points is particular to fiber paths, which a general TSP solver
does not model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TWO_OPT_MAX_PATHS", "Leg", "order_paths", "oriented", "travel_length"]

_MAX_PASSES = 50

TWO_OPT_MAX_PATHS = 150
"""Larger jobs keep the nearest-neighbour order: 2-opt's cost grows as the paths cubed."""


@dataclass(frozen=True)
class Leg:
    """One path of the order: ``index`` into the input, printed ``reversed`` (open) or from ``start`` (closed)."""

    index: int
    reversed: bool = False
    start: int = 0


def oriented(points: np.ndarray, closed: bool, leg: Leg) -> np.ndarray:
    """The points of a path as ``leg`` prints them."""
    if closed:
        ring = points[:-1]
        ring = np.roll(ring, -leg.start, axis=0)
        return np.concatenate([ring, ring[:1]])
    return points[::-1] if leg.reversed else points


def travel_length(ends: list[tuple[np.ndarray, np.ndarray]], home: np.ndarray) -> float:
    """Total travel from ``home`` through ``(entry, exit)`` points in order."""
    position, total = home, 0.0
    for entry, exit_ in ends:
        total += float(np.hypot(*(entry - position)))
        position = exit_
    return total


def order_paths(
    paths: list[np.ndarray], closed: list[bool], home: tuple[float, float] = (0.0, 0.0), *, improve: bool = True
) -> list[Leg]:
    """The legs of a short tour through ``paths`` (each ``(k, 2)``), from ``home``.

    ``improve=False``: the nearest-neighbour tour alone, without the 2-opt passes (also the case
    for more than ``TWO_OPT_MAX_PATHS`` paths). Each step is vectorised over the paths; a 2-opt
    move's change of travel is computed from its four ends.
    """
    home_xy = np.asarray(home, dtype=np.float64)
    n = len(paths)
    rings = [p[:-1] if c else p[[0, -1]] for p, c in zip(paths, closed, strict=True)]

    def ends(leg: Leg) -> tuple[np.ndarray, np.ndarray]:
        if closed[leg.index]:
            v = rings[leg.index][leg.start]
            return v, v
        a, b = paths[leg.index][0], paths[leg.index][-1]
        return (b, a) if leg.reversed else (a, b)

    # nearest neighbour: the closest entry point (any vertex of a closed path, either end of an open one)
    vertices = np.concatenate(rings)
    owner = np.concatenate([np.full(len(r), i) for i, r in enumerate(rings)])
    slot = np.concatenate([np.arange(len(r)) for r in rings])
    alive = np.ones(len(vertices), dtype=bool)
    order: list[Leg] = []
    position = home_xy
    for _ in range(n):
        d = np.where(alive, np.hypot(*(vertices - position).T), np.inf)
        v = int(np.argmin(d))
        i, k = int(owner[v]), int(slot[v])
        leg = Leg(i, start=k) if closed[i] else Leg(i, reversed=k == 1)
        order.append(leg)
        alive[owner == i] = False
        position = ends(leg)[1]

    def flip(leg: Leg) -> Leg:
        return leg if closed[leg.index] else Leg(leg.index, reversed=not leg.reversed)

    for _ in range(_MAX_PASSES if improve and n <= TWO_OPT_MAX_PATHS else 0):
        improved = _two_opt(order, ends, flip, home_xy)
        # closed paths: the start vertex closest to the way from the previous exit to the next entry
        for at, leg in enumerate(order):
            if not closed[leg.index]:
                continue
            before = ends(order[at - 1])[1] if at else home_xy
            ring = rings[leg.index]
            d = np.hypot(*(ring - before).T)
            if at + 1 < n:
                d = d + np.hypot(*(ring - ends(order[at + 1])[0]).T)
            best = int(np.argmin(d))
            if d[best] < d[leg.start] - 1e-9:
                order[at], improved = Leg(leg.index, start=best), True
        if not improved:
            break
    return order


def _two_opt(order: list[Leg], ends, flip, home: np.ndarray) -> bool:
    """Reverse runs of ``order`` in place while one shortens the travel; whether any did.

    Reversing positions i..j (flipping each open path) changes only the two travels at the run's
    ends: from the previous exit to the run's new entry (the old exit of j) and from the new exit
    (the old entry of i) to the next entry; the travels inside the run are the same, reversed.
    """
    n = len(order)
    improved = False
    for _ in range(n * n):
        entry = np.array([ends(leg)[0] for leg in order])
        exit_ = np.array([ends(leg)[1] for leg in order])
        before = np.concatenate([home[None], exit_[:-1]])  # where the nozzle comes from, per position
        after = np.concatenate([entry[1:], np.full((1, 2), np.nan)])  # where it goes next (none at the end)
        best = (-1e-9, -1, -1)
        for i in range(n):
            j = np.arange(i, n)
            old = np.hypot(*(before[i] - entry[i])) + np.nan_to_num(np.hypot(*(exit_[j] - after[j]).T))
            new = np.hypot(*(before[i] - exit_[j]).T) + np.nan_to_num(np.hypot(*(entry[i] - after[j]).T))
            k = int(np.argmin(new - old))
            if new[k] - old[k] < best[0]:
                best = (float(new[k] - old[k]), i, i + k)
        _, i, j = best
        if i < 0:
            break
        order[i : j + 1] = [flip(leg) for leg in reversed(order[i : j + 1])]
        improved = True
    return improved

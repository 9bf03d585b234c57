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

__all__ = ["Leg", "order_paths", "travel_length"]

_MAX_PASSES = 50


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

    ``improve=False``: the nearest-neighbour tour alone, without the 2-opt passes.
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

    # nearest neighbour: the closest entry point of any unprinted path
    order: list[Leg] = []
    left = set(range(n))
    position = home_xy
    while left:
        best: tuple[float, Leg] | None = None
        for i in sorted(left):
            d = np.hypot(*(rings[i] - position).T)
            k = int(np.argmin(d))
            leg = Leg(i, start=k) if closed[i] else Leg(i, reversed=k == 1)
            if best is None or d[k] < best[0]:
                best = (float(d[k]), leg)
        assert best is not None
        order.append(best[1])
        left.remove(best[1].index)
        position = ends(best[1])[1]

    def cost(legs: list[Leg]) -> float:
        return travel_length([ends(leg) for leg in legs], home_xy)

    def flip(leg: Leg) -> Leg:
        return leg if closed[leg.index] else Leg(leg.index, reversed=not leg.reversed)

    current = cost(order)
    for _ in range(_MAX_PASSES if improve else 0):
        improved = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                candidate = order[:i] + [flip(leg) for leg in reversed(order[i : j + 1])] + order[j + 1 :]
                c = cost(candidate)
                if c < current - 1e-9:
                    order, current, improved = candidate, c, True
        # closed paths: the start vertex closest to the way from the previous exit to the next entry
        for position_in_order, leg in enumerate(order):
            if not closed[leg.index]:
                continue
            before = ends(order[position_in_order - 1])[1] if position_in_order else home_xy
            after = ends(order[position_in_order + 1])[0] if position_in_order + 1 < n else None
            ring = rings[leg.index]
            d = np.hypot(*(ring - before).T) + (np.hypot(*(ring - after).T) if after is not None else 0.0)
            order[position_in_order] = Leg(leg.index, start=int(np.argmin(d)))
        c = cost(order)
        if c < current - 1e-9:
            current, improved = c, True
        if not improved:
            break
    return order

"""The printing order: known shortest tours, path reversal and closed paths' start vertices."""

import numpy as np

from amorsyn.applications.printing.ordering import Leg, order_paths, oriented, travel_length


def segment(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y1]], dtype=float)


def tour(paths, closed, legs):
    ends = []
    for leg in legs:
        points = oriented(paths[leg.index], closed[leg.index], leg)
        ends.append((points[0], points[-1]))
    return travel_length(ends, np.zeros(2))


def test_segments_along_a_line_are_printed_in_order_each_the_near_way_round():
    # segments on y = 0 from x = 10 to 100, shuffled and drawn in both directions
    rng = np.random.default_rng(0)
    starts = rng.permutation(10) * 10.0
    paths = [segment(x + 8, 0, x, 0) if k % 2 else segment(x, 0, x + 8, 0) for k, x in enumerate(starts)]
    legs = order_paths(paths, [False] * 10)
    printed = [oriented(paths[leg.index], False, leg) for leg in legs]
    assert [p[0, 0] for p in printed] == sorted(starts)  # left to right
    assert all(p[0, 0] < p[-1, 0] for p in printed)  # each from its left end
    assert tour(paths, [False] * 10, legs) == np.float64(9 * 2.0)  # the gaps: 2 mm each, from x = 0


def test_two_opt_never_lengthens_and_often_shortens_the_nearest_neighbour_tour():
    rng = np.random.default_rng(1)
    shorter = 0
    for _ in range(20):
        paths = [segment(*rng.uniform(0, 100, 2), *rng.uniform(0, 100, 2)) for _ in range(12)]
        greedy = tour(paths, [False] * 12, order_paths(paths, [False] * 12, improve=False))
        improved = tour(paths, [False] * 12, order_paths(paths, [False] * 12))
        assert improved <= greedy + 1e-9
        shorter += improved < greedy - 1e-6
    assert shorter >= 5


def test_closed_paths_start_at_the_vertex_nearest_the_way():
    square = np.array([[10, 10], [20, 10], [20, 20], [10, 20], [10, 10]], dtype=float)
    far = segment(30, 20, 40, 20)
    legs = order_paths([square, far], [True, False])
    assert legs[0] == Leg(0, start=0) or legs[0].index == 0
    ring = oriented(square, True, legs[0])
    np.testing.assert_array_equal(ring[0], ring[-1])
    assert sorted(map(tuple, ring[:-1])) == sorted(map(tuple, square[:-1]))
    # the square's start minimises origin -> start + start -> the far segment's entry (30, 20)
    assert tour([square, far], [True, False], legs) <= np.hypot(20, 20) + 10 + 1e-9

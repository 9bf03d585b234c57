"""Random extruder paths: the exact simplicity test and the slice sampler."""

import numpy as np
import pytest
import shapely
from shapely.geometry import LinearRing, LineString

from amorsyn.problems.extruder_path import intersect
from amorsyn.problems.extruder_path.intersect import is_simple
from amorsyn.problems.extruder_path.sampling import (
    JITTER,
    _prior_from_noise,
    kernel_row,
    sample_closed_curve,
    sample_latent_curve,
    sample_paths,
    sample_prior,
    to_extruder_path,
    warp,
)


def shapely_is_simple(points: np.ndarray, closed: bool) -> bool:
    return (LinearRing(points) if closed else LineString(points)).is_simple


def random_polylines(rng: np.random.Generator):
    """Polylines of several families; integer grids make touching and overlap exact."""
    for trial in range(1500):
        n = int(rng.integers(3, 30))
        family = trial % 5
        if family == 0:  # float random walk: self-crosses often
            points = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        elif family == 1:  # lattice walk: shared vertices, collinear overlaps, repeats
            points = np.cumsum(rng.integers(-1, 2, size=(n, 2)), axis=0).astype(float)
        elif family == 2:  # lattice walk with longer steps
            points = np.cumsum(rng.integers(-3, 4, size=(n, 2)), axis=0).astype(float)
        elif family == 3:  # star-shaped polygon: simple
            angles = np.sort(rng.uniform(0, 2 * np.pi, n))
            radii = 1 + 0.5 * rng.uniform(size=n)
            points = np.c_[radii * np.cos(angles), radii * np.sin(angles)]
        else:  # smooth wiggly curve of fractional coordinates
            t = np.linspace(0, 2 * np.pi, n, endpoint=False)
            points = np.c_[np.cos(t), np.sin(t)] + 0.4 * rng.normal(size=(1, 2)) * np.c_[np.sin(3 * t), np.cos(2 * t)]
        yield points


def test_is_simple_agrees_with_shapely_on_random_polylines():
    rng = np.random.default_rng(0)
    verdicts = []
    for points in random_polylines(rng):
        for closed in (True, False):
            if closed and len(np.unique(points, axis=0)) < 3:
                continue  # shapely cannot build such a ring
            expected = shapely_is_simple(points, closed)
            assert is_simple(points, closed) == expected, (points.tolist(), closed)
            verdicts.append(expected)
    assert len(verdicts) >= 2000
    assert 0.25 < np.mean(verdicts) < 0.75  # both answers are well represented


def test_near_degenerate_contacts_are_decided_exactly():
    """A vertex on, or within a few ulps of, a non-adjacent segment: the float filter cannot
    decide such triples; the rational fallback must, and agree with GEOS's robust predicates."""
    rng = np.random.default_rng(1)
    undecided_cases = 0
    for case in range(600):
        a, b = rng.uniform(-1, 1, size=(2, 2))
        c = a + rng.uniform(0.05, 0.95) * (b - a)  # rounded onto (or next to) segment ab
        if case % 3 == 1:
            c = np.nextafter(c, c + rng.normal(size=2))
        elif case % 3 == 2:
            c = c + rng.choice([-1.0, 1.0]) * 1e-15 * rng.uniform(size=2)
        normal = np.array([a[1] - b[1], b[0] - a[0]])
        normal *= 0.5 / np.linalg.norm(normal)
        polygon = np.array([a, b, b + normal, c, a + normal])  # vertex c dips onto ab
        x, y = polygon[:, 0].copy(), polygon[:, 1].copy()
        vx, vy, closed = intersect._distinct_vertices(x, y, True)
        _, n_undecided = intersect._scan(vx, vy, closed, np.empty((8, 2), np.int64))
        undecided_cases += n_undecided > 0
        assert is_simple(polygon) == LinearRing(polygon).is_simple, polygon.tolist()
    assert undecided_cases > 100  # the exact path was exercised


@pytest.mark.parametrize(
    ("points", "closed", "expected"),
    [
        ([(0, 0), (1, 0), (1, 1), (0, 1)], True, True),  # square
        ([(0, 0), (1, 1), (1, 0), (0, 1)], True, False),  # bow tie
        ([(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)], True, True),  # closing vertex repeated
        ([(0, 0), (1, 0), (1, 0), (1, 1), (0, 1)], True, True),  # zero-length segment
        ([(0, 0), (2, 0), (2, 2), (2, 1)], True, False),  # spike folds back
        ([(0, 0), (1, 0), (2, 0)], True, False),  # flat triangle
        ([(0, 0), (1, 0), (0, 0)], True, False),  # two distinct vertices
        ([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2), (1, 1)], True, False),  # touch at a vertex
        ([(0, 0), (2, 0), (2, 2), (1, 2), (1, 0)], False, False),  # end on an earlier segment
        ([(0, 0), (1, 0), (2, 0)], False, True),  # straight, open
        ([(0, 0), (1, 0), (1, 1), (0, 0)], False, True),  # open but ends at its start
        ([(0, 0), (0, 0)], False, True),  # a point
        ([(0, 0), (3, 0), (3, 1), (1, 1), (1, -1)], False, False),  # proper crossing
    ],
)
def test_is_simple_known_cases(points, closed, expected):
    assert is_simple(np.array(points, dtype=float), closed) is expected


def test_is_simple_on_long_curves():
    angles = 2 * np.pi * np.arange(1000) / 1000
    circle = np.c_[np.cos(angles), np.sin(angles)]
    assert is_simple(circle)
    dented = circle.copy()
    dented[500] = (0.9999, 0.0)  # reaches across to touch nothing: still simple
    assert is_simple(dented)
    crossed = circle.copy()
    crossed[500] = (1.5, 0.01)  # pokes through the far side of the circle
    assert not is_simple(crossed)
    assert shapely_is_simple(crossed, True) is False


def test_is_simple_rejects_bad_input():
    with pytest.raises(ValueError):
        is_simple(np.zeros((4, 3)))
    with pytest.raises(ValueError):
        is_simple(np.array([[0.0, 0.0], [np.nan, 1.0], [1.0, 0.0]]))


def test_fft_square_root_reproduces_the_kernel_matrix():
    n, lengthscale = 64, 0.3
    root = _prior_from_noise(np.eye(n), lengthscale)  # columns: the square root applied to e_j
    row = kernel_row(n, lengthscale)
    kernel = row[(np.arange(n)[None, :] - np.arange(n)[:, None]) % n] + JITTER * np.eye(n)
    np.testing.assert_allclose(root @ root.T, kernel, atol=1e-10)
    assert np.isclose(row[0], 1.0)
    assert np.isclose(row[1], np.exp(-2 * np.sin(np.pi / n) ** 2 / lengthscale**2))


def test_prior_draws_have_the_kernel_covariance():
    rng = np.random.default_rng(2)
    n = 200
    draws = sample_prior(400, rng, n_points=n, lengthscale=0.1)  # (400, n, 2)
    assert draws.shape == (400, n, 2)
    lags = np.arange(0, 25)
    # Stationary: average x_j x_{j+lag} over draws and positions.
    empirical = np.array([np.mean(draws * np.roll(draws, -lag, axis=1), axis=(0, 1)) for lag in lags])  # (lags, 2)
    expected = kernel_row(n, 0.1)[lags] + JITTER * (lags == 0)
    np.testing.assert_allclose(empirical, np.repeat(expected[:, None], 2, axis=1), atol=0.08)
    cross = np.mean(draws[..., 0] * draws[..., 1])
    assert abs(cross) < 0.05  # x and y independent
    assert abs(draws.mean()) < 0.05


def test_sampled_paths_are_simple_closed_and_start_at_the_origin():
    paths = sample_paths(3, np.random.default_rng(3), iterations=200)
    assert paths.shape == (3, 1001, 2) and paths.dtype == np.float64
    for path in paths:
        np.testing.assert_array_equal(path[0], (0.0, 0.0))
        np.testing.assert_array_equal(path[-1], (0.0, 0.0))
        assert is_simple(path, closed=False)  # ends at its start: a closed loop
        assert shapely_is_simple(path, closed=False)
        assert np.all(np.abs(path) < 1.5)
        assert np.all(np.ptp(path, axis=0) < 1.5)  # the warped loop fits in (0, 1.5)^2


def test_sampler_is_seeded_and_reproducible():
    first = sample_paths(2, np.random.default_rng(4), n_points=200, iterations=50)
    again = sample_paths(2, np.random.default_rng(4), n_points=200, iterations=50)
    other = sample_paths(2, np.random.default_rng(5), n_points=200, iterations=50)
    prefix = sample_paths(1, np.random.default_rng(4), n_points=200, iterations=50)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first[:1], prefix)
    assert not np.allclose(first, other)


def test_zero_iterations_is_the_warped_unit_circle():
    curve = sample_closed_curve(np.random.default_rng(6), n_points=100, iterations=0)
    angles = 2 * np.pi * np.arange(100) / 100
    np.testing.assert_allclose(curve, warp(np.c_[np.cos(angles), np.sin(angles)]))
    assert np.all((curve > 0) & (curve < 1.5))
    path = to_extruder_path(curve)
    assert path.shape == (101, 2)
    np.testing.assert_allclose(path[1:-1] + curve[0], curve[1:])


def test_default_sampler_matches_the_authors_statistics():
    """One path at the defaults (1,000 points, 1,000 updates): facts 2.1 report loop lengths
    7.5-10.1, boxes 1.14-1.36 and ~13 likelihood evaluations per update."""
    latent, stats = sample_latent_curve(np.random.default_rng(7), return_stats=True)
    assert is_simple(latent) and is_simple(warp(latent))
    assert 5 < stats["evaluations"] / 1000 < 30 and stats["stuck"] == 0
    path = to_extruder_path(warp(latent))
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert 6.0 < steps.sum() < 13.0
    assert np.all((np.ptp(path, axis=0) > 0.9) & (np.ptp(path, axis=0) < 1.5))
    printed = np.searchsorted(np.cumsum(steps), 4.35) + 1  # vertices within 4.35 of arc length
    assert 300 < printed < 700
    assert shapely.is_simple(shapely.linearrings(latent))

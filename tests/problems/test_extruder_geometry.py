"""Differentiable path geometry: arc length, resampling, windows, Chamfer, regularizers."""

import math

import numpy as np
import pytest
import torch

from amorsyn.problems.extruder_path.geometry import (
    arc_length_distance,
    arc_lengths,
    batched_chamfer_distance,
    chamfer_distance,
    direct_optimization_regularizer,
    directional_chamfer,
    resample_at_spacing,
    resample_by_arc_length,
    segment_lengths,
    sliding_windows,
    smoothness,
)

DOUBLE = torch.float64


def straight_line(n: int, spacing: float, direction=(0.6, 0.8), start=(0.2, -0.1)) -> torch.Tensor:
    """``(1, n, 2)`` uniformly sampled line: point i = start + i * spacing * direction."""
    i = torch.arange(n, dtype=DOUBLE)[:, None]
    step = spacing * torch.tensor(direction, dtype=DOUBLE)
    return (torch.tensor(start, dtype=DOUBLE) + i * step)[None]


def wiggly_paths(b: int, n: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 4, n, dtype=DOUBLE)
    base = torch.stack([t, 0.3 * torch.sin(2 * t)], dim=-1)
    return base + 0.02 * torch.randn(b, n, 2, generator=generator, dtype=DOUBLE)


def reference_window(path: np.ndarray, i: int, m: int, step: float) -> np.ndarray:
    """Per-point loop of the authors' builder: walk segment by segment to each clamped length."""
    lengths = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    window = []
    for k in range(-m, m + 1):
        target = min(max(cumulative[i] + k * step, 0.0), cumulative[-1])
        segment = 0
        while segment < len(lengths) - 1 and cumulative[segment + 1] < target:
            segment += 1
        fraction = (target - cumulative[segment]) / lengths[segment]
        point = path[segment] + fraction * (path[segment + 1] - path[segment])
        window.append(point - path[i])
    return np.array(window)


def test_arc_lengths_of_a_known_polyline():
    path = torch.tensor([[[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 6.0]]], dtype=DOUBLE)
    expected = torch.tensor([[0.0, 5.0, 5.0, 7.0]], dtype=DOUBLE)
    torch.testing.assert_close(arc_lengths(path), expected)
    assert segment_lengths(path).shape == (1, 3)


def test_resampling_reproduces_a_straight_line_and_clamps_the_ends():
    line = straight_line(11, 0.1)
    s = torch.tensor([-0.5, 0.0, 0.05, 0.37, 0.999, 1.0, 2.0], dtype=DOUBLE)
    points = resample_by_arc_length(line, s)
    clamped = s.clamp(0, 1.0)[:, None]
    direction = torch.tensor([0.6, 0.8], dtype=DOUBLE)
    expected = torch.tensor([0.2, -0.1], dtype=DOUBLE) + clamped * direction
    torch.testing.assert_close(points[0], expected, rtol=0, atol=1e-14)
    assert torch.equal(points[0, 0], line[0, 0]) and torch.equal(points[0, -1], line[0, -1])


def test_resampling_accepts_per_path_queries():
    paths = torch.cat([straight_line(5, 1.0), straight_line(5, 2.0)])
    s = torch.tensor([[1.0, 2.5], [1.0, 2.5]], dtype=DOUBLE)
    points = resample_by_arc_length(paths, s)
    assert points.shape == (2, 2, 2)
    torch.testing.assert_close(points[0], points[1])  # same arc length along the same direction
    with pytest.raises(ValueError):
        resample_by_arc_length(paths, torch.zeros(3, 2, dtype=DOUBLE))


def test_resampling_handles_zero_length_segments():
    path = torch.tensor(
        [[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0], [1.0, 2.0]]],
        dtype=DOUBLE,
        requires_grad=True,
    )
    s = torch.tensor([0.0, 0.5, 1.0, 2.0, 3.0, 9.0], dtype=DOUBLE)
    points = resample_by_arc_length(path, s)
    expected = torch.tensor([[0, 0], [0.5, 0], [1, 0], [1, 1], [1, 2], [1, 2]], dtype=DOUBLE)
    torch.testing.assert_close(points[0], expected)
    points.sum().backward()
    assert torch.isfinite(path.grad).all()


def test_resampling_passes_gradcheck_with_repeated_points():
    path = torch.tensor(
        [[[0.0, 0.0], [0.3, 0.1], [0.3, 0.1], [0.7, 0.5], [1.0, 0.4], [1.0, 0.4]]],
        dtype=DOUBLE,
        requires_grad=True,
    )
    s = torch.tensor([[0.05, 0.2, 0.45, 0.8, 1.1, 5.0]], dtype=DOUBLE, requires_grad=True)
    assert torch.autograd.gradcheck(resample_by_arc_length, (path, s))


def test_resample_at_spacing_counts_like_the_authors():
    line = straight_line(30, 0.15)  # length 4.35
    points = resample_at_spacing(line[0], 0.03)
    assert points.shape == (146, 2)  # arc lengths 0, 0.03, ..., 4.35 (within the 1e-5 tolerance)
    spacing = segment_lengths(points[None])[0]
    torch.testing.assert_close(spacing, torch.full((145,), 0.03, dtype=DOUBLE))
    assert resample_at_spacing(straight_line(30, 0.149)[0], 0.03).shape == (145, 2)


def test_sliding_windows_of_a_straight_line_are_exact_offsets_clamped_at_the_ends():
    n, m, step, spacing = 20, 5, 0.03, 0.03
    line = straight_line(n, spacing)
    windows = sliding_windows(line, m=m, step=step)
    assert windows.shape == (1, n, 2 * m + 1, 2)
    direction = torch.tensor([0.6, 0.8], dtype=DOUBLE)
    total = (n - 1) * spacing
    for i in range(n):
        s = (i * spacing + torch.arange(-m, m + 1, dtype=DOUBLE) * step).clamp(0, total)
        expected = (s - i * spacing)[:, None] * direction
        torch.testing.assert_close(windows[0, i], expected, rtol=0, atol=1e-14)
    assert torch.equal(windows[0, :, m], torch.zeros(n, 2, dtype=DOUBLE))  # centres are exact
    zeros = torch.zeros(m, 2, dtype=DOUBLE)
    torch.testing.assert_close(windows[0, 0, :m], zeros)  # clamped at the start
    torch.testing.assert_close(windows[0, -1, m + 1 :], zeros)  # clamped at the end


def test_sliding_windows_match_a_per_point_loop_on_irregular_paths():
    paths = wiggly_paths(2, 40, seed=0)
    windows = sliding_windows(paths, m=8, step=0.07)
    for b in range(2):
        for i in range(40):
            expected = reference_window(paths[b].numpy(), i, 8, 0.07)
            np.testing.assert_allclose(windows[b, i].numpy(), expected, atol=1e-12)


def test_sliding_windows_with_uniform_chords_equal_index_windows():
    """The encoder dataset builds windows by clamped indices on a path resampled at s0."""
    n, m, step, radius = 120, 30, 0.03, 0.7
    angles = 2 * torch.arange(n, dtype=DOUBLE) * math.asin(step / (2 * radius))  # chords of s0
    path = radius * torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)
    windows = sliding_windows(path[None], m=m, step=step)[0]
    index = (torch.arange(n)[:, None] + torch.arange(-m, m + 1)[None]).clamp(0, n - 1)
    torch.testing.assert_close(windows, path[index] - path[:, None], rtol=0, atol=1e-12)


def test_sliding_windows_pass_gradcheck_with_repeated_points():
    path = wiggly_paths(1, 8, seed=2)
    path[0, 3] = path[0, 2]
    path.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: sliding_windows(p, m=3, step=0.37), (path,))


def test_chamfer_distance_known_values():
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[0.0, 1.0]])
    # a -> b: distances 1 and sqrt 2; b -> a: distance 1.
    assert directional_chamfer(a, b) == pytest.approx((1 + math.sqrt(2)) / 2)
    assert chamfer_distance(a, b) == pytest.approx(0.5 * ((1 + math.sqrt(2)) / 2 + 1))
    assert chamfer_distance(a, b) == pytest.approx(chamfer_distance(b, a))
    assert chamfer_distance(a, a) == 0.0
    with pytest.raises(ValueError):
        chamfer_distance(a, np.zeros((0, 2)))


def test_batched_chamfer_matches_the_numpy_one_and_respects_masks():
    rng = np.random.default_rng(0)
    a = torch.tensor(rng.normal(size=(3, 7, 2)), dtype=DOUBLE)
    b = torch.tensor(rng.normal(size=(3, 5, 2)), dtype=DOUBLE)
    expected = [chamfer_distance(a[k].numpy(), b[k].numpy()) for k in range(3)]
    torch.testing.assert_close(batched_chamfer_distance(a, b), torch.tensor(expected, dtype=DOUBLE))
    a_mask = torch.ones(3, 7, dtype=torch.bool)
    a_mask[:, 4:] = False
    padded = a.clone()
    padded[:, 4:] = 100.0  # padding far away must not matter
    masked = batched_chamfer_distance(padded, b, a_mask=a_mask)
    expected = [chamfer_distance(a[k, :4].numpy(), b[k].numpy()) for k in range(3)]
    torch.testing.assert_close(masked, torch.tensor(expected, dtype=DOUBLE))
    same = a.clone().requires_grad_(True)
    distance = batched_chamfer_distance(same, a)
    distance.sum().backward()
    assert torch.equal(distance, torch.zeros(3, dtype=DOUBLE)) and torch.isfinite(same.grad).all()


def test_smoothness_is_zero_on_a_uniform_straight_line():
    assert smoothness(straight_line(50, 0.03)).item() == pytest.approx(0.0, abs=1e-25)


def test_smoothness_of_a_circle_is_s0_to_the_fourth_times_eq7():
    """Points on a circle of radius r: every term of Eq. (7) is 1 / r^2."""
    radius, n, step = 0.8, 100, 0.03
    angles = torch.linspace(0, 1.5 * math.pi, n, dtype=DOUBLE)
    arc = (radius * torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1))[None]
    expected = step**4 * (n - 2) / radius**2
    assert smoothness(arc, step).item() == pytest.approx(expected, rel=1e-12)


def test_smoothness_merges_repeated_points():
    arc = wiggly_paths(1, 30, seed=3)
    repeated = torch.cat([arc[:, :10], arc[:, 9:10], arc[:, 9:10] + 1e-7, arc[:, 10:]], dim=1)
    repeated.requires_grad_(True)
    value = smoothness(repeated)
    # The duplicate run {9, 9, 9 + 1e-7} collapses to (about) point 9.
    assert value.item() == pytest.approx(smoothness(arc).item(), rel=1e-4)
    value.backward()
    assert torch.isfinite(repeated.grad).all()
    batch = torch.cat([arc, arc + 1.0])
    torch.testing.assert_close(smoothness(batch), smoothness(arc).repeat(2))


def test_direct_optimization_regularizer_known_values():
    straight = direct_optimization_regularizer(straight_line(10, 0.1))
    assert straight.item() == pytest.approx(0, abs=1e-28)
    theta = torch.tensor([[[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]], dtype=DOUBLE)
    # bend at the middle point: |(1, 1) - (1, 0)|^2 = 1; segments both sqrt(2).
    assert direct_optimization_regularizer(theta).item() == pytest.approx(1 / 2.0)  # sqrt(2 + 2)
    paper = direct_optimization_regularizer(theta, "paper")
    assert paper.item() == pytest.approx(1 / (2 * math.sqrt(2)))  # over length 2 sqrt(2)
    with pytest.raises(ValueError):
        direct_optimization_regularizer(theta, "other")


def test_arc_length_distance_known_values():
    g = wiggly_paths(1, 25, seed=4)
    assert arc_length_distance(g, g).item() == pytest.approx(0.0, abs=1e-24)
    shift = torch.tensor([0.3, -0.4], dtype=DOUBLE)
    assert arc_length_distance(g, g + shift).item() == pytest.approx(0.25)
    # Extra vertices on the segments do not change f, so d_do stays 0.
    midpoints = 0.5 * (g[:, 1:] + g[:, :-1])
    denser = torch.stack([g[:, :-1], midpoints], dim=2).reshape(1, -1, 2)
    denser = torch.cat([denser, g[:, -1:]], dim=1)
    assert arc_length_distance(g, denser).item() == pytest.approx(0.0, abs=1e-20)


def test_arc_length_distance_matches_quadrature():
    g = wiggly_paths(2, 13, seed=5)
    u = wiggly_paths(2, 29, seed=6) * torch.tensor([1.1, 0.8], dtype=DOUBLE)
    x = torch.linspace(0, 1, 200001, dtype=DOUBLE)
    f_g = resample_by_arc_length(g, x[None] * arc_lengths(g)[:, -1:])
    f_u = resample_by_arc_length(u, x[None] * arc_lengths(u)[:, -1:])
    integrand = ((f_g - f_u) ** 2).sum(-1)
    quadrature = torch.trapezoid(integrand, x, dim=1)
    torch.testing.assert_close(arc_length_distance(g, u), quadrature, rtol=1e-8, atol=0)


def test_arc_length_distance_passes_gradcheck():
    g = wiggly_paths(1, 6, seed=7).requires_grad_(True)
    u = (wiggly_paths(1, 5, seed=8) + 0.1).requires_grad_(True)
    assert torch.autograd.gradcheck(arc_length_distance, (g, u))


def test_regularizers_pass_gradcheck():
    theta = wiggly_paths(2, 9, seed=9).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: smoothness(t, 0.3), (theta,))
    assert torch.autograd.gradcheck(direct_optimization_regularizer, (theta,))
    assert torch.autograd.gradcheck(lambda t: direct_optimization_regularizer(t, "paper"), (theta,))

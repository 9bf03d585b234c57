"""The extruder-path learning problem: designs, pairing, costs, metrics, networks, shapes, the quick preset."""

import math

import numpy as np
import pytest
import torch

from amorsyn.errors import ProblemError
from amorsyn.fit.optimize import direct_optimize
from amorsyn.problem.protocols import refinement_problem
from amorsyn.problems.extruder_path import geometry
from amorsyn.problems.extruder_path.intersect import is_simple
from amorsyn.problems.extruder_path.problem import (
    ExtruderPath,
    fiber_points,
    uniform_resample,
)
from amorsyn.problems.extruder_path.shapes import SHAPES, shape
from amorsyn.store.checkpoints import load_model, save_model
from amorsyn.testing import check_problem, sample_dataset


@pytest.fixture(scope="module")
def problem():
    return ExtruderPath()


def straight(length=6.0, k=601, direction=(1.0, 0.0)):
    d = np.asarray(direction) / np.linalg.norm(direction)
    return np.linspace(0.0, length, k)[:, None] * d


def test_contract_with_small_settings():
    check_problem(ExtruderPath(n_points=32, iterations=20))


def test_options_round_trip_and_bad_options_are_rejected():
    p = ExtruderPath(0.3, n_points=50, material="kevlar", iterations=10, objective="do", spacing="nozzle")
    assert ExtruderPath(**p.config()).config() == p.config()
    assert p.design_shape == p.goal_shape == p.realization_shape == (50, 2)
    assert p.params.free_length == pytest.approx(0.12)
    for bad in (
        {"simulator": "abacus"},
        {"objective": "x"},
        {"material": "unobtainium"},
        {"n_points": 2},
        {"spacing": "x"},
    ):
        with pytest.raises(ProblemError):
            ExtruderPath(**bad)


def test_straight_path_designs_sit_one_free_span_ahead_of_the_fiber(problem):
    """On a straight line the leash bonds fiber arc length s when the nozzle is at s + l: design point i
    is where the nozzle is when the target's point i bonds, so u = g and the cost vanishes."""
    params = problem.params
    theta = problem.designs_from_paths(straight()[None])
    s = np.linspace(0.0, params.fiber_limit, problem.n_points)
    np.testing.assert_allclose(theta[0, 0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(theta[0, 1:, 0], s[1:] + params.free_length, atol=2e-3)
    np.testing.assert_allclose(theta[0, :, 1], 0.0, atol=1e-12)
    u = problem.simulate(theta)
    g = problem.goal(theta, u, np.random.default_rng(0))
    np.testing.assert_allclose(g[0, :, 0], s, atol=1e-6)
    np.testing.assert_allclose(u, g, atol=2e-3)
    cost = problem.cost(torch.as_tensor(theta), torch.as_tensor(u), torch.as_tensor(g))
    assert cost.item() < problem.n_points * 4e-6


def test_simulation_is_translation_equivariant_and_sampled_designs_start_at_the_origin():
    p = ExtruderPath(n_points=40, iterations=30)
    theta = p.sample(2, np.random.default_rng(3))
    np.testing.assert_allclose(theta[:, 0], 0.0, atol=1e-12)
    u = p.simulate(theta)
    np.testing.assert_allclose(p.simulate(theta + [2.0, -1.0]), u + [2.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(u[:, 0], theta[:, 0], atol=1e-12)  # the anchor is the first design point


def test_goal_is_the_fiber_resampled_uniformly_by_arc_length(problem):
    theta = problem.sample(1, np.random.default_rng(1))
    u = problem.simulate(theta)
    g = problem.goal(theta, u, np.random.default_rng(0))
    steps = np.hypot(*np.diff(g[0], axis=0).T)
    length = np.hypot(*np.diff(u[0], axis=0).T).sum()
    assert steps.max() <= length / (len(steps)) + 1e-9  # chords of equal arcs of the fiber polyline
    assert np.mean(np.abs(steps / (length / len(steps)) - 1) < 0.01) > 0.9  # shorter only across kinks
    np.testing.assert_allclose(g[0, [0, -1]], u[0, [0, -1]], atol=1e-9)


def test_cost_terms_known_values(problem):
    n = problem.n_points
    g = torch.as_tensor(uniform_resample(straight(2.0)[None], n))
    u = g + torch.tensor([0.0, 0.1], dtype=g.dtype)
    assert problem.goal_cost(g, u, g).item() == pytest.approx(n * 0.01)
    assert problem.regularizer(g).item() == pytest.approx(0.0, abs=1e-12)
    arc = torch.linspace(0, math.pi, n, dtype=torch.float64)
    circle = torch.stack([torch.cos(arc), torch.sin(arc)], 1)[None]
    torch.testing.assert_close(problem.regularizer(circle), geometry.smoothness(circle))
    # cost = goal cost + lambda R with lambda = 1.5
    torch.testing.assert_close(problem.cost(circle, circle, circle), 1.5 * geometry.smoothness(circle))
    do = problem.direct_optimization_problem(6e-4)
    assert do.objective == "do" and do.reg_weight == 6e-4
    assert do.goal_cost(g, u, g).item() == pytest.approx(0.01, rel=1e-9)  # d_do of a constant shift
    torch.testing.assert_close(do.regularizer(circle), geometry.direct_optimization_regularizer(circle, "code"))


def test_metrics_known_values(problem):
    n = problem.n_points
    g = uniform_resample(straight(2.0)[None], n)
    m = problem.metrics(g, g + [0.0, 0.05], g)
    assert m["pointwise_error"] == pytest.approx(0.05)
    assert 0.05 <= m["chamfer"] < 0.0502
    assert m["fiber_length_ratio"] == pytest.approx(1.0)
    same = problem.metrics(g, g, g)
    spacing = 2.0 / (n - 1)
    assert same["chamfer"] < spacing / 4  # the point-set floor: fiber points every 0.01 vs targets
    fiber = fiber_points(g)[0]
    assert len(fiber) == 201 and np.allclose(fiber[-1], g[0, -1])


def test_windows_rebuilt_on_the_predicted_path_carry_gradients_to_the_encoder_only():
    p = ExtruderPath(n_points=40, iterations=20)
    data = sample_dataset(p, 6)
    surrogate, encoder = p.make_surrogate(data), p.make_encoder(data)
    for q in surrogate.parameters():
        q.requires_grad_(False)
    goals = torch.as_tensor(data.g, dtype=torch.float32)
    designs = encoder(goals)
    loss = p.cost(designs, surrogate(designs), goals).mean()
    loss.backward()
    grads = [q.grad for q in encoder.parameters()]
    assert all(gr is not None and torch.isfinite(gr).all() for gr in grads)
    assert sum(float(gr.abs().sum()) for gr in grads) > 0
    assert all(q.grad is None for q in surrogate.parameters())
    # and the surrogate's input gradient depends on the whole window, not only the centre point
    x = torch.as_tensor(data.theta[:1], dtype=torch.float32).requires_grad_(True)
    (gx,) = torch.autograd.grad(surrogate(x)[0, 20].sum(), x)
    assert (gx[0].abs().sum(1) > 0).sum() > 3


def test_networks_are_normalized_from_data_and_round_trip_through_checkpoints(tmp_path):
    p = ExtruderPath(n_points=40, iterations=20)
    data = sample_dataset(p, 6)
    encoder = p.make_encoder(data)
    assert encoder.out.std.min() > 1e-3 and float(encoder.inp.std.max()) > 0.1
    sizes = [m.out_features for m in encoder.mlp if isinstance(m, torch.nn.Linear)]
    assert sizes == [500, 200, 100, 50, 25, 2] and encoder.mlp[0].in_features == 122
    save_model(tmp_path / "enc", encoder, problem=p, role="encoder", train_config={})
    loaded, loaded_problem, _ = load_model(tmp_path / "enc")
    goals = torch.as_tensor(data.g, dtype=torch.float32)
    with torch.no_grad():
        torch.testing.assert_close(loaded(goals), encoder(goals))
    assert loaded_problem.config() == p.config()


def test_refine_after_amortize_minimizes_the_unpaired_chamfer_metric(problem):
    refinement = refinement_problem(problem)
    assert refinement.objective == "chamfer" and refinement.reg_weight == problem.reg_weight
    assert refinement_problem(refinement) is refinement
    assert refinement_problem(problem.direct_optimization_problem()).reg_weight == ExtruderPath.default_reg_weight
    g = torch.as_tensor(uniform_resample(shape("star")[None], problem.n_points))
    u = g + torch.tensor([0.01, 0.005], dtype=g.dtype)  # a smooth fiber, off the target
    theta = g.clone()
    reordered = u[:, torch.randperm(u.shape[1], generator=torch.Generator().manual_seed(1))]
    # the metric does not pair points; the training cost does
    torch.testing.assert_close(refinement.goal_cost(theta, reordered, g), refinement.goal_cost(theta, u, g))
    assert problem.goal_cost(theta, reordered, g) > 10 * problem.goal_cost(theta, u, g)
    expected = problem.chamfers(u.numpy(), g.numpy())["chamfer"]
    # close to the metric, which measures to densely resampled fibers (point-to-curve, slightly less)
    assert expected[0] < float(refinement.goal_cost(theta, u, g)) < 1.2 * expected[0]


def test_direct_optimization_with_l_do_lowers_its_objective():
    p = ExtruderPath(n_points=40, iterations=20)
    data = sample_dataset(p, 6)
    surrogate = p.make_surrogate(data)
    do = p.direct_optimization_problem()
    g = data.g[:1]
    result = direct_optimize(do, surrogate, g, maxiter=15)
    with torch.no_grad():
        s64 = surrogate.double()
        before = do.cost(torch.as_tensor(g), s64(torch.as_tensor(g)), torch.as_tensor(g)).item()
    assert result.cost[0] < before
    np.testing.assert_array_equal(p.initial_design(torch.as_tensor(g)).numpy(), g)


@pytest.mark.parametrize("name", list(SHAPES))
def test_shapes_start_at_the_origin_are_closed_simple_and_4_35_long(name):
    points = shape(name)
    assert np.allclose(points[0], 0.0) and np.allclose(points[-1], points[0], atol=1e-12)
    assert np.hypot(*np.diff(points, axis=0).T).sum() == pytest.approx(4.35)
    assert is_simple(points, closed=True)


def test_deployment_goals_are_seeded_closed_simple_polygons_unlike_the_open_data_goals(problem):
    from amorsyn.problems.extruder_path.shapes import random_polygons

    goals = problem.deployment_goals(20, np.random.default_rng(3))
    assert goals.shape == (20, problem.n_points, 2)
    assert np.array_equal(goals, problem.deployment_goals(20, np.random.default_rng(3)))
    assert np.allclose(goals[:, 0], 0.0) and np.allclose(goals[:, -1], 0.0, atol=1e-9)  # closed, from the origin
    polygons = random_polygons(20, np.random.default_rng(3), rounded=0.5)
    assert all(is_simple(p, closed=True) for p in polygons)  # corners at increasing angles: no crossing
    assert 3 <= sum(len(p) > 14 for p in polygons) <= 17  # filleted ones carry arcs (12 points a corner)
    assert all(np.hypot(*np.diff(p, axis=0).T).sum() == pytest.approx(4.35) for p in polygons)
    d = np.diff(goals, axis=1)
    turns = np.abs((np.diff(np.arctan2(d[..., 1], d[..., 0]), axis=1) + np.pi) % (2 * np.pi) - np.pi)
    assert (turns.max(axis=1) > math.radians(30)).all()  # corners, not a smooth loop
    # the data's goals are fibers laid along random nozzle loops; more than half end away from their start
    laid = uniform_resample(problem.simulate(problem.sample(20, np.random.default_rng(0))), problem.n_points)
    assert np.median(np.linalg.norm(laid[:, -1] - laid[:, 0], axis=1)) > 0.1


def test_rectilinear_deployment_goals_have_right_angle_corners_slots_and_no_crossing(problem):
    from amorsyn.problems.extruder_path.shapes import random_rectilinear

    outlines = random_rectilinear(40, np.random.default_rng(5), rounded=0.0)
    assert all(is_simple(p, closed=True) for p in outlines)
    assert all(np.hypot(*np.diff(p, axis=0).T).sum() == pytest.approx(4.35) for p in outlines)
    assert all(np.allclose(p[0], 0.0) and np.allclose(p[-1], p[0], atol=1e-12) for p in outlines)
    concave = 0
    for p in outlines:
        d = np.diff(np.concatenate([p, p[1:2]]), axis=0)
        cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
        dot = (d[:-1] * d[1:]).sum(1)
        assert np.allclose(dot, 0.0, atol=1e-9)  # every corner a right angle, turned as a whole
        turns = np.sign(cross)
        assert turns.sum() in (4, -4)  # a simple closed rectilinear outline turns once around
        concave += int((turns != np.sign(turns.sum())).any())
    assert concave > 20  # most have notches or slots, unlike the convex and star-like polygons
    goals = problem.deployment_goals(10, np.random.default_rng(5), family="rectilinear")
    assert goals.shape == (10, problem.n_points, 2)
    assert np.array_equal(goals, problem.deployment_goals(10, np.random.default_rng(5), family="rectilinear"))
    assert not np.allclose(goals, problem.deployment_goals(10, np.random.default_rng(5)))
    with pytest.raises(ProblemError, match="unknown deployment family 'letters'"):
        problem.deployment_goals(2, np.random.default_rng(0), family="letters")


def test_a_filleted_unit_square_has_the_length_of_its_straight_parts_and_quarter_circles():
    from amorsyn.problems.extruder_path.shapes import _filleted

    r = 0.1
    outline = _filleted(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]), np.full(4, r))
    closed = np.concatenate([outline, outline[:1]])
    assert np.hypot(*np.diff(closed, axis=0).T).sum() == pytest.approx(4 - 8 * r + 2 * math.pi * r, rel=1e-3)
    # every arc point lies on its corner's fillet circle, e.g. the first corner's centred at (r, r)
    assert np.allclose(np.linalg.norm(outline[:12] - [r, r], axis=1), r)


def test_star_and_h_vertices_follow_the_authors_construction():
    star = shape("star", 1.0)
    radii = np.linalg.norm(star[:-1] - star[:-1].mean(0), axis=1)
    assert radii[1::2].min() / radii[0::2].max() > 2.5  # outer tips, inner corners (ratio 2.618)
    h = shape("H", 1.0)
    width, height = np.ptp(h, axis=0)
    assert width / height == pytest.approx(11.0 / 6.0, rel=1e-3)  # x in [-5.5, 5.5], y in [-3, 3]

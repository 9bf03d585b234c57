"""The soft-robot learning problem: goals, obstacles, cost terms and metrics (paper Eqs. 9-11)."""

import numpy as np
import pytest
import torch
from torch import nn

from amorsyn.data.dataset import Dataset
from amorsyn.problem.protocols import evaluation_goals, from_design_space, to_design_space, training_goals
from amorsyn.problems.soft_robot.mesh import TOP_MIDPOINT, make_mesh
from amorsyn.problems.soft_robot.problem import SoftRobot


@pytest.fixture(scope="module")
def problem():
    return SoftRobot()


def rest(n=1):
    return torch.as_tensor(np.repeat(make_mesh().vertices[None], n, axis=0))


def test_test_obstacles_are_the_papers_seed_0_draws(problem):
    test = Dataset(
        np.ones((1000, 40)), np.repeat(make_mesh().vertices[None], 1000, 0), np.zeros((1000, 4)), np.arange(1000)
    )
    g = evaluation_goals(problem, test)
    np.testing.assert_allclose(g[:3, 2:], [[0.0153, 4.5869], [-0.6460, 3.9087], [-0.2307, 4.4499]], atol=1e-4)
    np.testing.assert_allclose(g[:, :2], np.tile([0.25, 10.0], (1000, 1)))
    r = np.linalg.norm(g[:, 2:] - [0.25, 0.0], axis=1)
    assert r.min() >= 4 and r.max() <= 5


def test_barrier_is_zero_far_away_and_positive_inside_the_margin(problem):
    u = rest()
    far = torch.tensor([[0.25, 10.0, 5.0, 5.0]], dtype=torch.float64)
    assert problem.barrier(u, far).item() == 0
    # obstacle centre 0.95 from the right edge at mid-height: only vertices within 1.0 count
    near = torch.tensor([[0.25, 10.0, 1.45, 5.0]], dtype=torch.float64)
    d = np.linalg.norm(make_mesh().vertices - [1.45, 5.0], axis=1)
    expected = np.mean(np.maximum(1.0 - d, 0) ** 2)
    assert problem.barrier(u, near).item() == pytest.approx(expected) and expected > 0


def test_regularizer_zero_for_linear_profiles_and_no_coupling_across_sides(problem):
    assert problem.regularizer(torch.ones(1, 40)).item() == 0
    ramp = torch.cat([torch.linspace(0.8, 1.2, 20), torch.linspace(1.2, 0.9, 20)])[None]
    assert problem.regularizer(ramp).item() == pytest.approx(0, abs=1e-12)
    kink = torch.ones(1, 40)
    kink[0, 5] = 1.1
    # one bump of 0.1 enters three second differences: 0.1^2 + 2 (0.05)^2, over n - 4 = 36
    assert problem.regularizer(kink).item() == pytest.approx((0.01 + 2 * 0.0025) / 36)


def test_reach_cost_is_half_squared_distance(problem):
    u = rest()
    g = torch.tensor([[0.25 + 0.3, 10.0 - 0.4, 5.0, 5.0]], dtype=torch.float64)
    assert problem.reach_cost(u, g).item() == pytest.approx(0.5 * 0.25)


def test_direct_learning_obstacles_keep_clear_of_the_true_shape(problem):
    n = 200
    u = rest(n).clone()
    u[:, :, 0] += torch.linspace(-2, 2, n)[:, None]  # shapes leaning into the obstacle sector
    g = torch.cat([u[:, TOP_MIDPOINT], torch.zeros(n, 2, dtype=u.dtype)], 1)
    gen = torch.Generator().manual_seed(0)
    goals = training_goals(problem, None, u, g, gen, supervised=True)
    clearance = (u - goals[:, None, 2:]).norm(dim=-1).amin(1)
    assert (clearance >= 1.0).all()
    free = training_goals(problem, None, u, g, torch.Generator().manual_seed(0), supervised=False)
    assert ((u - free[:, None, 2:]).norm(dim=-1).amin(1) < 1.0).any()  # unconstrained draws do hit
    torch.testing.assert_close(goals[:, :2], g[:, :2])


def test_design_space_maps_are_inverse_and_start_at_one(problem):
    theta = torch.tensor([[0.81, 1.0, 1.19] + [1.0] * 37], dtype=torch.float64)
    torch.testing.assert_close(to_design_space(problem, from_design_space(problem, theta)), theta)
    z0 = from_design_space(problem, problem.initial_design(torch.zeros(1, 4, dtype=torch.float64)))
    torch.testing.assert_close(z0, torch.zeros(1, 40, dtype=torch.float64))


def test_metrics_count_vertices_within_the_obstacle_radius(problem):
    u = np.repeat(make_mesh().vertices[None], 2, 0)
    g = np.array([[0.25, 10.0, 1.3, 5.0], [0.35, 10.0, 5.0, 5.0]])  # first: 0.8 from the right edge
    m = problem.metrics(np.ones((2, 40)), u, g)
    assert m["successes"] == 1 and m["n_goals"] == 2
    assert m["mean_distance_success"] == pytest.approx(0.1)


def test_linear_ablation_is_one_affine_layer(problem):
    enc = problem.make_encoder(None, kind="linear")
    assert sum(isinstance(m, nn.Linear) for m in enc.modules()) == 1
    assert sum(isinstance(m, nn.Linear) for m in problem.make_encoder(None).modules()) == 4
    out = enc(torch.randn(5, 4))
    assert out.shape == (5, 40) and (out >= 0.8).all() and (out <= 1.2).all()
    with pytest.raises(ValueError, match="kind"):
        problem.make_encoder(None, kind="transformer")


def test_quick_preset_runs_end_to_end(tmp_path):
    """`amorsyn reproduce soft-robot --preset quick`: every method, the report and its figures."""
    import json
    import math

    from amorsyn.pipeline import Reproduction

    out = tmp_path / "q"
    results = Reproduction("soft-robot", "quick", out, progress=False, log=lambda m: None).run()
    methods = results["methods"]
    for method in (
        "encoder",
        "direct-learning",
        "direct-optimization",
        "direct-optimization-batched",
        "true-optimization",
        "nearest-neighbour",
        "encoder-linear",
    ):
        metrics = methods[method]["metrics"]
        assert metrics["n_goals"] > 0 and math.isfinite(metrics["successes"]), method
    # The exact adjoint-gradient reference reaches its targets; the surrogate methods succeed mostly.
    assert methods["true-optimization"]["metrics"]["mean_distance"] < 1e-3
    assert (
        methods["direct-optimization-batched"]["metrics"]["successes"]
        >= 0.8 * methods["direct-optimization-batched"]["metrics"]["n_goals"]
    )
    assert json.loads((out / "results.json").read_text())["preset"] == "quick"
    text = (out / "results.md").read_text()
    assert "successes (paper)" in text and "amortization gap" in text
    # encoders train with the stronger barrier; everything is judged with the paper's cost
    record = json.loads((out / "runs/seed-0/reg-0.05/encoder/run.json").read_text())
    assert record["problem_config"]["barrier_weight"] == 5.0
    assert "barrier_weight = 5 in their training cost only" in text
    assert (
        json.loads((out / "runs/seed-0/reg-0.05/direct-learning/run.json").read_text())["problem_config"][
            "barrier_weight"
        ]
        == 0.5
    )
    assert all(p.stat().st_size > 10_000 for p in (out / "figures").glob("*.png"))

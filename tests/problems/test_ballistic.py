import math

import numpy as np
import pytest
import torch

from amorsyn.fit.optimize import direct_optimize
from amorsyn.fit.train import TrainConfig, fit_direct, fit_encoder, fit_surrogate, parameters_snapshot
from amorsyn.judge.evaluation import evaluate, network_method, optimization_method
from amorsyn.problems.ballistic import Ballistic
from amorsyn.testing import sample_dataset


@pytest.fixture(scope="module")
def trained():
    p = Ballistic()
    train, val, test = sample_dataset(p, 1500, 0), sample_dataset(p, 200, 1), sample_dataset(p, 200, 2)
    cfg = TrainConfig(epochs=30, batch_size=32, lr=3e-3, lr_decay=0.95)
    surrogate = fit_surrogate(p, train, val, cfg, progress=False).model
    before = parameters_snapshot(surrogate)
    encoder = fit_encoder(p, surrogate, train, val, cfg, progress=False).model
    after = parameters_snapshot(surrogate)
    direct = fit_direct(p, train, val, cfg, progress=False).model
    return p, test, surrogate, encoder, direct, before, after


def test_closed_form_known_values():
    p = Ballistic(speed=10.0, gravity=9.81)
    angles = np.array([[math.pi / 4], [math.pi / 6], [math.pi / 3]])
    d = p.simulate(angles)[:, 0]
    assert d[0] == pytest.approx(100 / 9.81)
    assert d[1] == pytest.approx(d[2])  # complementary angles land together
    low, high = p.analytic_angles(d)
    np.testing.assert_allclose(low[1:], [math.pi / 6] * 2)
    np.testing.assert_allclose(high[1:], [math.pi / 3] * 2)


def test_drag_simulator_converges_to_closed_form_without_drag_and_falls_short_with_it():
    angles = np.array([[0.3], [0.7], [1.2]])
    free = Ballistic().simulate(angles)
    np.testing.assert_allclose(Ballistic(simulator="drag", drag=0.0).simulate(angles), free, rtol=1e-7)
    dragged = Ballistic(simulator="drag", drag=0.05).simulate(angles)
    assert (dragged < free).all()
    # with drag the longest throw is flatter than 45 degrees
    grid = np.linspace(0.3, 1.2, 91)[:, None]
    best = grid[np.argmax(Ballistic(simulator="drag", drag=0.05).simulate(grid)[:, 0]), 0]
    assert best < math.pi / 4


def test_the_closed_form_declares_true_gradients_that_pass_a_finite_difference_check():
    from amorsyn.problem.protocols import TrueGradients, true_realization_model

    p = Ballistic(speed=12.0, gravity=9.81)
    realize = true_realization_model(p)
    assert isinstance(p, TrueGradients) and realize is not None
    theta = np.random.default_rng(0).uniform(0.05, math.pi / 2 - 0.05, size=(64, 1))
    t = torch.tensor(theta, requires_grad=True)
    np.testing.assert_allclose(realize(t).detach().numpy(), p.simulate(theta), rtol=1e-14)
    # autograd against central differences of the NumPy simulator itself, and the derivative's closed form
    (grad,) = torch.autograd.grad(realize(t).sum(), t)
    h = 1e-6
    numeric = (p.simulate(theta + h) - p.simulate(theta - h)) / (2 * h)
    np.testing.assert_allclose(grad.numpy(), numeric, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(grad.numpy(), 2 * 12.0**2 * np.cos(2 * theta) / 9.81, rtol=1e-12)
    assert torch.autograd.gradcheck(realize, (t[:8].detach().clone().requires_grad_(True),))
    # the drag simulator is integrated numerically: it declares no true gradients
    assert true_realization_model(Ballistic(simulator="drag")) is None


def test_true_optimization_lands_every_reachable_goal_within_its_tolerance():
    from amorsyn.judge.evaluation import true_optimization_method

    p = Ballistic()
    goals = np.linspace(0.05, 0.99, 25)[:, None] * p.max_distance
    result = evaluate(p, true_optimization_method(p), goals, batched=False, timing_repeats=2)
    assert result.tails is not None and result.tails["failure_rate"] == 0.0
    assert result.metrics["max_abs_error"] < 1e-6 * p.max_distance
    low, high = p.analytic_angles(goals[:, 0])  # on one of the two exact angles
    assert (np.minimum(np.abs(result.theta[:, 0] - low), np.abs(result.theta[:, 0] - high)) < 1e-6).all()
    with pytest.raises(ValueError, match="declares no true gradients"):
        true_optimization_method(Ballistic(simulator="drag"))


def test_unknown_simulator_is_rejected():
    with pytest.raises(ValueError, match="simulators"):
        Ballistic(simulator="warp")


def test_encoder_training_leaves_surrogate_bit_identical(trained):
    *_, before, after = trained
    assert before.keys() == after.keys()
    for k in before:
        assert np.array_equal(before[k], after[k]), k


def test_direct_optimization_lands_on_an_analytic_angle(trained):
    p, test, surrogate, *_ = trained
    goals = np.array([[2.0], [5.0], [8.0]])
    res = direct_optimize(p, surrogate, goals)
    low, high = p.analytic_angles(goals[:, 0])
    nearest = np.minimum(np.abs(res.theta[:, 0] - low), np.abs(res.theta[:, 0] - high))
    assert (nearest < 0.02).all(), (res.theta, low, high)
    # through the exact simulator (autograd of the closed form) BFGS reaches gtol precisely
    exact = direct_optimize(p, lambda th: p.speed**2 * torch.sin(2 * th) / p.gravity, goals)
    assert exact.converged.all()
    np.testing.assert_allclose(exact.theta[:, 0], low, atol=1e-6)


def test_encoder_hits_targets_while_direct_learning_regresses_to_the_mean(trained):
    p, test, surrogate, encoder, direct, *_ = trained
    inside = test.g[:, 0] < 0.95 * p.max_distance
    goals = test.g[inside]
    enc = evaluate(p, network_method(encoder), goals)
    dl = evaluate(p, network_method(direct), goals)
    do = evaluate(p, optimization_method(p, surrogate), goals[:40], batched=False)
    span = p.max_distance
    assert enc.metrics["mean_abs_error"] < 0.01 * span
    assert do.metrics["mean_abs_error"] < 0.01 * span
    assert enc.metrics["mean_abs_error"] < 0.1 * dl.metrics["mean_abs_error"]
    # direct-learning averages the two branches: its angles sit near pi/4
    assert np.abs(dl.theta[:, 0] - math.pi / 4).mean() < 0.15
    assert enc.seconds_per_design > 0 and enc.designs_per_second > 0

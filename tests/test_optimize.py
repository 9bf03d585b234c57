"""Batched per-goal BFGS (direct_optimize_batched) against SciPy's per-goal BFGS."""

import numpy as np
import torch

from amorsyn.fit.optimize import direct_optimize, direct_optimize_batched
from amorsyn.problems.ballistic import Ballistic
from amorsyn.problems.soft_robot.problem import SoftRobot


def test_batched_bfgs_reaches_an_analytic_angle_like_scipy():
    p = Ballistic()
    exact = lambda th: p.speed**2 * torch.sin(2 * th) / p.gravity  # noqa: E731
    goals = np.array([[1.0], [4.0], [7.5], [9.5]])
    batched = direct_optimize_batched(p, exact, goals)
    assert batched.converged.all()
    # Either launch angle is an optimum (the line searches differ, so the branch may too).
    low, high = p.analytic_angles(goals[:, 0])
    nearest = np.minimum(np.abs(batched.theta[:, 0] - low), np.abs(batched.theta[:, 0] - high))
    assert (nearest < 1e-6).all(), (batched.theta, low, high)
    np.testing.assert_allclose(batched.cost, direct_optimize(p, exact, goals).cost, atol=1e-10)


def test_each_goal_is_optimized_independently_of_the_batch():
    torch.manual_seed(0)
    problem = SoftRobot()
    surrogate = problem.make_surrogate().double().eval()  # an untrained net is a fine non-convex map
    g = np.array([[1.0, 8.0, 2.5, 4.0], [-1.0, 9.0, -2.0, 4.2], [0.5, 9.5, 3.0, 3.5]])
    together = direct_optimize_batched(problem, surrogate, g, maxiter=20)
    alone = [direct_optimize_batched(problem, surrogate, g[i : i + 1], maxiter=20) for i in range(len(g))]
    # 20 steps: far enough to move every goal, short enough that rounding (batched vs single-row
    # matrix kernels) is not amplified by the ill-conditioned tail
    np.testing.assert_allclose(together.theta, np.concatenate([a.theta for a in alone]), atol=1e-7)
    np.testing.assert_array_equal(together.iterations, [a.iterations[0] for a in alone])


def test_batched_bfgs_matches_scipys_optimum_on_a_40_variable_problem():
    torch.manual_seed(1)
    problem = SoftRobot()
    surrogate = problem.make_surrogate().double().eval()
    g = np.array([[1.0, 8.0, 2.5, 4.0], [-1.0, 9.0, -2.0, 4.2]])
    batched = direct_optimize_batched(problem, surrogate, g, maxiter=2000)
    reference = direct_optimize(problem, surrogate, g, maxiter=2000)
    assert (batched.cost <= reference.cost + 1e-6 * (1 + np.abs(reference.cost))).all(), (batched.cost, reference.cost)
    assert (batched.iterations > 1).all()

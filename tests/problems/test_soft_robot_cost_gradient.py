"""The soft robot's written-out cost gradient is autograd's through ``SoftRobot.cost``, bit for bit."""

import numpy as np
import pytest
import torch

from amorsyn.problems.soft_robot.fem import solve
from amorsyn.problems.soft_robot.problem import SoftRobot


@pytest.fixture(scope="module")
def shapes():
    theta = np.random.default_rng(0).uniform(0.8, 1.2, (12, 40))
    return theta, solve(theta).u


@pytest.mark.parametrize("options", [{}, {"reg_weight": 0.0}, {"barrier_weight": 5.0, "obstacle_radius": 1.3}])
def test_cost_and_gradients_equal_autograds_bit_for_bit(shapes, options):
    problem = SoftRobot(**options)
    theta0, u0 = shapes
    rng = np.random.default_rng(1)
    for k in range(len(theta0)):
        for n in (1, 2):
            theta = torch.as_tensor(np.repeat(theta0[k : k + 1], n, axis=0))
            if k == 0:
                theta = torch.ones_like(theta)  # the optimizations' start: no smoothness gradient (signed zeros)
            u = torch.as_tensor(u0[k : k + 1] + rng.normal(0, 0.01, (n, 103, 2)))
            vertex = u0[k, rng.integers(103)]  # the obstacle beside a vertex: the barrier acts
            g = torch.as_tensor(
                np.array([[rng.uniform(-5, 5), rng.uniform(2, 9), *(vertex + rng.normal(0, 0.5, 2))]] * n)
            )
            a, b = theta.clone().requires_grad_(True), u.clone().requires_grad_(True)
            cost = problem.cost(a, b, g)
            weights = torch.as_tensor(rng.uniform(0.5, 2.0, n))
            grads = torch.autograd.grad((cost * weights).sum(), [a, b], allow_unused=True)
            written = problem.cost_vjp(theta, u, g)
            assert written is not None
            value, backward = written
            grad_theta, grad_u = backward(weights)
            assert torch.equal(value, cost.detach())
            assert torch.equal(grad_u, grads[1])
            if grads[0] is None or not problem.reg_weight:
                assert grad_theta is None
            else:
                assert torch.equal(grad_theta, grads[0])
                # signed zeros too: the BFGS steps downstream see exactly autograd's numbers
                assert torch.equal(torch.signbit(grad_theta), torch.signbit(grads[0]))
            assert torch.equal(torch.signbit(grad_u), torch.signbit(grads[1]))


def test_map_to_the_design_space_and_its_gradient_equal_autograds():
    problem = SoftRobot()
    z = torch.as_tensor(np.random.default_rng(2).normal(0, 3, (3, 40)))
    weights = torch.as_tensor(np.random.default_rng(3).normal(size=(3, 40)))
    a = z.clone().requires_grad_(True)
    theta = problem.to_design_space(a)
    (grad,) = torch.autograd.grad((theta * weights).sum(), a)
    written, backward = problem.to_design_space_vjp(z)
    assert torch.equal(written, theta.detach())
    assert torch.equal(backward(weights), grad)


def test_a_subclass_changing_a_term_keeps_autograd():
    class Shifted(SoftRobot):
        def reach_cost(self, u, g):
            return super().reach_cost(u, g) + 1.0

    theta = torch.ones(1, 40, dtype=torch.float64)
    assert Shifted().cost_vjp(theta, torch.zeros(1, 103, 2, dtype=torch.float64), torch.zeros(1, 4)) is None

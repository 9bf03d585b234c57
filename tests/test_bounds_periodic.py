"""Design variables that wrap: an angle's bound is a seam the physics does not have."""

import numpy as np
import pytest
import torch
from torch import nn

from amorsyn.fit.optimize import clip_to_design_space, direct_optimize
from amorsyn.nn.nets import BoxOutput
from amorsyn.problem.base import AbstractProblem
from amorsyn.problem.bounds import Bounds, into_bounds
from amorsyn.testing import check_problem

PI = np.pi


class Dial(AbstractProblem):
    """A pointer at angle theta[0] (periodic, [-pi, pi)) of length theta[1] (clipped, [0.5, 1]):
    its tip u = theta[1] (cos, sin), the goal a tip position."""

    name = "dial"
    design_shape, realization_shape, goal_shape = (2,), (2,), (2,)
    primary_metric = ("mean_error", "min")
    success_tolerance = 1e-6

    def design_bounds(self):
        return Bounds(np.array([-PI, 0.5]), np.array([PI, 1.0]), periodic=[True, False])

    def sample(self, n, rng):
        return np.stack([rng.uniform(-PI, PI, n), rng.uniform(0.5, 1.0, n)], axis=1)

    def simulate(self, theta):
        return theta[:, 1:] * np.stack([np.cos(theta[:, 0]), np.sin(theta[:, 0])], axis=1)

    def goal(self, theta, u, rng):
        return u.copy()

    def goal_cost(self, theta, u, g):
        return (u - g).pow(2).sum(1)

    def metrics(self, theta, u, g):
        return {"mean_error": float(np.linalg.norm(u - g, axis=1).mean())}

    def make_surrogate(self, data=None, **architecture):
        return Tip()

    def make_encoder(self, data=None, **architecture):
        bounds = self.design_bounds()
        return nn.Sequential(nn.Linear(2, 2), BoxOutput(bounds[0], bounds[1], periodic=bounds.periodic))


class Tip(nn.Module):
    """The dial's simulator in torch: exact, so direct optimization through it is true optimization."""

    def forward(self, theta):
        return theta[:, 1:] * torch.stack([torch.cos(theta[:, 0]), torch.sin(theta[:, 0])], dim=1)


def test_bounds_unpack_as_a_pair_and_wrap_only_the_periodic_entries():
    bounds = Dial().design_bounds()
    low, high = bounds
    assert low.tolist() == [-PI, 0.5] and high.tolist() == [PI, 1.0]
    theta = np.array([[PI + 0.25, 1.5], [-PI - 0.25, 0.1], [0.3, 0.7]])
    mapped = into_bounds(theta, bounds)
    np.testing.assert_allclose(mapped, [[-PI + 0.25, 1.0], [PI - 0.25, 0.5], [0.3, 0.7]], atol=1e-12)
    # wrapping keeps the physics: the same tip for the design and its wrapped twin (angles only)
    same_length = theta.copy()
    same_length[:, 1] = mapped[:, 1]
    np.testing.assert_allclose(Dial().simulate(same_length), Dial().simulate(mapped), atol=1e-12)


def test_a_periodic_entry_is_never_outside_the_bounds_and_the_contract_holds():
    dial = Dial()
    outside = dial.outside_design_bounds(np.array([[3 * PI, 0.7], [0.0, 1.2], [-7.0, 0.5]]))
    assert outside.tolist() == [False, True, False]
    check_problem(dial)


def test_a_periodic_output_wraps_and_passes_the_gradient_through():
    out = BoxOutput(np.array([-PI, 0.5]), np.array([PI, 1.0]), periodic=[True, False])
    x = torch.tensor([[PI + 0.5, 0.0], [-3 * PI, 10.0]], dtype=torch.float32, requires_grad=True)
    y = out(x)
    assert torch.all(y[:, 0] >= -PI) and torch.all(y[:, 0] < PI) and torch.all((y[:, 1] > 0.5) & (y[:, 1] <= 1.0))
    np.testing.assert_allclose(y[0, 0].item(), -PI + 0.5, atol=1e-5)
    (grad,) = torch.autograd.grad(y[:, 0].sum(), x)
    assert grad[:, 0].tolist() == [1.0, 1.0]
    assert "periodic" not in out.state_dict()  # rebuilt by the problem, so checkpoints are unchanged


@pytest.mark.parametrize("start", [-PI + 0.1, PI - 0.1])
def test_optimization_crosses_the_seam_and_the_judged_design_lands_on_the_goal(start):
    dial = Dial()
    angle = -start  # just across the seam from the start: 0.2 rad away through it, not 6.08 around
    goal = 0.8 * np.array([[np.cos(angle), np.sin(angle)]])
    theta0 = np.array([[start, 0.8]])
    result = direct_optimize(dial, Tip(), goal, theta0=theta0)
    judged = clip_to_design_space(dial, result.theta)
    assert -PI <= judged[0, 0] < PI
    np.testing.assert_allclose(dial.simulate(judged), goal, atol=1e-6)
    # clamping at the seam, as before, would have judged a design a tenth of a radian off
    clamped = np.clip(result.theta, *dial.design_bounds())
    assert np.linalg.norm(dial.simulate(clamped) - goal) > 1e-2 or np.allclose(clamped, judged)

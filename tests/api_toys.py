"""Test-only problems for importing data, hard bounds versus the soft box, and failed simulations."""

import math

import numpy as np

from amorsyn.nn.nets import BoxOutput, standardized_mlp
from amorsyn.problem.base import AbstractProblem
from amorsyn.problems.ballistic import Ballistic


class NoisyGoalBallistic(Ballistic):
    """Ballistic whose goal adds seeded noise: goals depend on the generator they are drawn with."""

    def goal(self, theta, u, rng):
        return np.asarray(u, dtype=np.float64) + rng.normal(0.0, 0.01, size=u.shape)


class WideSamplerBallistic(Ballistic):
    """Ballistic whose sampler draws about 5 % of its angles below the design bounds' low end 0."""

    def sample(self, n, rng):
        return rng.uniform(-0.08, math.pi / 2, size=(n, 1))


class Plane(AbstractProblem):
    """u = theta in the box [-1, 1]^2 (hard bounds); the soft box [0, 0.5]^2 is where designs
    usually live, exceeded by the prior and penalised by the regularizer."""

    name = "plane"
    design_shape = (2,)
    realization_shape = (2,)
    goal_shape = (2,)
    default_reg_weight = 0.1
    primary_metric = ("mean_distance", "min")

    def design_bounds(self):
        return np.full(2, -1.0), np.full(2, 1.0)

    def soft_design_box(self):
        return np.zeros(2), np.full(2, 0.5)

    def sample(self, n, rng):
        return rng.uniform(-1.0, 1.0, size=(n, 2))

    def simulate(self, theta):
        return np.asarray(theta, dtype=np.float64).copy()

    def goal(self, theta, u, rng):
        return u.copy()

    def goal_cost(self, theta, u, g):
        return (u - g).pow(2).sum(1)

    def regularizer(self, theta):
        return self.soft_box_penalty(theta)

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)
        distance = np.linalg.norm(u[ok] - g[ok], axis=1)
        return {"mean_distance": float(distance.mean()) if ok.any() else math.nan}

    def make_surrogate(self, data=None, **architecture):
        return standardized_mlp(
            (2,), (2,), (16,), x=None if data is None else data.theta, y=None if data is None else data.u
        )

    def make_encoder(self, data=None, **architecture):
        low, high = self.design_bounds()
        return standardized_mlp((2,), (2,), (16,), output=BoxOutput(low, high), x=None if data is None else data.g)


class FailingBallistic(Ballistic):
    """Ballistic whose simulator fails (NaN) for launch angles above 1.0 rad; its metrics count a hit
    (landing within 0.05 m) over every goal, a failed simulation being no hit."""

    def simulate(self, theta):
        u = super().simulate(theta)
        u[np.asarray(theta)[:, 0] > 1.0] = np.nan
        return u

    def metrics(self, theta, u, g):
        error = np.abs(u - g)[:, 0]
        hits = error < 0.05  # NaN compares False: a failed simulation is a miss
        return {**super().metrics(theta, u, g), "hits": float(hits.sum()), "n_goals": float(len(u))}

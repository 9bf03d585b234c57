"""A toy whose surrogate can be exploited: the data cover [-1, 1]^2, the design box is [-2, 2]^2,
and outside the data the true objective rises steeply (a wall) where a surrogate fitted inside
extrapolates it on downhill. An encoder minimizing the surrogate walks off the data into the wall;
one whose box is the data's cannot. Fine ripples no small network resolves give the surrogate an
error of about the same size everywhere on the data, so an honest design is judged like the data."""

import math

import numpy as np

from amorsyn.nn.nets import BoxOutput, standardized_mlp
from amorsyn.problem.base import AbstractProblem

WALL = 10.0
RIPPLE = 0.05


class Wall(AbstractProblem):
    """u = theta_0 + theta_1 + 10 * (its squared excursion beyond [-1, 1] per coordinate) + ripples
    of 0.05 * sin(20 theta_0) cos(20 theta_1); the goal
    labels a sample only (uniform in [0, 1]); the cost is u itself (lower is better)."""

    name = "wall"
    design_shape = (2,)
    realization_shape = (1,)
    goal_shape = (2,)
    default_reg_weight = 0.0
    primary_metric = ("mean_u", "min")

    def __init__(self, reg_weight=None, *, half_width: float = 2.0):
        super().__init__(reg_weight, half_width=float(half_width))
        self.half_width = float(half_width)

    def design_bounds(self):
        return np.full(2, -self.half_width), np.full(2, self.half_width)

    def sample(self, n, rng):
        return rng.uniform(-1.0, 1.0, size=(n, 2))

    def simulate(self, theta):
        theta = np.asarray(theta, dtype=np.float64)
        excursion = np.maximum(np.abs(theta) - 1.0, 0.0)
        ripples = RIPPLE * np.sin(20 * theta[:, 0]) * np.cos(20 * theta[:, 1])
        return (theta.sum(1) + WALL * (excursion**2).sum(1) + ripples)[:, None]

    def goal(self, theta, u, rng):
        return rng.uniform(-1.0, 1.0, size=(len(theta), 2))

    def goal_cost(self, theta, u, g):
        return u[:, 0] + 2.0 * (theta - g).pow(2).sum(1)

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)
        return {"mean_u": float(u[ok, 0].mean()) if ok.any() else math.nan}

    def make_surrogate(self, data=None, **architecture):
        return standardized_mlp(
            (2,), (1,), (32, 32), x=None if data is None else data.theta, y=None if data is None else data.u
        )

    def make_encoder(self, data=None, **architecture):
        low, high = self.design_bounds()
        return standardized_mlp((2,), (2,), (32,), output=BoxOutput(low, high), x=None if data is None else data.g)


def toy_data(problem, n=600, seed=0):
    """(train, val, test) of the toy, 3 : 1 : 1."""
    from amorsyn.data.dataset import Dataset

    rng = np.random.default_rng(seed)
    theta = problem.sample(n, rng)
    u = problem.simulate(theta)
    g = problem.goal(theta, u, rng)
    data = Dataset(theta, u, g, np.arange(n))
    return data.split((3 * n // 5, n // 5, n // 5))

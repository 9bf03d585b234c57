"""A toy whose data's designs lie on a plane of a 30-entry image design: theta = MEAN + z BASIS,
z in [-1, 1]^2. The true realization is the design's plane coordinates plus a steep price for
leaving the plane (WALL times the squared distance to it), which the data never show: a surrogate
fitted on them cannot see it, and an encoder free to leave the plane is not held on it."""

import math

import numpy as np

from amorsyn.nn.latent import PCADesignSpace, latent_mlp
from amorsyn.nn.nets import standardized_mlp
from amorsyn.problem.base import AbstractProblem

SHAPE = (6, 5)
WALL = 10.0
_rng = np.random.default_rng(7)
MEAN = _rng.normal(0.0, 0.5, size=SHAPE)
BASIS = np.linalg.qr(_rng.normal(size=(30, 2)))[0].T  # (2, 30), orthonormal rows


def plane_coordinates(theta):
    """(plane coordinates (n, 2), squared distance to the plane (n,)) of designs (n, 6, 5)."""
    offset = np.asarray(theta, dtype=np.float64).reshape(len(theta), -1) - MEAN.ravel()
    z = offset @ BASIS.T
    return z, ((offset - z @ BASIS) ** 2).sum(1)


class Sheet(AbstractProblem):
    """u = plane coordinates + WALL * (squared distance to the plane), both entries; the goal is a
    sample's u (on the data's plane, its coordinates); the cost is the squared miss."""

    name = "sheet"
    design_shape = SHAPE
    realization_shape = (2,)
    goal_shape = (2,)
    default_reg_weight = 0.0
    primary_metric = ("mean_cost", "min")

    def sample(self, n, rng):
        z = rng.uniform(-1.0, 1.0, size=(n, 2))
        return (MEAN.ravel() + z @ BASIS).reshape(n, *SHAPE)

    def simulate(self, theta):
        z, off = plane_coordinates(theta)
        return z + WALL * off[:, None]

    def goal(self, theta, u, rng):
        return np.asarray(u, dtype=np.float64).copy()

    def goal_cost(self, theta, u, g):
        return (u - g).pow(2).sum(1)

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)
        return {"mean_cost": float(((u[ok] - g[ok]) ** 2).sum(1).mean()) if ok.any() else math.nan}

    def initial_design(self, g):
        import torch

        return torch.as_tensor(MEAN, dtype=g.dtype).expand(len(g), *SHAPE).clone()

    def make_surrogate(self, data=None, **architecture):
        x, y = (None, None) if data is None else (data.theta, data.u)
        return standardized_mlp(SHAPE, (2,), (32, 32), x=x, y=y)

    def make_encoder(self, data=None, **architecture):
        """``architecture = {"latent": k}``: outputs k coordinates of the data's principal
        directions; otherwise all 30 entries, de-standardized with the data's statistics."""
        hidden, k = (32,), architecture.get("latent")
        if k is not None:
            return latent_mlp(
                self.goal_shape,
                PCADesignSpace.for_designs(SHAPE, None if data is None else data.theta, int(k)),
                hidden,
                x=None if data is None else data.g,
            )
        x, y = (None, None) if data is None else (data.g, data.theta)
        return standardized_mlp(self.goal_shape, SHAPE, hidden, x=x, y=y)


class LatentSheet(Sheet):
    """The sheet whose per-goal optimization runs in the 2 principal coordinates of its sampler's
    designs (the Reparameterized protocol and nothing more)."""

    def __init__(self, reg_weight=None, **options):
        super().__init__(reg_weight, **options)
        designs = self.sample(200, np.random.default_rng(0))
        self.space = PCADesignSpace.fit(designs, k=2).double()

    def to_design_space(self, z):
        return self.space.decode(z)

    def from_design_space(self, theta):
        return self.space.encode(theta)

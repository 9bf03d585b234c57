"""A planar two-link arm reaching a target point: a complete amorsyn problem in one file.

Design theta = (shoulder, elbow) joint angles in radians; realization u = the hand's (x, y);
goal g = a target point. Cost: squared distance to the target plus a weighted joint-limit
regularizer that is zero inside the comfortable range and grows quadratically outside it. The
joints turn all the way round (the hard bounds, where the sampler draws); the comfortable range is
a soft box that designs may leave at a price.
Every reachable target has two solutions (elbow up and elbow down), like the ball toy.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from amorsyn import AbstractProblem, Preset, TrainConfig
from amorsyn.nn import BoxOutput, standardized_mlp


class TwoLinkArm(AbstractProblem):
    """Planar two-link arm: joint angles -> hand position."""

    name = "two-link-arm"
    design_shape = (2,)
    realization_shape = (2,)
    goal_shape = (2,)
    default_reg_weight = 0.1
    primary_metric = ("mean_distance", "min")
    presets = {
        "quick": Preset(
            n_samples=3000,
            split=(2600, 200, 200),
            surrogate=TrainConfig(epochs=40, batch_size=64, lr=3e-3, lr_decay=0.95),
            encoder=TrainConfig(epochs=30, batch_size=64, lr=3e-3, lr_decay=0.95),
            direct=TrainConfig(epochs=30, batch_size=64, lr=3e-3, lr_decay=0.95),
            n_optimize=50,
        ),
        "paper": Preset(
            n_samples=20000,
            split=(18000, 1000, 1000),
            seeds=(0, 1, 2),
            surrogate=TrainConfig(epochs=100, batch_size=64, lr=1e-3, lr_decay=0.97),
            encoder=TrainConfig(epochs=60, batch_size=64, lr=1e-3, lr_decay=0.97),
            direct=TrainConfig(epochs=60, batch_size=64, lr=1e-3, lr_decay=0.97),
        ),
    }

    def __init__(self, reg_weight=None, *, upper=1.0, fore=0.8, comfort=2.6):
        super().__init__(reg_weight, upper=upper, fore=fore, comfort=comfort)
        self.upper, self.fore, self.comfort = upper, fore, comfort

    # data side: the "simulator" is forward kinematics in NumPy
    def design_bounds(self):  # hard: no design lies outside
        return np.full(2, -math.pi), np.full(2, math.pi)

    def soft_design_box(self):  # the comfortable range: the prior exceeds it, the regularizer prices it
        return np.full(2, -self.comfort), np.full(2, self.comfort)

    def sample(self, n, rng):
        return rng.uniform(-math.pi, math.pi, size=(n, 2))

    def simulate(self, theta):
        shoulder, elbow = theta[:, 0], theta[:, 1]
        x = self.upper * np.cos(shoulder) + self.fore * np.cos(shoulder + elbow)
        y = self.upper * np.sin(shoulder) + self.fore * np.sin(shoulder + elbow)
        return np.stack([x, y], axis=1)

    def goal(self, theta, u, rng):
        return u.copy()  # the goal is to reach a point the arm can reach

    # cost side: torch, differentiable
    def goal_cost(self, theta, u, g):
        return (u - g).pow(2).sum(1)

    def regularizer(self, theta):
        return self.soft_box_penalty(theta)  # squared distance outside the comfortable range

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)  # every goal is passed; a failed simulation is a NaN row
        if not ok.any():
            return {"mean_distance": math.nan, "max_distance": math.nan}
        distance = np.linalg.norm(u[ok] - g[ok], axis=1)
        return {"mean_distance": float(distance.mean()), "max_distance": float(distance.max())}

    def initial_design(self, g):
        return torch.full((g.shape[0], 2), 0.5, dtype=g.dtype)  # off the singular straight arm

    # networks
    def make_surrogate(self, data=None, **architecture):
        return standardized_mlp(
            (2,),
            (2,),
            (64, 64),
            activation=nn.Tanh,
            x=None if data is None else data.theta,
            y=None if data is None else data.u,
        )

    def make_encoder(self, data=None, **architecture):
        low, high = self.design_bounds()
        return standardized_mlp(
            (2,), (2,), (64, 64), activation=nn.Tanh, output=BoxOutput(low, high), x=None if data is None else data.g
        )

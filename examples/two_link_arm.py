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
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from amorsyn import AbstractProblem, Preset, TrainConfig
from amorsyn.nn import BoxOutput, standardized_mlp


@dataclass(frozen=True)
class ArmOptions:
    """The arm's hyperparameters, declared once: link lengths and the comfortable joint range (rad)."""

    upper: float = 1.0
    fore: float = 0.8
    comfort: float = 2.6

    def __post_init__(self):
        if min(self.upper, self.fore) <= 0 or not 0 < self.comfort <= math.pi:
            raise ValueError("two-link-arm needs links longer than 0 and a comfort in (0, pi]")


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

    Options = ArmOptions  # TwoLinkArm(reg_weight, upper=..., ...) builds self.opts; config() comes from it

    # data side: the "simulator" is forward kinematics in NumPy
    def design_bounds(self):  # hard: no design lies outside
        return np.full(2, -math.pi), np.full(2, math.pi)

    def soft_design_box(self):  # the comfortable range: the prior exceeds it, the regularizer prices it
        return np.full(2, -self.opts.comfort), np.full(2, self.opts.comfort)

    def sample(self, n, rng):
        return rng.uniform(-math.pi, math.pi, size=(n, 2))

    def simulate(self, theta):
        shoulder, elbow = theta[:, 0], theta[:, 1]
        x = self.opts.upper * np.cos(shoulder) + self.opts.fore * np.cos(shoulder + elbow)
        y = self.opts.upper * np.sin(shoulder) + self.opts.fore * np.sin(shoulder + elbow)
        return np.stack([x, y], axis=1)

    def goal(self, theta, u, rng):
        return u.copy()  # the goal is to reach a point the arm can reach

    # cost side: torch, differentiable
    def goal_cost(self, theta, u, g):
        return (u - g).pow(2).sum(1)

    def regularizer(self, theta):
        return self.soft_box_penalty(theta)  # squared distance outside the comfortable range

    def metrics(self, theta, u, g):  # the simulated goals only: the core counts the failed ones
        distance = np.linalg.norm(u - g, axis=1)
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

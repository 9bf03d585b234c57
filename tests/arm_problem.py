"""A test-only problem as a new user writes one from docs/adding-a-problem.md: a planar 3-link arm
(links 0.5 / 0.3 / 0.2, joint angles bounded at -pi/pi) reaching a target past a circular obstacle
of radius 0.1 whose centre is a goal condition, with the true simulator's gradients.

Design: the three joint angles. Realization: the tip (x, y) and the clearance, the least distance
from the obstacle's centre to any link minus its radius (negative: a link cuts the obstacle). Goal:
(target x, target y, obstacle x, obstacle y); the obstacle conditions the simulator. A design works
when the tip is within 0.01 of the target and the clearance is positive.
"""

from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from amorsyn.config import Preset, TrainConfig
from amorsyn.errors import ProblemError
from amorsyn.judge.ladder import RungSettings
from amorsyn.nn.nets import BoxOutput, ConditionedMLP, standardized_mlp
from amorsyn.problem.base import AbstractProblem

LINKS = np.array([0.5, 0.3, 0.2])
RADIUS = 0.1
REACH = 0.01
LOW, HIGH = np.full(3, -np.pi), np.full(3, np.pi)


def joints(theta: Tensor) -> Tensor:
    """Base, elbow, wrist and tip positions ``(n, 4, 2)`` of joint angles ``(n, 3)``."""
    angles = torch.cumsum(theta, dim=1)
    links = torch.as_tensor(LINKS, dtype=theta.dtype)
    steps = torch.stack([torch.cos(angles), torch.sin(angles)], dim=2) * links[None, :, None]
    return torch.cat([torch.zeros_like(steps[:, :1]), torch.cumsum(steps, dim=1)], dim=1)


def arm(theta: Tensor, obstacle: Tensor) -> Tensor:
    """The realization ``(n, 3)``: tip x, tip y, clearance to the obstacle centred at ``(n, 2)``."""
    p = joints(theta)
    a, b = p[:, :-1], p[:, 1:]
    d = b - a
    t = ((obstacle[:, None] - a) * d).sum(2) / (d * d).sum(2)
    nearest = a + t.clamp(0.0, 1.0)[:, :, None] * d
    distance = torch.linalg.norm(obstacle[:, None] - nearest, dim=2).min(dim=1).values
    return torch.cat([p[:, -1], (distance - RADIUS)[:, None]], dim=1)


class ThreeLinkArm(AbstractProblem):
    name = "three-link-arm"
    design_shape = (3,)
    realization_shape = (3,)
    goal_shape = (4,)
    condition_dim = 2
    primary_metric = ("mean_tip_error", "min")
    default_reg_weight = 0.0
    presets: ClassVar[dict[str, Any]] = {
        "smoke": Preset(
            n_samples=2000,
            split=(1600, 200, 200),
            seeds=(0,),
            surrogate=TrainConfig(epochs=30, batch_size=64, lr=3e-3),
            encoder=TrainConfig(epochs=30, batch_size=64, lr=3e-3),
            direct=TrainConfig(epochs=10, batch_size=64),
            n_optimize=5,
        )
    }

    def sample(self, n, rng):
        return rng.uniform(LOW, HIGH, size=(n, 3))

    def sample_conditions(self, n, rng):
        radius, angle = rng.uniform(0.25, 0.8, n), rng.uniform(-np.pi, np.pi, n)
        return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)

    def conditions(self, g):
        return g[:, 2:4]

    def simulate(self, theta, conditions=None):
        if conditions is None:
            raise ProblemError("three-link-arm simulates around an obstacle: give the conditions")
        with torch.no_grad():
            return arm(torch.as_tensor(np.asarray(theta, np.float64)), torch.as_tensor(np.asarray(conditions))).numpy()

    def goal(self, theta, u, rng, conditions=None):
        if conditions is None:
            raise ProblemError("three-link-arm's goals hold the obstacle: give the conditions")
        return np.concatenate([np.asarray(u)[:, :2], np.asarray(conditions)], axis=1)

    def design_bounds(self):
        return LOW, HIGH

    def true_realization_model(self):
        return arm

    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        miss = ((u[:, :2] - g[:, :2]) ** 2).sum(1)
        return miss + 10.0 * torch.relu(0.02 - u[:, 2]) ** 2

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)
        error = np.linalg.norm(u[ok, :2] - g[ok, :2], axis=1)
        clear = u[ok, 2] > 0
        return {
            "mean_tip_error": float(error.mean()) if ok.any() else float("nan"),
            "successes": float(((error <= REACH) & clear).sum()),
        }

    def succeeded(self, theta, u, g, *, tolerance=None):
        reach = REACH if tolerance is None else float(tolerance)
        u = np.asarray(u, dtype=np.float64)
        error = np.linalg.norm(u[:, :2] - np.asarray(g)[:, :2], axis=1)
        return self.simulated_rows(u) & (np.nan_to_num(error, nan=np.inf) <= reach) & (np.nan_to_num(u[:, 2]) > 0)

    def make_surrogate(self, data=None, **architecture) -> nn.Module:
        return ConditionedMLP(
            self.design_shape,
            self.condition_dim,
            self.realization_shape,
            tuple(architecture.get("hidden", (64, 64))),
            theta=None if data is None else data.theta,
            conditions=None if data is None else self.conditions(data.g),
            u=None if data is None else data.u,
            activation=nn.Tanh,
        )

    def make_encoder(self, data=None, **architecture) -> nn.Module:
        return standardized_mlp(
            self.goal_shape,
            self.design_shape,
            tuple(architecture.get("hidden", (64, 64))),
            x=None if data is None else data.g,
            output=BoxOutput(LOW, HIGH),
            activation=nn.Tanh,
        )


def reachable_goals(n: int, seed: int = 7) -> np.ndarray:
    """Goals some design reaches: the tip of a random arm that clears a random obstacle."""
    problem, rng = ThreeLinkArm(), np.random.default_rng(seed)
    out = []
    while len(out) < n:
        theta, c = problem.sample(4 * n, rng), problem.sample_conditions(4 * n, rng)
        u = problem.simulate(theta, c)
        keep = u[:, 2] > 0.02
        out += list(np.concatenate([u[keep, :2], c[keep]], axis=1))
    return np.asarray(out[:n])


QUICK_RUNGS = RungSettings(refine_steps=10, correction_steps=5, starts=2, optimize_steps=20, true_steps=10)
"""How hard each rung tries in the arm's property test and benchmarks/ladder_shares.py."""


def trained_models(seed: int = 0):
    """The arm's surrogate, a 3-head encoder and a single encoder, trained briefly from ``seed``:
    (problem, surrogate, heads, encoder, train)."""
    from amorsyn.fit.candidates import fit_candidates
    from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
    from amorsyn.testing import sample_dataset

    torch.manual_seed(seed)
    problem = ThreeLinkArm()
    train, val, _ = sample_dataset(problem, 1500, seed=seed).split((1300, 200, 0))
    config = TrainConfig(epochs=12, batch_size=64, lr=3e-3)
    surrogate = fit_surrogate(problem, train, val, config, progress=False).model
    heads = fit_candidates(problem, surrogate, train, val, config.replace(epochs=6), k=3, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, config.replace(epochs=6), progress=False).model
    return problem, surrogate, heads, encoder, train

"""A test-only conditioned problem: a spring whose load comes with the goal (U(theta; c))."""

from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from amorsyn.config import Preset, TrainConfig
from amorsyn.errors import ProblemError
from amorsyn.nn.nets import BoxOutput, ConditionedMLP, standardized_mlp
from amorsyn.problem.base import AbstractProblem

LOW, HIGH = np.array([1.0, 0.0]), np.array([4.0, 1.0])


class LoadedSpring(AbstractProblem):
    """Design (stiffness k, preload p); the goal's load F conditions the physics: deflection
    u = F / k + p. Goal (F, target deflection); cost the squared miss."""

    name = "loaded-spring"
    design_shape = (2,)
    realization_shape = (1,)
    goal_shape = (2,)
    condition_dim = 1
    primary_metric = ("mean_abs_error", "min")
    success_tolerance = 1e-4
    presets: ClassVar[dict[str, Any]] = {
        "smoke": Preset(
            n_samples=600,
            split=(480, 60, 60),
            seeds=(0,),
            surrogate=TrainConfig(epochs=20, batch_size=32, lr=3e-3),
            encoder=TrainConfig(epochs=15, batch_size=32, lr=3e-3),
            direct=TrainConfig(epochs=5, batch_size=32),
            n_optimize=3,
        )
    }

    def sample(self, n, rng):
        return rng.uniform(LOW, HIGH, size=(n, 2))

    def sample_conditions(self, n, rng):
        return rng.uniform(0.5, 2.0, size=(n, 1))

    def conditions(self, g):
        return g[:, :1]

    def simulate(self, theta, conditions=None):
        if conditions is None:
            raise ProblemError("loaded-spring simulates under a load: give the conditions")
        theta, conditions = np.asarray(theta, dtype=np.float64), np.asarray(conditions, dtype=np.float64)
        return conditions[:, :1] / theta[:, :1] + theta[:, 1:2]

    def goal(self, theta, u, rng, conditions=None):
        if conditions is None:
            raise ProblemError("loaded-spring's goals hold the load: give the conditions")
        return np.concatenate([np.asarray(conditions)[:, :1], np.asarray(u)[:, :1]], axis=1)

    def design_bounds(self):
        return LOW, HIGH

    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        return (u[:, 0] - g[:, 1]) ** 2

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)
        error = np.abs(u[ok, 0] - g[ok, 1])
        return {"mean_abs_error": float(error.mean()) if ok.any() else float("nan")}

    def make_surrogate(self, data=None, **architecture) -> nn.Module:
        return ConditionedMLP(
            self.design_shape,
            self.condition_dim,
            self.realization_shape,
            tuple(architecture.get("hidden", (32, 32))),
            theta=None if data is None else data.theta,
            conditions=None if data is None else self.conditions(data.g),
            u=None if data is None else data.u,
            activation=nn.Tanh,
        )

    def make_encoder(self, data=None, **architecture) -> nn.Module:
        return standardized_mlp(
            self.goal_shape,
            self.design_shape,
            tuple(architecture.get("hidden", (32, 32))),
            x=None if data is None else data.g,
            output=BoxOutput(LOW, HIGH),
            activation=nn.Tanh,
        )

    def true_deflection(self, theta: Tensor, conditions: Tensor) -> Tensor:
        """The exact physics as a torch map, for checks."""
        return conditions[:, :1] / theta[:, :1] + theta[:, 1:2]


def spring_goals(n: int, seed: int = 5) -> np.ndarray:
    """Reachable goals: loads in [0.5, 2], deflections a design in the box reaches."""
    rng = np.random.default_rng(seed)
    load = rng.uniform(0.6, 1.9, n)
    target = load / rng.uniform(1.5, 3.5, n) + rng.uniform(0.2, 0.8, n)
    return np.stack([load, target], axis=1)


def as_tensor(x: np.ndarray) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64)

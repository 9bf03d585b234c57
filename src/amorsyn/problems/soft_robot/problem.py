"""Soft-robot inverse kinematics with obstacle avoidance (paper Sec. 6, Eqs. 9-11).

Design theta: 40 stretch ratios in [0.8, 1.2] (left side top-down, then right side top-down).
Realization u: the 103 vertex positions of the deformed robot, from the FEM solve in ``fem.py``.
Goal g = (target x, y for the top midpoint, obstacle centre x, y), absolute coordinates.
Cost: 1/2 |g1 - u_tm|^2 + lambda1 B(u, g2) + lambda2 R(theta), with the barrier B of Eq. (10)
(mean over vertices of max(r + dr - |u_i - g2|, 0)^2) and the smoothness R of Eq. (11).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from ...config import Preset, load_presets
from ...errors import ProblemError
from ...nn.nets import BoxOutput, standardized_mlp
from ...problem.base import AbstractProblem
from . import fem
from .cost_gradient import cost_vjp
from .mesh import BOTTOM_MIDPOINT, TOP_MIDPOINT, make_mesh

LOW, HIGH = 0.8, 1.2
N_CONTROLS = 40
N_VERTICES = 103
HIDDEN = (128, 256, 128)
# At most this many redraws of an obstacle that collides with a direct-learning sample's true shape;
# a shape that blocks the whole sector keeps its last draw (never seen in practice).
MAX_REDRAWS = 100
_COST_PARTS = ("cost", "goal_cost", "reach_cost", "barrier", "regularizer")
"""The methods :func:`.cost_gradient.cost_vjp` writes out: a subclass overriding one keeps autograd."""


# The fast and quick presets (presets.toml) train encoders with a 10x stronger obstacle barrier
# (lambda1 = 5 instead of 0.5) in their training cost only. At 0.5 a design that passes through the
# obstacle costs about as much as missing the target by 0.15, so where the robot must switch sides the
# encoder accepts the collision; at 5 it does not (docs/notes/soft-robot.md). Evaluation and
# direct-optimization keep the paper's 0.5.


class SoftRobot(AbstractProblem):
    """Snake-like soft robot: 40 side stretch ratios -> 103 vertex positions; reach and avoid.

    Options:
        barrier_weight: lambda1 of the barrier term (paper: 0.5).
        obstacle_radius: r (paper: 0.9); success means no vertex within r of the obstacle centre.
        barrier_margin: delta r (paper: 0.1): the barrier acts within r + delta r.
    """

    name = "soft-robot"
    design_shape = (N_CONTROLS,)
    realization_shape = (N_VERTICES, 2)
    goal_shape = (4,)
    default_reg_weight = 0.05
    primary_metric = ("mean_distance_success", "min")
    success_tolerance = 0.01  # the tip within 0.01 of the target (the robot is 10 tall)

    presets: ClassVar[dict[str, Preset]] = load_presets(Path(__file__).parent / "presets.toml")

    paper_results: ClassVar[dict[str, Any]] = {
        "source": "Sun et al. 2021, Tables 3-5 and the linear-encoder ablation (mean over 3 runs, 1000 test goals)",
        "methods": {
            "direct-learning": {"successes": 918.3, "mean_distance_success": 0.2200, "seconds_per_design": 3.12e-4},
            "encoder": {"successes": 975.0, "mean_distance_success": 0.0464, "seconds_per_design": 3.34e-4},
            "direct-optimization": {"successes": 998.0, "mean_distance_success": 0.0240, "seconds_per_design": 1.33},
            "encoder-linear": {"successes": 710.7, "mean_distance_success": 0.1324},
        },
        "by_reg_weight": {
            "0.03": {
                "direct-learning": {"successes": 907.7, "mean_distance_success": 0.2171},
                "encoder": {"successes": 986.3, "mean_distance_success": 0.0657},
                "direct-optimization": {"successes": 997.0, "mean_distance_success": 0.0233},
            },
            "0.05": {
                "direct-learning": {"successes": 918.3, "mean_distance_success": 0.2200},
                "encoder": {"successes": 975.0, "mean_distance_success": 0.0464},
                "direct-optimization": {"successes": 998.0, "mean_distance_success": 0.0240},
                "encoder-linear": {"successes": 710.7, "mean_distance_success": 0.1324},
            },
            "0.07": {
                "direct-learning": {"successes": 910.7, "mean_distance_success": 0.2236},
                "encoder": {"successes": 981.7, "mean_distance_success": 0.0599},
                "direct-optimization": {"successes": 998.3, "mean_distance_success": 0.0241},
            },
            "0.09": {
                "direct-learning": {"successes": 912.3, "mean_distance_success": 0.2179},
                "encoder": {"successes": 984.7, "mean_distance_success": 0.0691},
                "direct-optimization": {"successes": 997.7, "mean_distance_success": 0.0242},
            },
        },
        "notes": [
            "Our FEM is our own batched Newton solver of the authors' energy (converged to machine "
            "precision); the authors solved with float32 L-BFGS, so our targets are slightly more exact.",
            "`true-optimization` (BFGS through the true FEM with adjoint gradients) has no counterpart "
            "in the paper: it is the physical reference the surrogate-based methods are measured against.",
            "Inference times are measured on this machine (2-core CPU); the paper's on a 2x Xeon E5-2699 v3.",
        ],
    }

    def __init__(
        self,
        reg_weight: float | None = None,
        *,
        barrier_weight: float = 0.5,
        obstacle_radius: float = 0.9,
        barrier_margin: float = 0.1,
    ):
        if obstacle_radius <= 0 or barrier_margin < 0 or barrier_weight < 0:
            raise ProblemError("soft-robot needs obstacle_radius > 0, barrier_margin >= 0, barrier_weight >= 0")
        super().__init__(
            reg_weight,
            barrier_weight=float(barrier_weight),
            obstacle_radius=float(obstacle_radius),
            barrier_margin=float(barrier_margin),
        )
        self.barrier_weight = float(barrier_weight)
        self.obstacle_radius = float(obstacle_radius)
        self.barrier_margin = float(barrier_margin)

    # ---- data side ------------------------------------------------------------------------------
    def design_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(N_CONTROLS, LOW), np.full(N_CONTROLS, HIGH)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(LOW, HIGH, size=(n, N_CONTROLS))

    fem_solver = "pytorch"
    """The solver ``simulate`` uses (:func:`.fem.solve`'s ``solver``): ``"pytorch"``, whose numbers
    the committed results were made with, or ``"compiled"``, the same realizations to 1e-10 several
    times faster (the studio's). Not an option of the problem: it changes no figure beyond 1e-10
    of one solve, only the last digits a long optimization downstream could amplify."""

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        # unconverged samples are NaN rows
        return fem.solve(np.asarray(theta, dtype=np.float64), solver=self.fem_solver).u

    @staticmethod
    def obstacle_centres(angle_deg: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Obstacle centres ``(n, 2)`` at ``radius`` and ``angle_deg`` around the bottom midpoint."""
        origin = make_mesh().vertices[BOTTOM_MIDPOINT]
        a = np.deg2rad(angle_deg)
        return np.stack([origin[0] + radius * np.cos(a), origin[1] + radius * np.sin(a)], axis=1)

    def draw_obstacles(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Angle uniform in [60, 120] degrees, radius uniform in [4, 5] (paper appendix)."""
        return self.obstacle_centres(rng.uniform(60, 120, n), rng.uniform(4, 5, n))

    def goal(self, theta: np.ndarray, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.concatenate([u[:, TOP_MIDPOINT], self.draw_obstacles(len(u), rng)], axis=1)

    def goal_key(self, g: np.ndarray) -> np.ndarray:
        return np.asarray(g)[:, :2]  # the target; the obstacle is checked on the stored shape

    def evaluation_goals(self, test: Any) -> np.ndarray:
        """Test targets with the paper's fixed obstacles: legacy seed 0, all angles, then all radii."""
        legacy = np.random.RandomState(0)
        angles = legacy.uniform(60, 120, len(test))
        radii = legacy.uniform(4, 5, len(test))
        return np.concatenate([test.u[:, TOP_MIDPOINT], self.obstacle_centres(angles, radii)], axis=1)

    def _torch_obstacles(self, n: int, generator: torch.Generator, dtype: torch.dtype) -> Tensor:
        angle = torch.deg2rad(60 + 60 * torch.rand(n, generator=generator, dtype=torch.float64))
        radius = 4 + torch.rand(n, generator=generator, dtype=torch.float64)
        origin = make_mesh().vertices[BOTTOM_MIDPOINT]
        return torch.stack([origin[0] + radius * torch.cos(angle), origin[1] + radius * torch.sin(angle)], 1).to(dtype)

    def training_goals(
        self, theta: Tensor, u: Tensor, g: Tensor, generator: torch.Generator, *, supervised: bool
    ) -> Tensor:
        """Redraw the obstacle every time a sample is seen; for direct-learning, only where the
        sample's true shape keeps clear of it (distance >= r + dr from every vertex)."""
        # drawn from the (CPU) generator, then moved to where the batch lives
        obstacles = self._torch_obstacles(len(g), generator, g.dtype).to(g.device)
        if supervised:
            clear = self.obstacle_radius + self.barrier_margin
            for _ in range(MAX_REDRAWS):
                hit = (u - obstacles[:, None]).norm(dim=-1).amin(1) < clear
                if not hit.any():
                    break
                obstacles[hit] = self._torch_obstacles(int(hit.sum()), generator, g.dtype).to(g.device)
        return torch.cat([g[:, :2], obstacles], dim=1)

    # ---- cost side ------------------------------------------------------------------------------
    def reach_cost(self, u: Tensor, g: Tensor) -> Tensor:
        return 0.5 * (u[:, TOP_MIDPOINT] - g[:, :2]).pow(2).sum(1)

    def barrier(self, u: Tensor, g: Tensor) -> Tensor:
        """Eq. (10): mean over vertices of max(r + dr - |u_i - g2|, 0)^2, ``(n,)``."""
        distance = (u - g[:, None, 2:4]).norm(dim=-1)
        return torch.relu(self.obstacle_radius + self.barrier_margin - distance).pow(2).mean(1)

    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        return self.reach_cost(u, g) + self.barrier_weight * self.barrier(u, g)

    def regularizer(self, theta: Tensor) -> Tensor:
        """Eq. (11): squared second differences within each side (none across sides), / (n - 4)."""
        sides = theta.reshape(theta.shape[0], 2, N_CONTROLS // 2)
        second = sides[:, :, 1:-1] - 0.5 * (sides[:, :, :-2] + sides[:, :, 2:])
        return second.pow(2).flatten(1).sum(1) / (N_CONTROLS - 4)

    def cost_vjp(self, theta: Tensor, u: Tensor, g: Tensor) -> Any:
        """``cost`` and its backward written out (:func:`.cost_gradient.cost_vjp`), the same value
        and gradients bit for bit; None for a subclass that changes a term (autograd then)."""
        if not all(getattr(type(self), name) is getattr(SoftRobot, name) for name in _COST_PARTS):
            return None
        return cost_vjp(self, theta, u, g)

    def to_design_space(self, z: Tensor) -> Tensor:
        # The paper's direct-optimization variables: theta = 1 + 0.2 (2 sigmoid(z) - 1), z0 = 0.
        return LOW + (HIGH - LOW) * torch.sigmoid(z)

    def to_design_space_vjp(self, z: Tensor) -> tuple[Tensor, Any]:
        """``to_design_space`` (unrecorded) and its backward, autograd's formulas: the same numbers."""
        with torch.no_grad():
            s = torch.sigmoid(z)
            theta = LOW + (HIGH - LOW) * s
        return theta, lambda grad: torch.ops.aten.sigmoid_backward(grad * (HIGH - LOW), s)

    def from_design_space(self, theta: Tensor) -> Tensor:
        p = ((theta - LOW) / (HIGH - LOW)).clamp(1e-6, 1 - 1e-6)
        return torch.log(p) - torch.log1p(-p)

    def initial_design(self, g: Tensor) -> Tensor:
        return torch.ones((g.shape[0], N_CONTROLS), dtype=g.dtype)

    def true_realization_model(self):
        return fem.simulate_torch

    # ---- evaluation -----------------------------------------------------------------------------
    def clearance(self, u: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Distance from the obstacle centre to the nearest vertex, ``(n,)``."""
        return np.linalg.norm(u - g[:, None, 2:4], axis=-1).min(axis=1)

    def succeeded(
        self, theta: np.ndarray, u: np.ndarray, g: np.ndarray, *, tolerance: float | None = None
    ) -> np.ndarray:
        """No vertex within ``obstacle_radius`` of the obstacle's centre and the top midpoint within
        ``tolerance`` (default 0.01, absolute coordinates) of the target, ``(n,)``. The paper's cost
        lets a design graze the obstacle (its barrier is a penalty); this test does not."""
        tolerance = self.success_tolerance if tolerance is None else float(tolerance)
        ok = self.simulated_rows(u)
        u, g = np.where(ok[:, None, None], u, 0.0), np.asarray(g, dtype=np.float64)
        distance = np.linalg.norm(u[:, TOP_MIDPOINT] - g[:, :2], axis=1)
        return ok & (self.clearance(u, g) >= self.obstacle_radius) & (distance <= tolerance)

    def metrics(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> dict[str, float]:
        # Every goal counts: a failed simulation (NaN row) is no success; the mean distance is over
        # the simulated rows.
        ok = self.simulated_rows(u)
        success = np.zeros(len(u), dtype=bool)
        success[ok] = self.clearance(u[ok], g[ok]) >= self.obstacle_radius
        distance = np.linalg.norm(u[:, TOP_MIDPOINT] - g[:, :2], axis=1)
        return {
            "successes": float(success.sum()),
            "n_goals": float(len(u)),
            "mean_distance_success": float(distance[success].mean()) if success.any() else math.nan,
            "median_distance_success": float(np.median(distance[success])) if success.any() else math.nan,
            "mean_distance": float(distance[ok].mean()) if ok.any() else math.nan,
        }

    # ---- models ---------------------------------------------------------------------------------
    def make_surrogate(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        hidden = tuple(architecture.get("hidden", HIDDEN))
        return standardized_mlp(
            self.design_shape,
            self.realization_shape,
            hidden,
            x=None if data is None else data.theta,
            y=None if data is None else data.u,
        )

    def make_encoder(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        """MLP 4 -> 128 -> 256 -> 128 -> 40 with a sigmoid onto [0.8, 1.2]; ``kind="linear"``: one
        affine layer with the same output map (the paper's ablation)."""
        kind = architecture.get("kind", "mlp")
        if kind not in ("mlp", "linear"):
            raise ProblemError(f"soft-robot encoder kind must be 'mlp' or 'linear', not {kind!r}")
        hidden = () if kind == "linear" else tuple(architecture.get("hidden", HIDDEN))
        return standardized_mlp(
            self.goal_shape,
            self.design_shape,
            hidden,
            output=BoxOutput(np.full(N_CONTROLS, LOW), np.full(N_CONTROLS, HIGH)),
            x=None if data is None else data.g,
        )

    # ---- plotting -------------------------------------------------------------------------------
    def draw(self, ax: Any, theta: np.ndarray, u: np.ndarray, g: np.ndarray, **style: Any) -> None:
        """The deformed mesh, the target (cross) and the obstacle (grey disc; red if hit)."""
        mesh = make_mesh()
        hit = bool(self.clearance(u[None], g[None])[0] < self.obstacle_radius)
        ax.triplot(u[:, 0], u[:, 1], mesh.triangles, color=style.get("color", "C0"), lw=0.4)
        # the obstacle as a filled polygon: drawing through the axis keeps matplotlib out of the problem
        angle = np.linspace(0.0, 2 * np.pi, 97)
        ax.fill(
            g[2] + self.obstacle_radius * np.cos(angle),
            g[3] + self.obstacle_radius * np.sin(angle),
            color="C3" if hit else "0.6",
            alpha=0.5,
        )
        ax.plot(*g[:2], marker="x", color="k", ms=8, mew=2)
        ax.plot(*u[TOP_MIDPOINT], marker="o", color="C1", ms=4)
        ax.set_aspect("equal")
        ax.set_xlim(-10.5, 11)
        ax.set_ylim(-5, 11)
        ax.set_xticks([])
        ax.set_yticks([])

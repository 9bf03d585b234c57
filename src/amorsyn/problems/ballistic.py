"""The ball-throwing toy of the paper's Fig. 1a: pick a launch angle so the ball lands at a distance.

Without drag the landing distance is ``d(theta) = v^2 sin(2 theta) / gravity``: every reachable
distance below the maximum ``v^2 / gravity`` has two angles, ``theta_1 = asin(d gravity / v^2) / 2``
and ``pi/2 - theta_1``. A supervised goal -> angle regression averages them to ~pi/4 and
overshoots; an encoder trained through a surrogate of d(theta) picks one and hits the target.

The closed form is its own differentiable true simulator (``true_realization_model``, the
:class:`amorsyn.problem.TrueGradients` hook), so ``true-optimization`` runs BFGS through the
physics. The ``drag`` simulator adds quadratic air drag ``-k |v| v`` and integrates the flight
numerically (SciPy's RK45 with a ground-contact event): it is a black box without closed-form
gradients, and declares none.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from ..config import Preset, load_presets
from ..errors import ProblemError
from ..nn.nets import BoxOutput, standardized_mlp
from ..problem.base import AbstractProblem

ANGLE_EPS = 1e-3  # keep samples off the degenerate angles 0 and pi/2


class Ballistic(AbstractProblem):
    """Launch angle (rad) -> landing distance (m) at a fixed launch speed.

    Options:
        speed: launch speed in m/s.
        gravity: in m/s^2.
        simulator: ``"closed-form"`` (no drag) or ``"drag"`` (quadratic drag, integrated).
        drag: drag coefficient k in 1/m for the ``drag`` simulator.
    """

    name = "ballistic"
    design_shape = (1,)
    realization_shape = (1,)
    goal_shape = (1,)
    default_reg_weight = 0.0
    primary_metric = ("mean_abs_error", "min")
    simulators: ClassVar[tuple[str, ...]] = ("closed-form", "drag")
    success_tolerance = 1e-3  # landing within 0.1 % of the goal distance

    presets: ClassVar[dict[str, Preset]] = load_presets(Path(__file__).parent / "presets" / "ballistic.toml")

    def __init__(
        self,
        reg_weight: float | None = None,
        *,
        speed: float = 10.0,
        gravity: float = 9.81,
        simulator: str = "closed-form",
        drag: float = 0.05,
    ):
        if simulator not in self.simulators:
            raise ProblemError(f"ballistic has simulators {', '.join(self.simulators)}, not {simulator!r}")
        if speed <= 0 or gravity <= 0 or drag < 0:
            raise ProblemError("ballistic needs speed > 0, gravity > 0 and drag >= 0")
        super().__init__(reg_weight, speed=float(speed), gravity=float(gravity), simulator=simulator, drag=float(drag))
        self.speed, self.gravity, self.simulator, self.drag = float(speed), float(gravity), simulator, float(drag)

    # ---- data side ------------------------------------------------------------------------------
    def design_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.0]), np.array([math.pi / 2])

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(ANGLE_EPS, math.pi / 2 - ANGLE_EPS, size=(n, 1))

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=np.float64)
        if self.simulator == "closed-form":
            return self.speed**2 * np.sin(2 * theta) / self.gravity
        return np.array([[self._flight_with_drag(float(t))] for t in theta[:, 0]])

    def _flight_with_drag(self, angle: float) -> float:
        from scipy.integrate import solve_ivp

        k, grav = self.drag, self.gravity

        def rhs(_t: float, s: np.ndarray) -> list[float]:
            vx, vy = s[2], s[3]
            speed = math.hypot(vx, vy)
            return [vx, vy, -k * speed * vx, -grav - k * speed * vy]

        def ground(_t: float, s: np.ndarray) -> float:
            return s[1]

        ground.terminal, ground.direction = True, -1
        t_max = 4 * self.speed / grav + 1.0  # longer than the drag-free flight time
        s0 = [0.0, 0.0, self.speed * math.cos(angle), self.speed * math.sin(angle)]
        sol = solve_ivp(rhs, (0.0, t_max), s0, events=ground, rtol=1e-10, atol=1e-12)
        hits = sol.y_events[0]
        # the event at t = 0 (launch from the ground) is excluded by requiring t > 0
        landing = [y for t, y in zip(sol.t_events[0], hits, strict=True) if t > 1e-9]
        if not landing:
            return math.nan  # the flight did not land in time: a recorded failure
        return float(landing[0][0])

    def true_realization_model(self) -> Callable[[Tensor], Tensor] | None:
        """The drag-free landing distance as a torch map (exact gradients by autograd); None for the
        ``drag`` simulator, whose flight is integrated numerically."""
        if self.simulator != "closed-form":
            return None
        speed, gravity = self.speed, self.gravity

        def landing_distance(theta: Tensor) -> Tensor:
            return speed**2 * torch.sin(2 * theta) / gravity  # in the order simulate computes it

        return landing_distance

    def goal(self, theta: np.ndarray, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.asarray(u, dtype=np.float64).copy()

    @property
    def max_distance(self) -> float:
        return self.speed**2 / self.gravity

    def analytic_angles(self, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both drag-free launch angles reaching ``distance`` (NaN where out of range)."""
        ratio = np.asarray(distance, dtype=np.float64) / self.max_distance
        low = 0.5 * np.arcsin(np.where(np.abs(ratio) <= 1, ratio, np.nan))
        return low, math.pi / 2 - low

    # ---- cost side ------------------------------------------------------------------------------
    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        return (u - g).pow(2).sum(1)

    def metrics(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> dict[str, float]:
        # A failed simulation (NaN row) has no landing distance: the errors are over the others,
        # and the core reports the failures beside them.
        ok = self.simulated_rows(u)
        if not ok.any():
            return dict.fromkeys(("mean_abs_error", "max_abs_error", "mean_abs_error_pct_of_range"), math.nan)
        err = np.abs(u[ok] - g[ok])[:, 0]
        return {
            "mean_abs_error": float(err.mean()),
            "max_abs_error": float(err.max()),
            "mean_abs_error_pct_of_range": float(100 * err.mean() / self.max_distance),
        }

    def succeeded(
        self, theta: np.ndarray, u: np.ndarray, g: np.ndarray, *, tolerance: float | None = None
    ) -> np.ndarray:
        """Landing within ``tolerance`` (a fraction, default 0.1 %) of the goal distance, ``(n,)``."""
        tolerance = self.success_tolerance if tolerance is None else float(tolerance)
        ok = self.simulated_rows(u)
        error = np.abs(np.where(ok[:, None], u, 0.0) - g)[:, 0]
        return ok & (error <= tolerance * np.abs(np.asarray(g, dtype=np.float64))[:, 0])

    def initial_design(self, g: Tensor) -> Tensor:
        # pi/4 is the stationary point of d(theta): BFGS would not move. Start on the low branch.
        return torch.full((g.shape[0], 1), math.pi / 8, dtype=g.dtype)

    # ---- models ---------------------------------------------------------------------------------
    def make_surrogate(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        hidden = tuple(architecture.get("hidden", (64, 64)))
        return standardized_mlp(
            (1,),
            (1,),
            hidden,
            activation=nn.Tanh,
            x=None if data is None else data.theta,
            y=None if data is None else data.u,
        )

    def make_encoder(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        hidden = tuple(architecture.get("hidden", (64, 64)))
        low, high = self.design_bounds()
        return standardized_mlp(
            (1,), (1,), hidden, activation=nn.Tanh, output=BoxOutput(low, high), x=None if data is None else data.g
        )

    # ---- plotting -------------------------------------------------------------------------------
    def draw(self, ax: Any, theta: np.ndarray, u: np.ndarray, g: np.ndarray, **style: Any) -> None:
        """The ball's drag-free trajectory for one launch angle and the target distance."""
        angle = float(np.ravel(theta)[0])
        t = np.linspace(0, 2 * self.speed * math.sin(angle) / self.gravity, 100)
        x = self.speed * math.cos(angle) * t
        y = self.speed * math.sin(angle) * t - 0.5 * self.gravity * t**2
        ax.plot(x, y, **style)
        ax.axvline(float(np.ravel(g)[0]), color="k", ls=":", lw=1)

"""The numeric work behind the studio's endpoints: shipped models loaded once, on first use, and
what each endpoint computes. Nothing here knows HTTP; :mod:`.app` runs these functions off the
event loop, at most :data:`WORKERS` at a time.

Models are found by name among the shipped ones (``amorsyn.store.shipped.shipped_names``): a client never
names a file. A model's problem is the one it was trained for with its evaluation options (the
soft robot's paper cost; the printing planner's problem for the fiber encoders, as ``amorsyn plan``
builds it).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...fit.candidates import CandidateEncoder
from ...fit.optimize import clip_to_design_space
from ...judge.evaluation import candidates_method, network_method, success_test
from ...judge.refine import refined_method
from ...judge.verify import synthesize_verified
from ...problem.registry import make_problem
from ...problems.ballistic import Ballistic
from ...problems.soft_robot.mesh import TOP_MIDPOINT, make_mesh
from ...problems.soft_robot.problem import SoftRobot
from ...store.checkpoints import load_companion_surrogate, load_model
from ...store.shipped import SHIPPED, shipped_names
from .fiber import demo_target, plan_points
from .validation import SOFT_ROBOT_AREA, RequestError, soft_robot_goals

WORKERS = 2
"""Requests doing heavy numeric work (simulations, plans, refinement) at once: one per core of the
machine the targets are measured on."""

LIGHT_WORKERS = 2
"""Threads for requests of a millisecond or less (one network pass, the ball's closed form), kept
apart so that they never queue behind simulations."""


@dataclass(frozen=True)
class VerifyBudget:
    """The work one verify request may do: true simulations and seconds for its goal (the seconds
    are checked between true simulations; one BFGS run through the surrogate is not cut short)."""

    simulations: int = 20
    seconds: float = 1.0


@dataclass
class ShippedModel:
    """A shipped encoder ready to answer: its synthesizer, its problem and (loaded when needed) its surrogate."""

    name: str
    problem_name: str
    problem: Any
    synthesize: Callable[[np.ndarray], np.ndarray]
    directory: Any
    encoder: Any = None
    surrogate: Any = None
    refined: dict[int, Callable[[np.ndarray], np.ndarray]] = field(default_factory=dict)


def limit_threads() -> None:
    """One BLAS and PyTorch thread: requests run side by side on threads of their own."""
    import numpy  # noqa: F401 - loaded first, so that threadpool_limits reaches NumPy's BLAS
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(1)


class Engine:
    """The studio's shipped models (loaded lazily, thread-safe) and its computations."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._models: dict[str, ShippedModel] = {}
        self._names: list[str] | None = None
        self.ready = threading.Event()

    # ---- models -----------------------------------------------------------------------------------
    def model_names(self) -> list[str]:
        """The shipped models' names, read from the package once (every request checks a name)."""

        if self._names is None:
            self._names = shipped_names()
        return self._names

    def model(self, name: str) -> ShippedModel:
        """The shipped model ``name`` (a :class:`RequestError` 404 for any other name)."""
        names = self.model_names()
        if name not in names:
            raise RequestError(f"unknown model {name!r}; shipped: {', '.join(names)}", 404)
        with self._lock:
            if name not in self._models:
                self._models[name] = self._load(name)
            return self._models[name]

    def _load(self, name: str) -> ShippedModel:
        from ..printing.plan import load_planner

        directory = SHIPPED / name / "encoder"
        model, _, meta = load_model(directory, role=("encoder", "direct-learning"))
        if meta["problem"] == "extruder-path":
            synthesize, problem, _ = load_planner(str(meta["problem_config"]["material"]), directory)
            return ShippedModel(name, meta["problem"], problem, synthesize, directory)
        problem = make_problem(meta["problem"])  # evaluation options: the problem's defaults
        if isinstance(problem, SoftRobot):  # the compiled FEM: the same realizations to 1e-10
            problem.fem_solver = "compiled"
        entry = ShippedModel(name, meta["problem"], problem, network_method(model), directory, encoder=model)
        if isinstance(model, CandidateEncoder):
            entry.surrogate = load_companion_surrogate(directory, problem)
            entry.synthesize = candidates_method(problem, model, entry.surrogate)
        return entry

    def refined(self, entry: ShippedModel, steps: int) -> Callable[[np.ndarray], np.ndarray]:
        """The model's designs refined by ``steps`` BFGS steps through its companion surrogate."""

        if steps == 0:
            return entry.synthesize
        surrogate = self.surrogate(entry)
        with self._lock:
            if steps not in entry.refined:
                entry.refined[steps] = refined_method(entry.problem, entry.synthesize, surrogate, steps)
            return entry.refined[steps]

    def surrogate(self, entry: ShippedModel) -> Any:
        """The model's companion surrogate, loaded on first use."""

        with self._lock:
            if entry.surrogate is None:
                entry.surrogate = load_companion_surrogate(entry.directory, entry.problem)
            return entry.surrogate

    def describe(self) -> list[dict[str, Any]]:
        """Every shipped model: name, problem and shapes (``GET /api/models``)."""
        out = []
        for name in self.model_names():
            entry = self.model(name)
            p = entry.problem
            bounds = p.design_bounds()
            out.append(
                {
                    "name": name,
                    "problem": entry.problem_name,
                    "goal_shape": list(p.goal_shape),
                    "design_shape": list(p.design_shape),
                    "realization_shape": list(p.realization_shape),
                    "design_bounds": None if bounds is None else [float(np.min(bounds[0])), float(np.max(bounds[1]))],
                }
            )
        return out

    def warm_up(self) -> None:
        """Load every shipped model and run each kind of request once (imports, compiled kernels)."""
        limit_threads()
        for name in self.model_names():
            self.model(name)
        for mode in ("encoder", "verify"):
            self.soft_robot(np.array([3.0, 8.0]), np.array([-3.0, 4.0]), mode, 0)

        plan_points(self.model("extruder-path-carbon-fiber"), demo_target(), "mm")
        self.ready.set()

    # ---- generic endpoints --------------------------------------------------------------------------
    def synthesize(self, name: str, goals: np.ndarray, refine_steps: int) -> dict[str, Any]:

        entry = self.model(name)
        goals = check(entry.problem.check_goals, goals)
        if entry.problem_name == "soft-robot":
            soft_robot_goals(goals)
        synthesize = self.refined(entry, refine_steps)
        t0 = time.perf_counter()
        designs = clip_to_design_space(entry.problem, synthesize(goals))
        return {"model": name, "designs": designs.tolist(), "seconds": time.perf_counter() - t0}

    def simulate(self, name: str, designs: np.ndarray) -> dict[str, Any]:
        entry = self.model(name)
        designs = check(entry.problem.check_designs, designs)
        t0 = time.perf_counter()
        u = true_realizations(entry.problem, designs)
        solved: list[bool] = [bool(np.isfinite(row).all()) for row in u]
        return {
            "model": name,
            "problem": entry.problem_name,
            "realizations": [row.tolist() if ok else None for row, ok in zip(u, solved, strict=True)],
            "failed": solved.count(False),
            "seconds": time.perf_counter() - t0,
        }

    # ---- tabs ---------------------------------------------------------------------------------------
    def soft_robot(
        self,
        target: np.ndarray,
        obstacle: np.ndarray,
        mode: str,
        refine_steps: int,
        model: str = "soft-robot",
        budget: VerifyBudget | None = None,
    ) -> dict[str, Any]:
        """One drag of the soft-robot tab: the design for (target, obstacle) and its FEM realization;
        in mode ``verify`` the verified design of the ladder (:meth:`verify`) within ``budget``."""
        entry = self.model(model)
        if entry.problem_name != "soft-robot":
            raise RequestError(f"model {model!r} is a model of {entry.problem_name}, not of the soft robot")
        problem = entry.problem
        g = np.concatenate([target, obstacle])[None]
        answer: dict[str, Any] = {"model": model, "mode": mode, "refine_steps": refine_steps if mode == "refine" else 0}
        t0 = time.perf_counter()
        if mode == "verify":  # the ladder synthesizes and simulates in turn: one figure for both
            theta, u, answer["verification"] = self.verify(entry, g, budget or VerifyBudget())
            seconds = {"synthesize": None, "simulate": None, "verify": time.perf_counter() - t0}
        else:
            synthesize = self.refined(entry, refine_steps if mode == "refine" else 0)
            theta = np.clip(synthesize(g), *problem.design_bounds())
            t1 = time.perf_counter()
            u = true_realizations(problem, theta)
            seconds = {"synthesize": t1 - t0, "simulate": time.perf_counter() - t1}

        solved = bool(np.isfinite(u).all())
        passed = success_test(problem, theta, u, g)
        clearance = float(problem.clearance(u, g)[0]) if solved else math.nan
        tip = float(np.linalg.norm(u[0, TOP_MIDPOINT] - g[0, :2])) if solved else math.nan
        answer.update(
            design=theta[0].tolist(),
            realization=u[0].tolist() if solved else None,
            solved=solved,
            # the problem's own success test, the one verification and `synthesize --verify` use
            success=bool(passed is not None and passed[0]),
            # the paper's criterion: collision-free, wherever the tip is
            clear=bool(solved and clearance >= problem.obstacle_radius),
            clearance=clearance if solved else None,
            tip_distance=tip if solved else None,
            tip_tolerance=problem.success_tolerance,
            obstacle_radius=problem.obstacle_radius,
            seconds={**seconds, "total": time.perf_counter() - t0},
        )
        return answer

    def verify(
        self, entry: ShippedModel, g: np.ndarray, budget: VerifyBudget
    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """Verified synthesis of goal ``g`` ``(1, 4)``: the encoder's design checked by the true
        simulator and, when it fails, the ladder's rungs (the problem's defaults) until one passes or
        the budget ends. Returns the best verified design, its realization and the verdict."""

        result = synthesize_verified(
            entry.problem,
            entry.encoder,
            g,
            surrogate=self.surrogate(entry),
            budget_sims=budget.simulations,
            budget_seconds=budget.seconds,
        )
        encoder = result.records[0]
        verdict = {
            "method": "verified-synthesis",
            "verdict": "passed" if result.passed[0] else "failed",
            "rung": result.rung[0],
            "stopped": result.stopped[0],
            "encoder_verdict": "passed" if encoder.passed else "failed",
            "true_cost": _finite(result.true_cost[0]),
            "tip_tolerance": result.tolerance,
            "simulations": int(result.simulations[0]),
            "seconds": float(result.seconds[0]),
            "budget": {"simulations": budget.simulations, "seconds": budget.seconds},
            "ladder": [
                {"rung": r.rung, "passed": bool(r.passed), "simulations": r.simulations, "seconds": r.seconds}
                for r in result.records
                if r.tried
            ],
        }
        return result.theta, result.u, verdict

    def soft_robot_mesh(self) -> dict[str, Any]:

        mesh = make_mesh()
        return {
            "rest": mesh.vertices.tolist(),
            "triangles": mesh.triangles.tolist(),
            "tip": TOP_MIDPOINT,
            "area": [list(corner) for corner in SOFT_ROBOT_AREA],
        }

    def ballistic(self, distance: float) -> dict[str, Any]:
        """Both launch angles of the ball toy landing at ``distance`` and their drag-free flights."""

        problem = Ballistic()
        if not 0 < distance <= problem.max_distance:
            raise RequestError(f"distance must lie in (0, {problem.max_distance:.4g}] m, got {distance:g}")
        t0 = time.perf_counter()
        low, high = problem.analytic_angles(np.array([distance]))
        angles = np.array([low[0], high[0]])
        landing = problem.simulate(angles[:, None])[:, 0]
        flights = []
        for angle in angles:
            duration = 2 * problem.speed * math.sin(angle) / problem.gravity
            t = np.linspace(0.0, duration, 61)
            x = problem.speed * math.cos(angle) * t
            y = problem.speed * math.sin(angle) * t - 0.5 * problem.gravity * t**2
            flights.append(np.stack([x, np.maximum(y, 0.0)], 1).tolist())
        return {
            "distance": distance,
            "angles": angles.tolist(),
            "angles_deg": np.degrees(angles).tolist(),
            "landing": landing.tolist(),
            "trajectories": flights,
            "max_distance": problem.max_distance,
            "speed": problem.speed,
            "seconds": time.perf_counter() - t0,
        }


def true_realizations(problem: Any, designs: np.ndarray) -> np.ndarray:
    """``problem.simulate(designs)`` in PyTorch's inference mode: the same numbers, and the FEM's
    many small tensor operations skip the autograd bookkeeping (about a sixth of a solve)."""
    import torch

    with torch.inference_mode():
        return np.asarray(problem.simulate(designs), dtype=np.float64)


def check(checker: Callable[[np.ndarray], np.ndarray], values: np.ndarray) -> np.ndarray:
    """A problem's own check of goals or designs, its error as a 422."""
    try:
        return checker(values)
    except ValueError as e:
        raise RequestError(str(e).splitlines()[0]) from None


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None

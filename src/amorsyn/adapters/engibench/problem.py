"""An EngiBench problem as a conditioned amorsyn problem (:class:`amorsyn.problem.Conditioned`).

EngiBench's ``Problem`` has a design space, conditions, objectives, ``simulate(design, config)``,
``check_constraints`` and a per-condition optimizer ``optimize(start, config)``. Here:

* design space -> ``design_bounds`` and ``design_shape``; conditions -> the goal (the goal *is*
  the conditions, one float each, a flag as 0/1) and what the simulator is conditioned on;
* objectives -> the realization ``u``; the cost is the objective (its log for a positive one
  spanning decades, ``log_objective``) plus a penalty on the constraint violations the problem
  can write differentiably (``constraint_penalty``; Beams2D: its volume fraction);
* ``simulate`` -> the true simulator, one design at a time, the engine reset before each (its
  state caches the conditions it was first called with);
* ``optimize`` -> the data (:class:`amorsyn.problem.SimulatedSamples`: each optimizer run gives a
  design and objective every ``history_stride`` iterations of its history, and its last) and the
  reference method (``optimizer_designs``, which ``benchmarks/engibench_beams2d.py`` compares
  against; not a reproduce row, whose rows are timed by repeated calls).

The networks are built from a preset's ``architecture`` table by :mod:`.networks`.
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from ...config import Preset, load_presets
from ...errors import ProblemError
from ...nn.convnets import GoalFeatures
from ...problem.base import AbstractProblem
from ...progress import progress as bar
from . import beams2d_fem, networks
from .beams2d_load import LoadFeatures, LoadMaps


class EngiBenchProblem(AbstractProblem):
    """Base of the adapted EngiBench problems; a subclass names its engine and condition ranges.

    Class attributes of a subclass:
        engine_reference: ``module:Class`` of the EngiBench problem.
        default_condition_ranges: condition name -> (low, high) where goals are drawn (low ==
            high fixes it; a flag's (0, 1) draws it half the time).
        log_objective: the cost takes the log of the (positive) objective.
    """

    engine_reference: ClassVar[str]
    default_condition_ranges: ClassVar[dict[str, tuple[float, float]]]
    log_objective: ClassVar[bool] = False
    primary_metric = ("median_objective", "min")
    default_reg_weight = 0.0

    def __init__(
        self,
        reg_weight: float | None = None,
        *,
        max_iter: int | None = None,
        history_stride: int = 5,
        condition_ranges: dict[str, Any] | None = None,
        penalty_weight: float = 1e4,
        engine_seed: int = 0,
    ):
        ranges = {
            k: (float(a), float(b))
            for k, (a, b) in {**self.default_condition_ranges, **(condition_ranges or {})}.items()
        }
        options: dict[str, Any] = {"history_stride": int(history_stride), "penalty_weight": float(penalty_weight)}
        options.update(engine_seed=int(engine_seed), condition_ranges={k: list(v) for k, v in ranges.items()})
        if max_iter is not None:
            options["max_iter"] = int(max_iter)
        super().__init__(reg_weight, **options)
        if history_stride < 1:
            raise ProblemError(f"history_stride must be >= 1, got {history_stride}")
        self.max_iter, self.history_stride = max_iter, int(history_stride)
        self.penalty_weight, self.engine_seed = float(penalty_weight), int(engine_seed)
        self._engine: Any = None
        engine = self.engine
        # the scalar conditions are the goal; an array one (a load map) stays at EngiBench's default
        self.condition_names = tuple(
            f.name for f in dataclasses.fields(engine.conditions) if np.ndim(getattr(engine.conditions, f.name)) == 0
        )
        self.flags = tuple(isinstance(getattr(engine.conditions, n), bool) for n in self.condition_names)
        unknown = sorted(set(ranges) - set(self.condition_names))
        if unknown:
            raise ProblemError(f"{self.name} has no conditions {unknown} (has: {', '.join(self.condition_names)})")
        defaults = {n: float(getattr(engine.conditions, n)) for n in self.condition_names}
        self.ranges = np.array([ranges.get(n, (defaults[n], defaults[n])) for n in self.condition_names])
        self.design_shape = tuple(int(s) for s in engine.design_space.shape)
        self.realization_shape = (len(engine.objectives),)
        self.goal_shape = (len(self.condition_names),)
        self.condition_dim = len(self.condition_names)
        self.signs = np.array([1.0 if d.name == "MINIMIZE" else -1.0 for _, d in engine.objectives])

    # ---- the engine: built lazily in each process (it is not sent to workers) -------------------
    @property
    def engine(self) -> Any:
        if self._engine is None:
            module, _, attr = self.engine_reference.partition(":")
            cls = getattr(importlib.import_module(module), attr)
            self._engine = cls(seed=self.engine_seed)
        return self._engine

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_engine": None}

    def engine_config(self, conditions: np.ndarray) -> dict[str, Any]:
        """EngiBench's config dict of one condition vector."""
        return {
            n: bool(v > 0.5) if flag else float(v)
            for n, flag, v in zip(self.condition_names, self.flags, conditions, strict=True)
        }

    # ---- data side ------------------------------------------------------------------------------
    def design_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        space = self.engine.design_space
        return np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Uniform random designs in the box (the data come from the optimizer; these seed the
        verified ladder's extra starts and the checks of the sampler)."""
        low, high = self.design_bounds()
        return rng.uniform(low, high, size=(n, *self.design_shape))

    def sample_conditions(self, n: int, rng: np.random.Generator) -> np.ndarray:
        low, high = self.ranges[:, 0], self.ranges[:, 1]
        c = low + (high - low) * rng.random((n, self.condition_dim))
        flags = np.array(self.flags)
        c[:, flags] = np.round(c[:, flags])
        return c

    def conditions(self, g: Any) -> Any:
        return g[:, : self.condition_dim]

    def condition_errors(self, conditions: np.ndarray) -> list[str]:
        """EngiBench's own constraints on its conditions (:class:`amorsyn.problem.BoundedConditions`):
        per row, its violations that are errors (its warnings, such as a volume fraction outside
        [0.1, 0.9], pass)."""
        from engibench.constraint import Criticality, check_field_constraints

        out = []
        for c in np.asarray(conditions, dtype=np.float64):
            causes = [
                f"{n} is {v:g}, not 0 or 1"
                for n, f, v in zip(self.condition_names, self.flags, c, strict=True)
                if f and v not in (0, 1)
            ]
            violations = check_field_constraints(type(self.engine).Conditions(**self.engine_config(c)))
            causes += [v.cause for v in violations.by_criticality(Criticality.Error).violations]
            out.append("; ".join(causes))
        return out

    def simulate(self, theta: np.ndarray, conditions: np.ndarray | None = None) -> np.ndarray:
        if conditions is None:
            raise ProblemError(f"{self.name} simulates under conditions: give the designs' goals")
        out = np.full((len(theta), *self.realization_shape), np.nan)
        for i, (design, c) in enumerate(zip(np.asarray(theta, dtype=np.float64), np.asarray(conditions), strict=True)):
            self.engine.reset(self.engine_seed)
            out[i] = np.asarray(self.engine.simulate(design, config=self.engine_config(c)), dtype=np.float64)
        return self.failed_as_nan(out)

    def true_realization_model(self) -> Any:
        """A differentiable ``(theta, c) -> u`` of the engine's simulator, or None (the default:
        EngiBench declares no gradients; a subclass with an adjoint supplies one)."""
        return None

    def surrogate_space(self, u: Tensor) -> Tensor:
        """Where the surrogate's squared error is taken: the log of a positive objective spanning
        decades (a fit on raw compliances is ruled by the largest ones and is wrong by orders of
        magnitude on stiff designs), the objective itself otherwise."""
        return u.clamp_min(1e-12).log() if self.log_objective else u

    def failed_as_nan(self, u: np.ndarray) -> np.ndarray:
        """Objectives with NaN rows where a positive objective came out zero or negative (a
        degenerate solve: Beams2D's history holds a few zero compliances), so they count as failed."""
        u = np.array(u, dtype=np.float64)
        if self.log_objective:
            u[np.any(u <= 0, axis=1)] = np.nan
        return u

    def goal(self, theta: np.ndarray, u: np.ndarray, rng: np.random.Generator, conditions: Any = None) -> np.ndarray:
        if conditions is None:
            raise ProblemError(f"{self.name}'s goals are its conditions: give them")
        return np.array(conditions, dtype=np.float64)

    def history_design(self, step: Any) -> np.ndarray | None:
        """The design an optimizer history step holds, in the design space's shape (None: none)."""
        design = getattr(step, "design", None)
        return None if design is None else np.asarray(design, dtype=np.float64).reshape(self.design_shape)

    def optimize_one(
        self, conditions: np.ndarray, start: np.ndarray | None = None, max_iter: int | None = None
    ) -> tuple[np.ndarray, list[Any]]:
        """EngiBench's optimizer for one condition vector: (design, history). ``start``: EngiBench's
        warm start from that design; ``max_iter``: its iteration limit (default: the problem's)."""
        self.engine.reset(self.engine_seed)
        config = self.engine_config(conditions)
        max_iter = self.max_iter if max_iter is None else max_iter
        if max_iter is not None:  # an optimizer setting, read from optimize's config only
            config["max_iter"] = max_iter
        design, history = self.engine.optimize(start, config=config)
        return np.asarray(design, dtype=np.float64).reshape(self.design_shape), list(history)

    def simulated_samples(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Optimizer runs on conditions drawn from ``rng`` until ``n`` (design, objective) pairs:
        every ``history_stride``-th step of each history and its last."""
        theta, u, c, total = [], [], [], 0
        low, high = self.design_bounds()
        while total < n:
            condition = self.sample_conditions(1, rng)[0]
            final, history = self.optimize_one(condition)
            steps = [s for k, s in enumerate(history) if k % self.history_stride == 0 or k == len(history) - 1]
            designs = [self.history_design(s) for s in steps]
            if any(d is None for d in designs) or not steps:  # no designs in the history: the result alone
                theta.append(final[None])
                u.append(self.simulate(final[None], condition[None]))
            else:
                theta.append(np.clip(np.stack([d for d in designs if d is not None]), low, high))
                u.append(np.stack([np.asarray(s.obj_values, dtype=np.float64).reshape(-1) for s in steps]))
            c.append(np.repeat(condition[None], len(theta[-1]), axis=0))
            total += len(theta[-1])
        return np.concatenate(theta)[:n], self.failed_as_nan(np.concatenate(u)[:n]), np.concatenate(c)[:n]

    def optimizer_designs(self, g: np.ndarray, max_iter: int | None = None, *, progress: bool = False) -> np.ndarray:
        """The reference method: EngiBench's optimizer run for each goal's conditions (``max_iter``:
        its iteration limit, default the problem's). ``progress``: a progress bar over the goals."""
        conditions = np.asarray(self.conditions(np.asarray(g)))
        steps = bar(conditions, desc="EngiBench optimizer", unit="condition", disable=not progress)
        return np.stack([self.optimize_one(c, max_iter=max_iter)[0] for c in steps])

    warm_start_solves: ClassVar[int] = 0
    """True simulations EngiBench's ``optimize`` spends on a warm start before its first recorded
    step (each recorded step is one simulation)."""

    def warm_optimized(
        self, theta: np.ndarray, g: np.ndarray, simulations: int, *, progress: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """EngiBench's optimizer warm-started from each design, stopped after at most ``simulations``
        true simulations (its warm start's and one per iteration); (designs, simulations each used:
        fewer where it converged first). ``progress``: a progress bar over the designs."""
        iterations = simulations - self.warm_start_solves
        if iterations < 1:
            raise ProblemError(
                f"{self.name}'s warm-started optimizer needs at least {self.warm_start_solves + 1} simulations"
            )
        low, high = self.design_bounds()
        out, used = [], []
        pairs = zip(np.asarray(theta, dtype=np.float64), np.asarray(self.conditions(g)), strict=True)
        for design, c in bar(
            pairs, total=len(theta), desc="warm-started optimizer", unit="design", disable=not progress
        ):
            final, history = self.optimize_one(c, start=np.clip(design, low, high), max_iter=iterations)
            out.append(final)
            used.append(len(history) + self.warm_start_solves)
        return np.stack(out), np.array(used, dtype=np.float64)

    # ---- cost side ------------------------------------------------------------------------------
    def constraint_penalty(self, theta: Tensor, g: Tensor) -> Tensor:
        """Differentiable violation of the problem's constraints, ``(n,)`` (none by default)."""
        return theta.new_zeros(theta.shape[0])

    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        signs = torch.as_tensor(self.signs, dtype=u.dtype, device=u.device)
        objective = u.clamp_min(1e-12).log() if self.log_objective else u
        return (signs * objective).sum(1) + self.penalty_weight * self.constraint_penalty(theta, g)

    def training_goals(
        self, theta: Tensor, u: Tensor, g: Tensor, generator: torch.Generator, *, supervised: bool
    ) -> Tensor:
        """The encoder sees fresh conditions every step, drawn as the data's are (direct-learning
        keeps the stored ones, which its designs were optimized for)."""
        if supervised:
            return g
        ranges = torch.as_tensor(self.ranges, dtype=g.dtype)
        drawn = ranges[:, 0] + (ranges[:, 1] - ranges[:, 0]) * torch.rand(g.shape, generator=generator, dtype=g.dtype)
        flags = torch.as_tensor(self.flags)
        drawn[:, flags] = drawn[:, flags].round()
        return drawn.to(g.device)

    # ---- evaluation -----------------------------------------------------------------------------
    def violations(self, theta: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Which designs EngiBench's ``check_constraints`` refuses under their goals' conditions, ``(n,)``."""
        c = np.asarray(self.conditions(np.asarray(g, dtype=np.float64)))
        return np.array(
            [
                bool(self.engine.check_constraints(d, config=self.engine_config(ci)))
                for d, ci in zip(theta, c, strict=True)
            ]
        )

    def metrics(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> dict[str, float]:
        ok = self.simulated_rows(u)
        objective = np.asarray(u, dtype=np.float64)[ok, 0]
        violated = ~ok | self.violations(np.asarray(theta, dtype=np.float64), g)
        nan = float("nan")
        return {
            "median_objective": float(np.median(objective)) if ok.any() else nan,
            "mean_objective": float(objective.mean()) if ok.any() else nan,
            "violation_rate": float(violated.mean()),
        }

    def succeeded(
        self, theta: np.ndarray, u: np.ndarray, g: np.ndarray, *, tolerance: float | None = None
    ) -> np.ndarray:
        """A design works when it was simulated and meets EngiBench's constraints (``tolerance`` unused:
        the objective has no target to be within)."""
        return self.simulated_rows(u) & ~self.violations(np.asarray(theta, dtype=np.float64), g)

    def goal_key(self, g: np.ndarray) -> np.ndarray:
        return np.asarray(self.conditions(np.asarray(g)), dtype=np.float64)

    # ---- models ---------------------------------------------------------------------------------
    def make_surrogate(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        user, arch = networks.factory(architecture)
        return user(self, data, **arch) if user is not None else networks.surrogate(self, data, arch)

    def make_encoder(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        user, arch = networks.factory(architecture)
        return user(self, data, **arch) if user is not None else networks.encoder(self, data, arch)

    def goal_features(self, name: str | None) -> GoalFeatures | None:
        """The decoder's known function of the conditions named by ``architecture.features``
        (none by default; Beams2D has ``"load"``)."""
        if name is None:
            return None
        raise ProblemError(f"{self.name}: no goal features named {name!r}")

    def surrogate_inputs(self, arch: dict[str, Any]) -> dict[str, nn.Module]:
        """A surrogate's ``condition_features`` (:class:`ConvSurrogate`): the goal features ``arch`` names."""
        features = self.goal_features(arch.get("features"))
        return {} if features is None else {"condition_features": features}

    def draw(self, ax: Any, theta: np.ndarray, u: np.ndarray, g: np.ndarray, **style: Any) -> None:
        """The design as an image, its objective and conditions in the title."""
        ax.imshow(np.asarray(theta).reshape(self.design_shape[0], -1), cmap="Greys", vmin=0, vmax=1)
        named = ", ".join(f"{n}={v:.3g}" for n, v in zip(self.condition_names, np.ravel(g), strict=True))
        ax.set_title(f"{float(np.ravel(u)[0]):.4g}\n{named}", fontsize=6)
        ax.set_axis_off()


class Beams2D(EngiBenchProblem):
    """EngiBench Beams2D: 50 x 100 densities of an MBB half-beam -> compliance, given volfrac, rmin, forcedist."""

    name = "engibench:beams2d"
    # v1: v0 with a warm start that can regrow a density at 0 (its start is mixed with 1e-4 of the
    # volume fraction); simulate, check_constraints and the optimizer's own start are v0's
    engine_reference = "engibench.problems.beams2d.v1:Beams2D"
    # overhang_constraint stays off: it changes the optimizer only, not simulate or check_constraints,
    # so no cost could tell an overhang-free design from another
    default_condition_ranges: ClassVar[dict[str, tuple[float, float]]] = {
        "volfrac": (0.15, 0.5),
        "rmin": (1.5, 4.0),
        "forcedist": (0.0, 1.0),
        "overhang_constraint": (0.0, 0.0),
    }
    log_objective = True
    presets: ClassVar[dict[str, Preset]] = load_presets(Path(__file__).parent / "presets.toml")

    # v1's warm start goes straight into its loop, whose first step solves the start
    warm_start_solves: ClassVar[int] = 0
    VOLUME_MARGIN: ClassVar[float] = 0.005
    """Half EngiBench's volume-fraction tolerance (0.01): the penalty starts inside it."""

    def history_design(self, step: Any) -> np.ndarray | None:
        design = getattr(step, "design", None)
        if design is None:
            return None
        height, width = self.design_shape  # EngiBench's flat order is column-major (x, y)
        return np.asarray(design, dtype=np.float64).reshape(width, height).T

    def simulate(self, theta: np.ndarray, conditions: np.ndarray | None = None) -> np.ndarray:
        """EngiBench's compliance of each design (:mod:`.beams2d_fem`: its own solve, without
        rebuilding the optimizer's filter for every design)."""
        if conditions is None:
            raise ProblemError(f"{self.name} simulates under conditions: give the designs' goals")
        forcedist = np.asarray(conditions, dtype=np.float64)[:, self.condition_names.index("forcedist")]
        config = self.engine.simulate_config
        out = np.array(
            [
                [beams2d_fem.compliance_and_gradient(d, f, config)[0]]
                for d, f in zip(np.asarray(theta, dtype=np.float64), forcedist, strict=True)
            ]
        )
        return self.failed_as_nan(out.reshape(len(theta), *self.realization_shape))

    def initial_design(self, g: Tensor) -> Tensor:
        """Where per-goal optimization starts: every density at the goal's volume fraction, as
        EngiBench's optimizer starts (the box's centre, 0.5, is off the volume constraint)."""
        volfrac = g[:, self.condition_names.index("volfrac")]
        return volfrac[:, None, None].expand(g.shape[0], *self.design_shape).clone()

    def true_realization_model(self) -> Any:
        """The compliance with its adjoint gradient (:func:`.beams2d_fem.compliance`)."""
        column, config = self.condition_names.index("forcedist"), self.engine.simulate_config
        return lambda theta, c: beams2d_fem.compliance(theta, c[:, column], config)

    def goal_features(self, name: str | None) -> GoalFeatures | None:
        """``"load"``: the node and direction EngiBench's load index picks (:mod:`.beams2d_load`)."""
        if name != "load":
            return super().goal_features(name)
        at, (nely, nelx) = self.condition_names.index("forcedist"), self.design_shape
        return LoadFeatures(self.goal_shape[0], at, nelx, nely)

    def surrogate_inputs(self, arch: dict[str, Any]) -> dict[str, nn.Module]:
        """With ``features = "load"`` also the elements at the load as image channels (:class:`.LoadMaps`)."""
        maps = {"condition_maps": LoadMaps(self.condition_names.index("forcedist"), *self.design_shape[::-1])}
        return {**super().surrogate_inputs(arch), **(maps if arch.get("features") == "load" else {})}

    def constraint_penalty(self, theta: Tensor, g: Tensor) -> Tensor:
        volfrac = g[:, self.condition_names.index("volfrac")]
        # of the design as simulated and checked (clipped into the box): a pixel below 0 buys no volume
        excess = (theta.clamp(0.0, 1.0).flatten(1).mean(1) - volfrac).abs() - self.VOLUME_MARGIN
        return torch.relu(excess).pow(2)


class Beams2DV0(Beams2D):
    """EngiBench Beams2D v0: as engibench:beams2d, but its optimizer's warm start keeps a density at 0 at 0."""

    name = "engibench:beams2d-v0"
    engine_reference = "engibench.problems.beams2d.v0:Beams2D"
    # v0's warm start solves the start once, then its loop solves the same design again
    warm_start_solves: ClassVar[int] = 1

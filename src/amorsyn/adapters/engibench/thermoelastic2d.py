"""EngiBench ThermoElastic2D as an amorsyn problem (``pip install amorsyn[engibench]``).

EngiBench's problem: 64 x 64 densities of a plate, clamped at three nodes of its left edge,
loaded at a node of its bottom right and cooled by a heat sink on its left edge; ``simulate``
gives its structural compliance, its thermal compliance and its volume-fraction error
``|mean(x) - volfrac|``, and ``optimize`` runs MMA on ``weight * structural + (1 - weight) *
thermal`` under ``mean(x) <= volfrac``. Here:

* the goal is its scalar conditions (volfrac, rmin, weight); the load, support and heat-sink maps
  stay at EngiBench's defaults. ``rmin`` is fixed at its default: EngiBench's optimizer filters
  with a radius of 1.1 whatever ``rmin`` says, so no design could answer to it;
* the realization is the two compliances; the volume-fraction error is exact from the design,
  so it is the cost's penalty and the judge's constraint rather than something to learn;
* the cost is the log of the optimizer's weighted compliance (it spans decades over the
  conditions) plus a penalty once the volume fraction is off by more than half the 0.01 the judge allows;
* the design box's floor is EngiBench's optimizer's (1e-3): a density of 0 makes the stiffness
  singular and ``simulate`` returns NaN;
* no true gradient: EngiBench computes its sensitivities only inside ``optimize``'s loop, of the
  weighted sum and for the MMA step, with no call to get them for a given design.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
from pathlib import Path
from typing import Any, ClassVar
from unittest import mock

import numpy as np
import torch
from torch import Tensor

from ...config import Preset, load_presets
from ...errors import ProblemError
from .problem import EngiBenchProblem


@dataclasses.dataclass(frozen=True)
class Step:
    """One iteration of EngiBench's optimizer: the design it solved and that design's compliances."""

    design: np.ndarray
    obj_values: np.ndarray
    step: int


class ThermoElastic2D(EngiBenchProblem):
    """EngiBench ThermoElastic2D: 64 x 64 densities -> structural and thermal compliance, given volfrac, weight."""

    name = "engibench:thermoelastic2d"
    engine_reference = "engibench.problems.thermoelastic2d.v0:ThermoElastic2D"
    # volfrac and weight as EngiBench's thermoelastic_2d dataset draws them (0.2-0.4, 0-1);
    # rmin at its default (the optimizer ignores it)
    default_condition_ranges: ClassVar[dict[str, tuple[float, float]]] = {
        "volfrac": (0.2, 0.4),
        "rmin": (1.1, 1.1),
        "weight": (0.0, 1.0),
    }
    log_objective = True
    presets: ClassVar[dict[str, Preset]] = load_presets(Path(__file__).parent / "thermoelastic2d.toml")
    warm_start_solves: ClassVar[int] = 0  # a warm start goes straight into the loop, which solves it first
    DENSITY_FLOOR: ClassVar[float] = 1e-3
    """EngiBench's optimizer's lowest density (``xmin``): below it the stiffness goes singular."""
    VOLUME_TOLERANCE: ClassVar[float] = 0.01
    """The volume-fraction error a design may have (EngiBench's Beams2D's tolerance; ThermoElastic2D
    declares none, and its optimizer's designs are within 1e-4)."""

    def __init__(self, reg_weight: float | None = None, **options: Any):
        super().__init__(reg_weight, **options)
        self.realization_shape = (2,)  # structural, thermal; the volume error is the design's own
        self.signs = self.signs[:2]
        self._volfrac, self._weight = (self.condition_names.index(n) for n in ("volfrac", "weight"))

    # ---- the true simulator and its judge -------------------------------------------------------
    def design_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low, high = super().design_bounds()
        return np.maximum(low, self.DENSITY_FLOOR), high

    def simulate(self, theta: np.ndarray, conditions: np.ndarray | None = None) -> np.ndarray:
        """EngiBench's ``simulate``: its structural and thermal compliance of each design."""
        return self.failed_as_nan(self.simulate_all(theta, conditions)[:, :2])

    def simulate_all(self, theta: np.ndarray, conditions: np.ndarray | None) -> np.ndarray:
        """EngiBench's three objectives of each design, ``(n, 3)`` (the last: the volume error)."""
        if conditions is None:
            raise ProblemError(f"{self.name} simulates under conditions: give the designs' goals")
        out = np.full((len(theta), 3), np.nan)
        for i, (design, c) in enumerate(zip(np.asarray(theta, dtype=np.float64), np.asarray(conditions), strict=True)):
            self.engine.reset(self.engine_seed)
            out[i] = np.asarray(self.engine.simulate(design, config=self.engine_config(c)), dtype=np.float64)
        return out

    def check_constraints(self, design: np.ndarray, conditions: np.ndarray) -> list[str]:
        """EngiBench's ``check_constraints`` of one design (as its design space's float32): the
        causes of its violations. EngiBench 0.2.0's own call raises a TypeError on this problem
        (its Config's ``rmin_bound`` asks for ``nelx, nely``, class variables its check cannot
        see); then the same three checks run one by one: the conditions' fields, ``rmin_bound``
        given ``nelx, nely``, and the design in the design space."""
        from engibench.constraint import check_field_constraints

        engine, config = self.engine, self.engine_config(conditions)
        design = np.asarray(design, dtype=engine.design_space.dtype)
        try:
            return [v.cause for v in engine.check_constraints(design, config=config).violations]
        except TypeError as e:
            if "nelx" not in str(e):
                raise
        Config = type(engine).Config
        causes = [v.cause for v in check_field_constraints(type(engine).Conditions(**config)).violations]
        violation = Config.rmin_bound.check_dict({**config, "nelx": Config.nelx, "nely": Config.nely})
        causes += [] if violation is None else [violation.cause]
        if not engine.design_space.contains(design):
            causes.append("design ∉ design_space")
        return causes

    def volume_error(self, theta: np.ndarray, g: np.ndarray) -> np.ndarray:
        """``|mean(x) - volfrac|`` of each design, as EngiBench's ``simulate`` computes it."""
        volfrac = np.asarray(self.conditions(np.asarray(g)), dtype=np.float64)[:, self._volfrac]
        return np.abs(np.asarray(theta, dtype=np.float64).reshape(len(volfrac), -1).mean(1) - volfrac)

    def violations(self, theta: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Designs EngiBench's ``check_constraints`` refuses or whose volume fraction is off by
        more than ``VOLUME_TOLERANCE``, ``(n,)``."""
        c = np.asarray(self.conditions(np.asarray(g, dtype=np.float64)))
        refused = np.array([bool(self.check_constraints(d, ci)) for d, ci in zip(theta, c, strict=True)])
        return refused | (self.volume_error(theta, g) > self.VOLUME_TOLERANCE)

    def objective(self, u: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The optimizer's objective, ``weight * structural + (1 - weight) * thermal``, ``(n,)``."""
        w = np.asarray(self.conditions(np.asarray(g)), dtype=np.float64)[:, self._weight]
        u = np.asarray(u, dtype=np.float64)
        return w * u[:, 0] + (1 - w) * u[:, 1]

    def metrics(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> dict[str, float]:
        ok = self.simulated_rows(u)
        objective = self.objective(u, g)[ok]
        violated = ~ok | self.violations(np.asarray(theta, dtype=np.float64), g)
        nan = float("nan")
        return {
            "median_objective": float(np.median(objective)) if ok.any() else nan,
            "mean_objective": float(objective.mean()) if ok.any() else nan,
            "violation_rate": float(violated.mean()),
        }

    # ---- the optimizer as data source -----------------------------------------------------------
    def optimize_one(
        self, conditions: np.ndarray, start: np.ndarray | None = None, max_iter: int | None = None
    ) -> tuple[np.ndarray, list[Any]]:
        """EngiBench's optimizer: (design, history). ``max_iter`` counts iterations, one finite-element
        solve each (EngiBench's loop runs its ``max_iter`` + 1). Its history holds no designs: the
        design each iteration solves is read where the loop hands it to its solver, so every step
        is a (design, compliances) pair; the loop's progress lines are not printed."""
        from engibench.problems.thermoelastic2d.model import fea_model

        solve, solved = fea_model.fe_mthm_bc, []

        def recording(nely: int, nelx: int, penal: float, x: np.ndarray, *rest: Any) -> Any:
            solved.append(np.array(x, dtype=np.float64).reshape(self.design_shape))
            return solve(nely, nelx, penal, x, *rest)

        self.engine.reset(self.engine_seed)
        config = self.engine_config(conditions)
        max_iter = self.max_iter if max_iter is None else max_iter
        if max_iter is not None:
            if max_iter < 1:
                raise ProblemError(f"{self.name}'s optimizer runs at least 1 iteration, not {max_iter}")
            config["max_iter"] = max_iter - 1
        with mock.patch.object(fea_model, "fe_mthm_bc", recording), contextlib.redirect_stdout(io.StringIO()):
            design, history = self.engine.optimize(start, config=config)
        steps = [
            Step(d, np.asarray(s.obj_values, dtype=np.float64)[:2], int(s.step))
            for d, s in zip(solved, history, strict=True)
        ]
        return np.asarray(design, dtype=np.float64).reshape(self.design_shape), steps

    def initial_design(self, g: Tensor) -> Tensor:
        """Every density at the goal's volume fraction, as EngiBench's optimizer starts."""
        volfrac = g[:, self._volfrac]
        return volfrac[:, None, None].expand(g.shape[0], *self.design_shape).clone()

    # ---- cost side ------------------------------------------------------------------------------
    def constraint_penalty(self, theta: Tensor, g: Tensor) -> Tensor:
        volfrac = g[:, self._volfrac]
        # of the design as simulated (clipped into the box)
        mean = theta.clamp(self.DENSITY_FLOOR, 1.0).flatten(1).mean(1)
        return torch.relu((mean - volfrac).abs() - self.VOLUME_TOLERANCE / 2).pow(2)

    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        w = g[:, self._weight].to(u.dtype)
        objective = w * u[:, 0] + (1 - w) * u[:, 1]
        return objective.clamp_min(1e-12).log() + self.penalty_weight * self.constraint_penalty(theta, g)

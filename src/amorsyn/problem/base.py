"""The one extension point: a synthesis problem (design sampler, simulator U, goal, cost L_g).

A problem has two halves that speak different types on purpose (paper Sec. 3):

* the *data side* is NumPy and a black box: ``sample`` draws designs, ``simulate`` is the true
  realization process U (possibly slow, never differentiated), ``goal`` extracts a goal;
* the *cost side* is torch and differentiable in ``theta`` and ``u``: ``goal_cost`` and
  ``regularizer`` make up L_g(theta, u) of Eq. (1) through the final ``cost``.

Failed simulations are rows of NaN in the array ``simulate`` returns; the core records and counts
them (see :func:`amorsyn.data.generate`), so a simulator never has to return an unconverged state.
Evaluation passes them on to ``metrics`` as NaN rows, so a problem counts them as failures.

Two boxes describe the design space, each with one meaning:

* ``design_bounds()`` are *hard* bounds: a design outside them is invalid. ``generate`` refuses a
  sampler that draws outside them, ``simulate`` (``check_designs``) and ``import_arrays`` refuse
  such designs, ``check_problem`` samples 256 designs to check the sampler, and evaluation clips
  every method's designs into them (``optimize.clip_to_design_space``) before simulating.
  Multi-candidate encoders also measure the spread of their heads in the bounds' units.
* ``soft_design_box()`` is where designs usually live: the prior may exceed it, and nothing is
  clipped or refused for leaving it. The default ``initial_design`` starts at its centre, and
  ``soft_box_penalty`` (the squared distance outside it) is there for a regularizer to use. A
  problem's encoder may map its output onto either box (``nets.BoxOutput``): onto the bounds, every
  encoder design is valid; onto the soft box, none leaves it.

Hooks few problems need are optional protocols beside the class, found by ``isinstance`` and
checked by ``amorsyn.testing.check_problem``: :class:`Calibratable`, :class:`Conditioned`,
:class:`BoundedConditions`, :class:`DeploymentGoals`, :class:`TrueGradients`, :class:`ExtraParts`.
``AbstractProblem`` holds the paper's minimum and the defaults most problems meet, among them
``succeeded``, the success test of verified synthesis (:mod:`amorsyn.judge.verify`).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ProblemError
from .bounds import periodic_mask
from .protocols import Conditioned, check_conditions, soft_design_box


class AbstractProblem(ABC):
    """A synthesis problem. Subclasses are final; their constructor arguments are hyperparameters.

    Class attributes every problem sets:
        name: registry name, e.g. ``"ballistic"``.
        design_shape, realization_shape, goal_shape: shapes of one theta, u and g.
        default_reg_weight: the regularizer weight used when none is given.
        primary_metric: (metric name, "min" or "max"), the headline figure of reports.
        simulators: names of alternative true simulators, passed as the ``simulator`` option.
        presets: reproduce presets by name (:class:`amorsyn.pipeline.Preset`).
        success_tolerance: the tolerance of ``succeeded`` when the user gives none (in its units;
            by default a bound on the goal cost), or None: no success test without one.
        verification_rungs: the escalation rungs of verified synthesis in order
            (``amorsyn.judge.ladder.RUNGS``), or None: every rung the problem and its models allow.
        paper_results: the paper's figures, ``{"methods": {method: {metric: value}}, "source": str}``
            and optionally ``"by_reg_weight": {weight: {method: {metric: value}}}``.
        Options: the problem's hyperparameters, declared once as a frozen dataclass whose fields
            have defaults (validate them in its ``__post_init__``): ``Problem(reg_weight, **fields)``
            builds ``self.opts``, and ``config()`` is made from its fields. A problem written the
            older way (its own ``__init__`` passing keyword options to this one) keeps working.
    """

    name: ClassVar[str]
    # not ClassVars: a problem may size them per instance (extruder-path from its n_points)
    design_shape: tuple[int, ...]
    realization_shape: tuple[int, ...]
    goal_shape: tuple[int, ...]
    default_reg_weight: ClassVar[float] = 0.0
    primary_metric: ClassVar[tuple[str, str]]
    simulators: ClassVar[tuple[str, ...]] = ()
    success_tolerance: ClassVar[float | None] = None
    verification_rungs: ClassVar[tuple[str, ...] | None] = None
    presets: ClassVar[dict[str, Any]] = {}
    paper_results: ClassVar[dict[str, Any]] = {}
    Options: ClassVar[type | None] = None
    opts: Any
    """The instance of ``Options`` this problem was built with (a problem that declares ``Options``)."""

    def __init__(self, reg_weight: float | None = None, **options: Any):
        self.reg_weight = self.default_reg_weight if reg_weight is None else float(reg_weight)
        if self.Options is not None:
            self.opts = _build_options(type(self), options)
            options = {f.name: getattr(self.opts, f.name) for f in dataclasses.fields(self.opts)}
        self.options = dict(options)

    # ---- configuration, saved into checkpoints ---------------------------------------------
    def config(self) -> dict[str, Any]:
        """Hyperparameters that rebuild this problem: ``type(p)(**p.config())``."""
        return {"reg_weight": self.reg_weight, **self.options}

    # ---- data side: NumPy, black box ----------------------------------------------------------
    @abstractmethod
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` designs, ``(n, *design_shape)``."""

    @abstractmethod
    def simulate(self, theta: np.ndarray) -> np.ndarray:
        """The true realization process U: designs ``(n, *design_shape)`` -> ``(n, *realization_shape)``.

        A sample whose simulation fails is returned as a row of NaN.
        """

    @abstractmethod
    def goal(self, theta: np.ndarray, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Goals ``(n, *goal_shape)`` computed from realizations (and designs)."""

    def design_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Hard elementwise (low, high) of the design space, or None if unbounded.

        Designs outside are invalid: the sampler must draw inside (``generate`` refuses it
        otherwise), simulation and import refuse them, evaluation clips methods' designs into them.
        """
        return None

    def outside_design_bounds(self, theta: np.ndarray) -> np.ndarray:
        """Which designs ``(n, *design_shape)`` lie outside ``design_bounds()``, ``(n,)`` bool.

        The one test of the bounds (``generate``, ``check_designs``, ``check_problem``, import); it
        allows 1e-6 of the bounds' width, about float32 rounding of a network's output. Periodic
        entries (:class:`amorsyn.problem.bounds.Bounds`) are never outside.
        """
        theta = np.asarray(theta, dtype=np.float64)
        bounds = self.design_bounds()
        if bounds is None:
            return np.zeros(len(theta), dtype=bool)
        low, high = (np.asarray(b, dtype=np.float64) for b in bounds)
        tol = 1e-6 * np.maximum(1.0, np.abs(high - low))
        outside = (theta < low - tol) | (theta > high + tol)
        periodic = periodic_mask(bounds, theta.shape[1:])
        if periodic is not None:  # a periodic entry is never outside: it wraps
            outside &= ~periodic
        return np.any(outside, axis=tuple(range(1, theta.ndim)))

    # ---- cost side: torch, differentiable --------------------------------------------------------
    @abstractmethod
    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        """Goal part of L_g, ``(n,)``."""

    def regularizer(self, theta: Tensor) -> Tensor:
        """Design regularizer R(theta), ``(n,)``; also the R_dl of direct-learning (Eq. 4)."""
        return theta.new_zeros(theta.shape[0])

    def soft_box_penalty(self, theta: Tensor) -> Tensor:
        """Squared distance of each design outside ``soft_design_box()``, summed over its entries,
        ``(n,)``; zero inside the box and where there is none. For a regularizer to use: the core
        never adds it to the cost itself."""
        box = soft_design_box(self)
        if box is None:
            return theta.new_zeros(theta.shape[0])
        low, high = (torch.as_tensor(np.asarray(b), dtype=theta.dtype) for b in box)
        outside = torch.relu(low - theta) + torch.relu(theta - high)
        return outside.pow(2).flatten(1).sum(1)

    def cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        """L_g(theta, u) = goal cost + reg_weight * R(theta), ``(n,)`` (Eq. 1). Do not override."""
        cost = self.goal_cost(theta, u, g)
        if self.reg_weight:
            cost = cost + self.reg_weight * self.regularizer(theta)
        return cost

    # ---- evaluation -----------------------------------------------------------------------------
    @abstractmethod
    def metrics(self, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> dict[str, float]:
        """Aggregate metrics of designs whose realizations ``u`` came from the *true* simulator.

        Every goal of the evaluation is passed, including those whose simulation failed: their
        rows of ``u`` are NaN (``simulated_rows`` tells them apart). A failure counts as a failure:
        a count or rate of successes has every goal as its denominator and never counts a failed
        row as a success; a mean, median or maximum of an error is over the simulated rows (a
        failed design has no error to average) and NaN when none was simulated. The core adds
        ``simulation_failures`` and ``failure_rate`` beside them.
        """

    def succeeded(
        self, theta: np.ndarray, u: np.ndarray, g: np.ndarray, *, tolerance: float | None = None
    ) -> np.ndarray:
        """Which designs work, judged on their *true* realizations, ``(n,)`` bool; a failed
        simulation never does. Default: goal cost at most ``tolerance`` (None: the problem's
        ``success_tolerance``). A problem whose metric is not its cost overrides this, with
        ``tolerance`` in the units of its own test."""
        tolerance = self.success_tolerance if tolerance is None else tolerance
        if tolerance is None:
            raise ProblemError(f"{self.name} has no success test of its own: give a tolerance on the goal cost")
        with torch.no_grad():
            cost = self.goal_cost(*(torch.as_tensor(np.asarray(a, dtype=np.float64)) for a in (theta, u, g))).numpy()
        return self.simulated_rows(u) & (np.nan_to_num(cost, nan=np.inf) <= float(tolerance))

    @staticmethod
    def simulated_rows(u: np.ndarray) -> np.ndarray:
        """Which realizations ``(n, *realization_shape)`` were simulated (finite), ``(n,)`` bool."""
        u = np.asarray(u)  # and np.asarray below: numpy's stubs type an axis reduction "a scalar or an array"
        return np.asarray(np.isfinite(u.reshape(len(u), -1)).all(axis=1))

    # ---- models ---------------------------------------------------------------------------------
    @abstractmethod
    def make_surrogate(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        """Untrained surrogate theta -> u (the paper's decoder).

        ``data`` (an :class:`amorsyn.data.Dataset` of training samples) lets the network set its
        normalization; it is None when a checkpoint is about to be loaded into the module.
        ``architecture`` holds problem-specific variants; it is saved in the checkpoint.
        """

    @abstractmethod
    def make_encoder(self, data: Any | None = None, **architecture: Any) -> nn.Module:
        """Untrained network g -> theta, used by the encoder and by direct-learning."""

    def initial_design(self, g: Tensor) -> Tensor:
        """Designs where per-goal optimization starts, ``(n, *design_shape)``: the centre of the
        soft box, else of the bounds, else zeros."""
        bounds = soft_design_box(self)
        if bounds is None:
            bounds = self.design_bounds()
        if bounds is None:
            return g.new_zeros((g.shape[0], *self.design_shape))
        low, high = (torch.as_tensor(b, dtype=g.dtype) for b in bounds)
        return ((low + high) / 2).expand(g.shape[0], *self.design_shape).clone()

    # ---- plotting -------------------------------------------------------------------------------
    def draw(self, ax: Any, theta: np.ndarray, u: np.ndarray, g: np.ndarray, **style: Any) -> None:
        """Draw one (design, realization, goal) on a matplotlib axis; optional."""
        ax.text(0.5, 0.5, f"{self.name}: no drawing", ha="center", va="center")

    # ---- input validation (used by the CLI and the pipeline) ------------------------------------
    def check_designs(self, theta: np.ndarray) -> np.ndarray:
        """Designs as float64 ``(n, *design_shape)``; raises on a wrong shape or dtype, non-finite
        values or a design outside the hard bounds."""
        theta = _check_array(theta, self.design_shape, "designs")
        outside = self.outside_design_bounds(theta)
        if outside.any():
            raise ProblemError(
                f"{int(outside.sum())} of {len(theta)} designs lie outside the design space of "
                f"{self.name} (first: row {int(np.argmax(outside))})"
            )
        return theta

    def check_goals(self, g: np.ndarray) -> np.ndarray:
        """Goals as float64 ``(n, *goal_shape)``; raises on a wrong shape, non-finite or huge values,
        or conditions outside the problem's own bounds (:class:`BoundedConditions`)."""
        g = _check_array(g, self.goal_shape, "goals")
        huge = np.abs(g).reshape(len(g), -1).max(axis=1) > GOAL_LIMIT
        if huge.any():  # the networks compute in float32: normalizing such a goal overflows to NaN
            raise ProblemError(
                f"goals exceed {GOAL_LIMIT:g} in magnitude in {int(huge.sum())} rows "
                f"(first: row {int(np.argmax(huge))}); the networks compute in float32"
            )
        if isinstance(self, Conditioned):
            check_conditions(self, self.conditions(g))
        return g

    def check_realizations(self, u: np.ndarray) -> np.ndarray:
        return _check_array(u, self.realization_shape, "realizations")


def _build_options(cls: type[AbstractProblem], options: dict[str, Any]) -> Any:
    """The problem's ``Options`` from keyword options, a one-line error naming what is wrong."""
    assert cls.Options is not None
    known = [f.name for f in dataclasses.fields(cls.Options)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ProblemError(f"{cls.name} has no option {unknown[0]!r} (options: {', '.join(known) or 'none'})")
    try:
        return cls.Options(**options)
    except (TypeError, ValueError) as e:
        raise ProblemError(f"{cls.name}: {e}" if cls.name not in str(e) else str(e)) from None


GOAL_LIMIT = 1e30
"""Largest goal magnitude ``check_goals`` accepts (float32, the networks' type, ends at 3.4e38)."""


def _check_array(x: np.ndarray, shape: tuple[int, ...], what: str) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype.kind not in "fiu":
        raise ProblemError(f"{what} must be numeric, got dtype {x.dtype}")
    if x.shape[1:] != tuple(shape) and x.shape == tuple(shape):
        x = x[None]  # a single sample
    if x.ndim != len(shape) + 1 or x.shape[1:] != tuple(shape):
        raise ProblemError(f"{what} must have shape (n, {', '.join(map(str, shape))}), got {x.shape}")
    if len(x) == 0:
        raise ProblemError(f"{what} hold no rows: expected shape (n, {', '.join(map(str, shape))}) with n >= 1")
    x = x.astype(np.float64)
    bad = ~np.isfinite(x).reshape(len(x), -1).all(axis=1)
    if bad.any():
        raise ProblemError(
            f"{what} contain NaN or infinite values in {int(bad.sum())} rows (first: row {int(np.argmax(bad))})"
        )
    return x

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
``succeeded``, the success test of verified synthesis (:mod:`amorsyn.verify`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ProblemError as ProblemError
from .sections import PanelFigure as PanelFigure
from .sections import ReportSection as ReportSection

if TYPE_CHECKING:
    from ..config import ExtraPart
    from ..store.checkpoints import RunDir


@runtime_checkable
class Calibratable(Protocol):
    """A problem that fits its own simulator to physical measurements (``amorsyn calibrate PROBLEM``).

    ``calibrate`` reads the measurements file, writes the fitted parameters to ``out`` (a preset
    file the problem's options accept) and returns a JSON-able summary, which the command prints.
    Bad measurements raise ``ValueError`` with a one-line message.

    A calibration that belongs to an application rather than to the problem (it needs code the
    problem must not import) is registered for the problem instead: ``amorsyn.commands.CALIBRATIONS``.
    """

    def calibrate(self, measurements: Path, out: Path) -> dict[str, Any]: ...


@runtime_checkable
class DeploymentGoals(Protocol):
    """A problem that can draw goals of a kind the method will meet in use but the data's goals do
    not cover (extruder paths with sharp corners, say), for refinement rounds to re-simulate and
    train on (``RefinementConfig.deployment``).

    ``deployment_goals(n, rng)`` returns ``(n, *goal_shape)`` goals, the same for the same seed. A
    problem offering several kinds takes a ``family`` keyword and names them in
    ``deployment_families`` (a tuple of names, the first its default); one offering a single kind
    has no such attribute.
    """

    def deployment_goals(self, n: int, rng: np.random.Generator, **family: str) -> np.ndarray: ...


@runtime_checkable
class TrueGradients(Protocol):
    """A problem whose true simulator is also a differentiable torch map theta -> u (exact
    sensitivities: an adjoint, autograd through a closed form): ``true-optimization`` (a reported
    row, and the verified ladder's last rung) then runs per-goal BFGS through the physics itself.
    ``true_realization_model()`` returns that map, or None where the problem's configuration has
    none (the ball's simulator with drag, integrated numerically); its values must match
    ``simulate`` and its gradients be finite (``check_problem`` compares them)."""

    def true_realization_model(self) -> Callable[[Tensor], Tensor] | None: ...


@runtime_checkable
class ExtraParts(Protocol):
    """A problem whose report section reads parts beyond the method tables.

    ``extra_parts(preset_name)`` lists them (:class:`amorsyn.config.ExtraPart`): ``amorsyn
    reproduce`` makes each once after a seed's parts and keeps its designs, true realizations and
    goals (:meth:`amorsyn.runs.RunDir.extra`). ``goal_set(name, test)`` returns the goal sets they
    name beyond ``"test"`` (the test split's evaluation goals), ``(n, *goal_shape)`` each;
    ``goal_sets`` names them (a tuple).
    """

    goal_sets: tuple[str, ...]

    def extra_parts(self, preset_name: str) -> list[ExtraPart]: ...

    def goal_set(self, name: str, test: Any) -> np.ndarray: ...


@runtime_checkable
class Conditioned(Protocol):
    """A problem part of whose goal conditions the physics: U(theta; c), c = ``conditions(g)``
    (a load, a volume fraction). The surrogate is then ``surrogate(theta, c)``, a true-gradient map
    ``realize(theta, c)``; data draw c with ``sample_conditions`` (stream 2 of a shard) and keep
    it in the goals. Helpers that call either kind alike: :mod:`amorsyn.conditions`.

    ``conditions(g)`` takes goals as an array or a tensor and returns ``(n, condition_dim)`` of
    the same kind; ``simulate(theta, conditions)`` and ``goal(theta, u, rng, conditions)`` take
    them as arrays ``(n, condition_dim)``.
    """

    condition_dim: int

    def conditions(self, g: Any) -> Any: ...

    def sample_conditions(self, n: int, rng: np.random.Generator) -> np.ndarray: ...


@runtime_checkable
class BoundedConditions(Protocol):
    """A conditioned problem whose conditions have bounds of their own (an EngiBench volume
    fraction in [0, 1]): ``condition_errors`` gives each row of ``(n, condition_dim)`` '' or why it
    is out of bounds, and every way in (goals given to a command, generation, simulation, import)
    refuses such rows. Problems without it take any finite conditions."""

    def condition_errors(self, conditions: np.ndarray) -> list[str]: ...


def check_conditions(problem: Any, conditions: np.ndarray | None, what: str = "goals") -> None:
    """Raise a one-line :class:`ProblemError` if any row of ``conditions`` is out of the problem's bounds."""
    name = problem.name
    if conditions is None or not isinstance(problem, BoundedConditions) or not len(conditions):
        return
    errors = problem.condition_errors(np.asarray(conditions, dtype=np.float64))
    bad = [i for i, e in enumerate(errors) if e]
    if bad:
        raise ProblemError(
            f"{len(bad)} of {len(errors)} {what} have conditions outside {name}'s bounds "
            f"(first: row {bad[0]}: {errors[bad[0]]})"
        )


@runtime_checkable
class SimulatedSamples(Protocol):
    """A problem whose data come with their true realizations (an optimizer's history: many designs
    and objectives per condition): ``simulated_samples(n, rng)`` gives ``n`` rows of (theta, u,
    conditions or None), which data generation stores as they are instead of simulating ``sample``'s."""

    def simulated_samples(
        self, n: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]: ...


def extra_parts(problem: Any, preset_name: str) -> list[ExtraPart]:
    """The extra parts a problem's report reads for a preset (none where it offers none)."""
    return list(problem.extra_parts(preset_name)) if isinstance(problem, ExtraParts) else []


def goal_sets(problem: Any) -> tuple[str, ...]:
    """Names of the goal sets a problem offers beyond ``"test"``."""
    return tuple(problem.goal_sets or ()) if isinstance(problem, ExtraParts) else ()


def goal_set(problem: Any, name: str, test: Any) -> np.ndarray:
    """A named goal set: ``"test"`` is the evaluation goals of the test split ``test``; any other
    name one of the problem's ``goal_sets``."""
    if name == "test":
        return problem.evaluation_goals(test)
    if name not in goal_sets(problem):
        raise ProblemError(
            f"{type(problem).__name__} has no goal set {name!r} (has: test"
            + "".join(f", {n}" for n in goal_sets(problem))
            + ")"
        )
    return problem.goal_set(name, test)


def deployment_families(problem: Any) -> tuple[str, ...]:
    """The deployment-goal families a problem offers (empty: none, or one without a name)."""
    return tuple(getattr(problem, "deployment_families", ()) or ())


def true_realization_model(problem: Any) -> Callable[[Tensor], Tensor] | None:
    """The problem's differentiable true simulator, or None where it (or its configuration) offers none."""
    return problem.true_realization_model() if isinstance(problem, TrueGradients) else None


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
            (``amorsyn.ladder.RUNGS``), or None: every rung the problem and its models allow.
        paper_results: the paper's figures, ``{"methods": {method: {metric: value}}, "source": str}``
            and optionally ``"by_reg_weight": {weight: {method: {metric: value}}}``.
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

    def __init__(self, reg_weight: float | None = None, **options: Any):
        self.reg_weight = self.default_reg_weight if reg_weight is None else float(reg_weight)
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

    def soft_design_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Elementwise (low, high) of where designs usually live, or None (the default).

        Unlike the bounds it may be exceeded by the prior and by any method: it is never clipped to
        nor checked. It sets the default ``initial_design`` (its centre) and ``soft_box_penalty``.
        """
        return None

    def outside_design_bounds(self, theta: np.ndarray) -> np.ndarray:
        """Which designs ``(n, *design_shape)`` lie outside ``design_bounds()``, ``(n,)`` bool.

        The one test of the bounds (``generate``, ``check_designs``, ``check_problem``, import); it
        allows 1e-6 of the bounds' width, about float32 rounding of a network's output.
        """
        theta = np.asarray(theta, dtype=np.float64)
        bounds = self.design_bounds()
        if bounds is None:
            return np.zeros(len(theta), dtype=bool)
        low, high = (np.asarray(b, dtype=np.float64) for b in bounds)
        tol = 1e-6 * np.maximum(1.0, np.abs(high - low))
        return np.any((theta < low - tol) | (theta > high + tol), axis=tuple(range(1, theta.ndim)))

    # ---- cost side: torch, differentiable --------------------------------------------------------
    @abstractmethod
    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        """Goal part of L_g, ``(n,)``."""

    def surrogate_space(self, u: Tensor) -> Tensor:
        """Where the surrogate's squared error is taken (Eq. 2): u itself, or e.g. its log."""
        return u

    def regularizer(self, theta: Tensor) -> Tensor:
        """Design regularizer R(theta), ``(n,)``; also the R_dl of direct-learning (Eq. 4)."""
        return theta.new_zeros(theta.shape[0])

    def soft_box_penalty(self, theta: Tensor) -> Tensor:
        """Squared distance of each design outside ``soft_design_box()``, summed over its entries,
        ``(n,)``; zero inside the box and where there is none. For a regularizer to use: the core
        never adds it to the cost itself."""
        box = self.soft_design_box()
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

    def training_goals(
        self, theta: Tensor, u: Tensor, g: Tensor, generator: torch.Generator, *, supervised: bool
    ) -> Tensor:
        """Goals seen by one training step; a problem may redraw parts of them each time.

        ``supervised`` is True for direct-learning, whose goals must stay achievable by the stored
        design. The default returns ``g`` unchanged.
        """
        return g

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
        bounds = self.soft_design_box()
        if bounds is None:
            bounds = self.design_bounds()
        if bounds is None:
            return g.new_zeros((g.shape[0], *self.design_shape))
        low, high = (torch.as_tensor(b, dtype=g.dtype) for b in bounds)
        return ((low + high) / 2).expand(g.shape[0], *self.design_shape).clone()

    def optimization_problem(self) -> AbstractProblem:
        """The problem whose cost per-goal optimization minimizes (default: this one).

        A problem whose paper optimizes a different objective per goal than the training cost
        (e.g. an arc-length distance) returns a variant here; evaluation still uses ``self``.
        """
        return self

    def refinement_problem(self) -> AbstractProblem:
        """The problem whose cost refine-after-amortize (a few BFGS steps from a method's design)
        minimizes (default: this one). A problem whose training cost is only a proxy of its metric
        may return a variant that minimizes the metric itself."""
        return self

    def baselines(self) -> dict[str, Any]:
        """Extra goal -> design baselines without a model, by name (e.g. ``no-planning``)."""
        return {}

    def to_design_space(self, z: Tensor) -> Tensor:
        """Map per-goal optimization variables to designs (identity; e.g. a sigmoid onto a box)."""
        return z

    def from_design_space(self, theta: Tensor) -> Tensor:
        """Inverse of :meth:`to_design_space`: where optimization starts for a given design."""
        return theta

    def goal_key(self, g: np.ndarray) -> np.ndarray:
        """The part of a goal that a nearest-neighbour lookup matches on, ``(n, k)`` (default: all of it).

        Parts drawn at random per use (obstacles) are left out; the lookup checks them through the
        cost on the stored true realization instead.
        """
        return np.asarray(g).reshape(len(g), -1)

    def evaluation_goals(self, test: Any) -> np.ndarray:
        """Goals on which methods are compared, from the test split (default: its stored goals).

        A problem whose goals hold randomly drawn parts (obstacles) fixes them here, so every
        method sees the same goals.
        """
        return test.g

    # ---- plotting -------------------------------------------------------------------------------
    def draw(self, ax: Any, theta: np.ndarray, u: np.ndarray, g: np.ndarray, **style: Any) -> None:
        """Draw one (design, realization, goal) on a matplotlib axis; optional."""
        ax.text(0.5, 0.5, f"{self.name}: no drawing", ha="center", va="center")

    def report_section(self, runs: RunDir, preset_name: str, results: dict[str, Any]) -> str | ReportSection:
        """Extra markdown for ``results.md`` (problem-specific tables or figures); default none.

        Read only: finished parts and extra parts (:class:`ExtraParts`) through ``runs``
        (:class:`amorsyn.runs.RunDir`) and the aggregated ``results``; nothing is simulated or
        optimized here. Figures are asked for as :class:`PanelFigure` data in a
        :class:`ReportSection` and drawn by the report.
        """
        return ""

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

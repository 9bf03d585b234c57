"""The optional protocols a problem may implement beside :class:`~amorsyn.problem.base.AbstractProblem`, found by
``isinstance`` and checked by :func:`amorsyn.testing.check_problem`, and the calls the core makes through
them (each returns the no-hook answer for a problem without the protocol).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from ..errors import ProblemError as ProblemError

if TYPE_CHECKING:
    from ..config import ExtraPart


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
class DrawnConditions(Protocol):
    """A conditioned problem that says where it draws its conditions: ``ranges`` ``(condition_dim,
    2)``, low and high of each of ``condition_names``. A network trained on those draws
    extrapolates outside them, which :func:`conditions_outside_draw` names. Columns the problem
    lists as 0/1 ``flags`` (if it has that attribute) are not held to their range."""

    name: str
    condition_names: list[str]
    ranges: np.ndarray


def conditions_outside_draw(problem: Any, conditions: np.ndarray, what: str = "goals") -> str:
    """'' or a one-line note of the rows of ``conditions`` outside the ranges the problem draws
    its conditions from (:class:`DrawnConditions`), naming the first."""
    if not isinstance(problem, DrawnConditions) or not len(conditions):
        return ""
    c, ranges = np.asarray(conditions, dtype=np.float64), np.asarray(problem.ranges, dtype=np.float64)
    outside = (c < ranges[:, 0] - 1e-12) | (c > ranges[:, 1] + 1e-12)
    outside[:, np.asarray(getattr(problem, "flags", [False] * c.shape[1]), dtype=bool)] = False
    rows = np.flatnonzero(outside.any(axis=1))
    if not len(rows):
        return ""
    i = int(rows[0])
    j = int(np.argmax(outside[i]))
    low, high = ranges[j]
    return (
        f"{len(rows)} of {len(c)} {what} lie outside the conditions {problem.name} draws "
        f"(first: row {i}: {problem.condition_names[j]} {c[i, j]:g}, drawn in {low:g}-{high:g})"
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
        return evaluation_goals(problem, test)
    if name not in goal_sets(problem):
        raise ProblemError(
            f"{type(problem).__name__} has no goal set {name!r} (has: test"
            + "".join(f", {n}" for n in goal_sets(problem))
            + ")"
        )
    return problem.goal_set(name, test)


@runtime_checkable
class DeploymentFamilies(Protocol):
    """A :class:`DeploymentGoals` problem offering several kinds of goals: ``deployment_families``
    names them (a tuple, the first its default), and ``deployment_goals`` takes ``family=NAME``."""

    deployment_families: tuple[str, ...]


def deployment_families(problem: Any) -> tuple[str, ...]:
    """The deployment-goal families a problem offers (empty: none, or one without a name)."""
    return tuple(problem.deployment_families or ()) if isinstance(problem, DeploymentFamilies) else ()


def true_realization_model(problem: Any) -> Callable[[Tensor], Tensor] | None:
    """The problem's differentiable true simulator, or None where it (or its configuration) offers none."""
    return problem.true_realization_model() if isinstance(problem, TrueGradients) else None


@runtime_checkable
class ReportSections(Protocol):
    """A problem whose report (``results.md`` of ``amorsyn reproduce``) has a section of its own:
    problem-specific tables or figures.

    ``report_section(runs, preset_name, results)`` reads only: finished parts and extra parts
    (:class:`ExtraParts`) through ``runs`` (the run directory, :class:`amorsyn.store.rundir.RunDir`)
    and the aggregated ``results``; nothing is simulated or optimized there. It returns markdown, or
    a :class:`amorsyn.problem.sections.ReportSection` whose figures (``PanelFigure`` data) the report
    draws.
    """

    def report_section(self, runs: FinishedRun, preset_name: str, results: dict[str, Any]) -> Any: ...


@runtime_checkable
class FinishedRun(Protocol):
    """What a report section reads of a reproduce run: its finished parts and extra parts, read
    only (:class:`amorsyn.store.rundir.RunDir` is one), so the contract names no storage module."""

    root: Path

    def read_part(self, seed: int, reg: float, method: str) -> dict[str, Any] | None: ...

    def part_array(self, seed: int, reg: float, method: str, kind: str = "theta") -> Any: ...

    def read_extra(self, seed: int, reg: float, name: str) -> dict[str, Any] | None: ...

    def extra_array(self, seed: int, reg: float, name: str, kind: str) -> Any: ...


# ---- hooks of one problem or a few: each a protocol, and the call the core makes through it -----
@runtime_checkable
class SoftDesignBox(Protocol):
    """A problem with a box where designs usually live, ``soft_design_box() -> (low, high)``: the
    prior may exceed it, and nothing is clipped or refused for leaving it. It sets the default
    ``initial_design`` (its centre) and ``AbstractProblem.soft_box_penalty``, which a regularizer
    may use."""

    def soft_design_box(self) -> tuple[np.ndarray, np.ndarray] | None: ...


def soft_design_box(problem: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """The problem's soft box, or None."""
    return problem.soft_design_box() if isinstance(problem, SoftDesignBox) else None


@runtime_checkable
class SurrogateSpace(Protocol):
    """A problem whose surrogate is fitted in another space than u (Eq. 2's squared error taken
    there): ``surrogate_space(u)``, e.g. a log of a compliance."""

    def surrogate_space(self, u: Tensor) -> Tensor: ...


def _identity(u: Tensor) -> Tensor:
    return u


def surrogate_space(problem: Any) -> Callable[[Tensor], Tensor]:
    """The map into the space the surrogate is fitted in (u itself by default)."""
    return problem.surrogate_space if isinstance(problem, SurrogateSpace) else _identity


@runtime_checkable
class TrainingGoals(Protocol):
    """A problem that redraws parts of the goals each training step (obstacles, conditions):
    ``training_goals(theta, u, g, generator, *, supervised)``; ``supervised`` is True for
    direct-learning, whose goals must stay achievable by the stored design."""

    def training_goals(
        self, theta: Tensor, u: Tensor, g: Tensor, generator: torch.Generator, *, supervised: bool
    ) -> Tensor: ...


def training_goals(
    problem: Any, theta: Tensor, u: Tensor, g: Tensor, generator: torch.Generator, *, supervised: bool
) -> Tensor:
    """The goals one training step sees (the stored goals by default)."""
    if isinstance(problem, TrainingGoals):
        return problem.training_goals(theta, u, g, generator, supervised=supervised)
    return g


@runtime_checkable
class OptimizationVariant(Protocol):
    """A problem whose paper optimizes another objective per goal than the training cost (an
    arc-length distance): ``optimization_problem()`` returns that variant; evaluation still judges
    with the problem itself."""

    def optimization_problem(self) -> Any: ...


def optimization_problem(problem: Any) -> Any:
    """The problem whose cost per-goal optimization minimizes (the problem itself by default)."""
    return problem.optimization_problem() if isinstance(problem, OptimizationVariant) else problem


@runtime_checkable
class RefinementVariant(Protocol):
    """A problem whose training cost is only a proxy of its metric: ``refinement_problem()``
    returns the variant refine-after-amortize and the corrections minimize."""

    def refinement_problem(self) -> Any: ...


def refinement_problem(problem: Any) -> Any:
    """The problem whose cost refinement minimizes (the problem itself by default)."""
    return problem.refinement_problem() if isinstance(problem, RefinementVariant) else problem


@runtime_checkable
class CostGradient(Protocol):
    """A problem whose cost has a hand-written backward for per-goal optimization:
    ``cost_vjp(theta, u, g)`` returns ``cost(theta, u, g)`` and a map from the cost's gradient to
    the gradients of (theta, u) (theta's None where the cost ignores it), or None to leave the
    call to autograd; values and gradients equal autograd's through ``cost`` bit for bit."""

    def cost_vjp(self, theta: Tensor, u: Tensor, g: Tensor) -> Any: ...


def has_cost_gradient(problem: Any) -> bool:
    """Whether the problem writes out its cost's backward (:class:`CostGradient`)."""
    return isinstance(problem, CostGradient)


@runtime_checkable
class Baselines(Protocol):
    """A problem with goal -> design baselines of its own that need no model (``no-planning``):
    ``baselines()`` maps their names to the maps, reported as rows of its tables."""

    def baselines(self) -> dict[str, Any]: ...


def baselines(problem: Any) -> dict[str, Any]:
    """The problem's own model-free baselines by name (none by default)."""
    return dict(problem.baselines()) if isinstance(problem, Baselines) else {}


@runtime_checkable
class Reparameterized(Protocol):
    """A problem whose per-goal optimization runs over other variables than the design:
    ``to_design_space(z)`` maps them to designs (a sigmoid onto a box; a learned latent space's
    decoder, :mod:`amorsyn.nn.latent`) and ``from_design_space`` back, where optimization starts.
    ``z`` may have another shape than the design (a latent space's ``(k,)``)."""

    def to_design_space(self, z: Tensor) -> Tensor: ...

    def from_design_space(self, theta: Tensor) -> Tensor: ...


@runtime_checkable
class ReparameterizationGradient(Protocol):
    """A :class:`Reparameterized` problem whose map to the design space has a hand-written backward:
    ``to_design_space_vjp(z)`` returns ``to_design_space(z)`` and a map from the design's gradient
    to ``z``'s, equal to autograd's bit for bit."""

    def to_design_space_vjp(self, z: Tensor) -> tuple[Tensor, Callable[[Tensor], Tensor]]: ...


def to_design_space(problem: Any, z: Tensor) -> Tensor:
    """Designs from per-goal optimization variables (the identity by default)."""
    return problem.to_design_space(z) if isinstance(problem, Reparameterized) else z


def from_design_space(problem: Any, theta: Tensor) -> Tensor:
    """Per-goal optimization variables where optimization starts from ``theta`` (the identity by default)."""
    return problem.from_design_space(theta) if isinstance(problem, Reparameterized) else theta


@runtime_checkable
class GoalKey(Protocol):
    """A problem whose goals hold parts drawn at random per use (obstacles), left out of what a
    nearest-neighbour lookup matches on: ``goal_key(g) -> (n, k)``; the lookup checks them through
    the cost on the stored true realization instead."""

    def goal_key(self, g: np.ndarray) -> np.ndarray: ...


def goal_key(problem: Any, g: np.ndarray) -> np.ndarray:
    """What a nearest-neighbour lookup matches on, ``(n, k)`` (the whole goal by default)."""
    if isinstance(problem, GoalKey):
        return problem.goal_key(g)
    return np.asarray(g).reshape(len(g), -1)


@runtime_checkable
class EvaluationGoals(Protocol):
    """A problem whose evaluation goals are not the test split's stored goals as they are (random
    parts fixed so every method sees the same): ``evaluation_goals(test)``."""

    def evaluation_goals(self, test: Any) -> np.ndarray: ...


def evaluation_goals(problem: Any, test: Any) -> np.ndarray:
    """The goals methods are compared on, from the test split (its stored goals by default)."""
    return problem.evaluation_goals(test) if isinstance(problem, EvaluationGoals) else test.g

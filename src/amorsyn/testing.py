"""The public contract every problem must meet: ``check_problem(problem)`` raises on a violation.

Third-party problems prove conformance with one call in their own test suite::

    from amorsyn.testing import check_problem
    check_problem(MyProblem())

:func:`sample_dataset` gives a small in-memory dataset for a problem's own tests of its networks.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from .data.dataset import Dataset
from .errors import ContractError as ContractError
from .errors import ProblemError
from .problem.base import AbstractProblem
from .problem.conditions import conditioned_goal, realized, simulate_under
from .problem.protocols import (
    Calibratable,
    Conditioned,
    DeploymentGoals,
    ExtraParts,
    TrueGradients,
    deployment_families,
    extra_parts,
    goal_set,
    goal_sets,
    soft_design_box,
)

if TYPE_CHECKING:
    from .data.dataset import Dataset

BOUNDS_SAMPLES = 256
"""Designs drawn (not simulated) to check that the sampler stays inside the hard bounds: at 3, a
sampler leaving them one time in twenty would pass most seeds."""


def sample_dataset(problem: AbstractProblem, n: int, seed: int = 0) -> Dataset:
    """``n`` sampled designs, their true realizations and goals as a :class:`~amorsyn.data.Dataset`
    in memory (no shard files, no worker processes), for fitting or checking networks in a test.

    One generator seeded with ``seed`` draws the designs, then (a conditioned problem's) the
    conditions, then the goals.
    """

    rng = np.random.default_rng(seed)
    theta = problem.sample(n, rng)
    c = problem.sample_conditions(n, rng) if isinstance(problem, Conditioned) else None
    u = simulate_under(problem, theta, c)
    return Dataset(theta, u, conditioned_goal(problem, theta, u, rng, c), np.arange(n))


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ContractError(message)


def check_problem(problem: AbstractProblem, *, n: int = 3, seed: int = 0, atol: float = 1e-8) -> None:
    """Check shapes, seeded determinism, batch consistency, finite costs, gradients and networks, and the
    optional protocols the problem offers (:class:`amorsyn.problem.Calibratable`: its signature).

    The verdict is meant not to depend on ``seed``. Two checks need more than ``n`` designs for
    that, and neither simulates them:

    * the sampler must stay inside the hard ``design_bounds()``: checked on 256 sampled designs;
    * with a regularizer weight, the regularizer's gradient must be finite at sampled designs and
      reach theta (be nonzero) at *some* design: among the sampled ones, the corners of the bounds
      and of the soft box, designs beyond both, and designs far from the samples. A regularizer
      may well be flat where designs usually are (a hinge on a comfort box is zero inside it), so
      requiring a gradient at the few designs a seed draws would pass or fail by chance; one that
      ignores theta has none anywhere.

    Failed simulations (NaN rows of ``u``) are the core's to count: sampled designs whose
    simulation fails are left out of the checks after simulation (at least one must simulate), and
    ``metrics`` and ``succeeded`` are only ever given simulated rows.

    Args:
        problem: the problem instance to check (small settings keep this fast).
        n: batch size used throughout.
        atol: tolerance of "batch simulate equals stacked single simulations".
    """
    name = type(problem).__name__
    for attr in ("design_shape", "realization_shape", "goal_shape"):
        shape = getattr(problem, attr)
        _require(
            isinstance(shape, tuple) and all(isinstance(s, int) and s > 0 for s in shape),
            f"{name}.{attr} must be a tuple of positive ints, got {shape!r}",
        )
    metric, sense = problem.primary_metric
    _require(sense in ("min", "max"), f"{name}.primary_metric sense must be 'min' or 'max'")

    # configuration round trip
    rebuilt = type(problem)(**problem.config())
    _require(rebuilt.config() == problem.config(), f"{name}(**config()) does not rebuild the same config")

    # sampling: shape, determinism, inside the hard bounds
    _check_boxes(problem)
    theta = problem.sample(n, np.random.default_rng(seed))
    _require(theta.shape == (n, *problem.design_shape), f"sample gave shape {theta.shape}")
    again = problem.sample(n, np.random.default_rng(seed))
    _require(np.array_equal(theta, again), "sample is not deterministic for a given generator seed")
    many = theta
    if problem.design_bounds() is not None:
        many = problem.sample(BOUNDS_SAMPLES, np.random.default_rng(seed))
        _require(many.shape == (BOUNDS_SAMPLES, *problem.design_shape), f"sample gave shape {many.shape}")
    try:
        problem.check_designs(many)
    except ProblemError as e:
        raise ContractError(
            f"sample({len(many)}) drew designs the problem refuses: {e} "
            "(design_bounds() are hard bounds; a box the prior may exceed is soft_design_box())"
        ) from None

    # conditions (a conditioned problem): shape, determinism
    conditioned = problem if isinstance(problem, Conditioned) else None
    c = None if conditioned is None else _check_conditions(conditioned, n, seed)

    # simulation: shape, batch == stacked singles; a failed simulation (a NaN row) is allowed, and
    # the checks after this one use the simulated rows
    u = np.asarray(simulate_under(problem, theta, c))
    _require(u.shape == (n, *problem.realization_shape), f"simulate gave shape {u.shape}")
    singles = np.concatenate(
        [np.asarray(simulate_under(problem, theta[i : i + 1], None if c is None else c[i : i + 1])) for i in range(n)]
    )
    _require(
        np.allclose(u, singles, rtol=0, atol=atol, equal_nan=True),
        f"simulate(batch) differs from stacked single simulations by {np.nanmax(np.abs(u - singles)):.3g}",
    )
    simulated = problem.simulated_rows(u)
    _require(
        bool((np.isfinite(u) | np.isnan(u)).all()) and bool(simulated.any()),
        f"simulate failed on all {n} sampled designs, or returned infinite values",
    )
    if not simulated.all():
        theta, u, c, n = theta[simulated], u[simulated], None if c is None else c[simulated], int(simulated.sum())

    # goals
    g = conditioned_goal(problem, theta, u, np.random.default_rng(seed), c)
    _require(g.shape == (n, *problem.goal_shape), f"goal gave shape {g.shape}")
    _require(
        np.array_equal(g, conditioned_goal(problem, theta, u, np.random.default_rng(seed), c)),
        "goal is not deterministic for a given generator seed",
    )
    problem.check_goals(g)
    if conditioned is not None and c is not None:
        _require(
            np.allclose(np.asarray(conditioned.conditions(g)), c)
            and np.allclose(conditioned.conditions(torch.as_tensor(g)).numpy(), c),
            "conditions(goal(..., conditions=c)) must give back c, for arrays and tensors alike",
        )
    if isinstance(problem, DeploymentGoals):
        for family in deployment_families(problem) or (None,):
            kind = {} if family is None else {"family": family}
            named = "deployment_goals" + ("" if family is None else f"(family={family!r})")
            extra = problem.deployment_goals(n, np.random.default_rng(seed), **kind)
            _require(extra.shape == (n, *problem.goal_shape), f"{named} gave shape {extra.shape}")
            _require(
                np.array_equal(extra, problem.deployment_goals(n, np.random.default_rng(seed), **kind)),
                f"{named} is not deterministic for a given generator seed",
            )
            problem.check_goals(extra)

    # cost: shape, finite, gradients reach theta and u
    t = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
    ut = torch.tensor(u, dtype=torch.float64, requires_grad=True)
    gt = torch.tensor(g, dtype=torch.float64)
    cost = problem.cost(t, ut, gt)
    _require(cost.shape == (n,), f"cost must have shape ({n},), got {tuple(cost.shape)}")
    _require(bool(torch.isfinite(cost).all()), "cost is not finite on sampled data")
    perturbed = ut.detach() + 0.1 * torch.randn(
        ut.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64
    )
    perturbed.requires_grad_(True)
    grad_t, grad_u = torch.autograd.grad(problem.cost(t, perturbed, gt).sum(), (t, perturbed), allow_unused=True)
    _require(
        grad_u is not None and bool(torch.isfinite(grad_u).all()) and bool(grad_u.abs().sum() > 0),
        "the cost's gradient does not reach the realization u",
    )
    _require(grad_t is None or bool(torch.isfinite(grad_t).all()), "the cost's gradient in theta is not finite")
    if problem.reg_weight:
        _check_regularizer(problem, many)

    # metrics of simulated rows (the core counts the failed ones)
    metrics = problem.metrics(theta, u, g)
    _require(metric in metrics, f"metrics lack the primary metric {metric!r}")
    _require(all(np.isfinite(float(v)) for v in metrics.values()), f"metrics not finite: {metrics}")

    _check_success_test(problem, theta, u, g)

    # networks

    dataset = Dataset(theta, u, g, np.arange(n))
    torch.manual_seed(seed)
    surrogate = problem.make_surrogate(dataset)
    with torch.no_grad():
        dtype = torch.get_default_dtype()
        pred = realized(problem, surrogate, torch.as_tensor(theta, dtype=dtype), torch.as_tensor(g, dtype=dtype))
    _require(tuple(pred.shape) == (n, *problem.realization_shape), f"surrogate output shape {tuple(pred.shape)}")
    encoder = problem.make_encoder(dataset)
    with torch.no_grad():
        designs = encoder(torch.as_tensor(g, dtype=torch.get_default_dtype()))
    _require(tuple(designs.shape) == (n, *problem.design_shape), f"encoder output shape {tuple(designs.shape)}")
    problem.check_designs(designs.double().numpy())
    start = problem.initial_design(torch.as_tensor(g))
    _require(tuple(start.shape) == (n, *problem.design_shape), f"initial_design shape {tuple(start.shape)}")

    # optional protocols: checked where the problem offers them
    if isinstance(problem, TrueGradients) and (realize := problem.true_realization_model()) is not None:
        _check_true_gradients(problem, realize, theta, u, atol, g)
    calibrate = getattr(problem, "calibrate", None)
    if calibrate is not None:
        _require(
            callable(calibrate) and isinstance(problem, Calibratable),
            f"{name}.calibrate must be callable (amorsyn.problem.Calibratable)",
        )
        try:
            inspect.signature(calibrate).bind(Path("measurements.csv"), Path("preset.toml"))
        except TypeError:
            raise ContractError(
                f"{name}.calibrate must take (measurements, out), got {inspect.signature(calibrate)}"
            ) from None

    if isinstance(problem, ExtraParts):
        _check_extra_parts(problem, dataset)


def _check_conditions(problem: Any, n: int, seed: int) -> np.ndarray:
    """A conditioned problem's conditions: ``(n, condition_dim)``, finite, the same for a seed."""
    dim = problem.condition_dim
    _require(isinstance(dim, int) and dim > 0, f"condition_dim must be a positive int, got {dim!r}")
    c = np.asarray(problem.sample_conditions(n, np.random.default_rng(seed)), dtype=np.float64)
    _require(c.shape == (n, dim), f"sample_conditions gave shape {c.shape}, expected {(n, dim)}")
    _require(bool(np.isfinite(c).all()), "sample_conditions drew non-finite conditions")
    again = problem.sample_conditions(n, np.random.default_rng(seed))
    _require(np.array_equal(c, again), "sample_conditions is not deterministic for a given generator seed")
    return c


def _check_true_gradients(
    problem: AbstractProblem,
    realize: Callable[[torch.Tensor], torch.Tensor],
    theta: np.ndarray,
    u: np.ndarray,
    atol: float,
    g: np.ndarray,
) -> None:
    """The differentiable true simulator ``realize`` gives ``simulate``'s values and finite gradients in theta."""
    name = type(problem).__name__
    t = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
    out = realized(problem, realize, t, torch.as_tensor(g, dtype=torch.float64))
    _require(
        tuple(out.shape) == (len(theta), *problem.realization_shape),
        f"{name}.true_realization_model gave shape {tuple(out.shape)}",
    )
    gap = float(np.abs(out.detach().numpy() - u).max())
    _require(
        gap <= max(atol, 1e-6 * float(np.abs(u).max())),
        f"{name}.true_realization_model differs from simulate by {gap:.3g}",
    )
    (grad,) = torch.autograd.grad(out.pow(2).sum(), t)
    _require(
        bool(torch.isfinite(grad).all()) and bool(grad.abs().sum() > 0),
        f"{name}.true_realization_model's gradient in theta is not finite and nonzero",
    )


def _check_success_test(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, g: np.ndarray) -> None:
    """``succeeded`` gives one bool per simulated goal; a problem without a test of its own (no
    ``success_tolerance``) is skipped."""
    name = type(problem).__name__
    try:
        verdict = np.asarray(problem.succeeded(theta, u, g))
    except ProblemError:
        _require(problem.success_tolerance is None, f"{name}.succeeded refused its own success_tolerance")
        return
    _require(
        verdict.shape == (len(theta),) and verdict.dtype == np.bool_,
        f"{name}.succeeded must give a bool array of shape ({len(theta)},), got {verdict.dtype} {verdict.shape}",
    )


def _check_boxes(problem: AbstractProblem) -> None:
    for what, box in (("design_bounds", problem.design_bounds()), ("soft_design_box", soft_design_box(problem))):
        if box is None:
            continue
        try:
            low, high = (np.broadcast_to(np.asarray(b, dtype=np.float64), problem.design_shape) for b in box)
        except (TypeError, ValueError):
            raise ContractError(
                f"{what}() must be (low, high) arrays of the design shape {problem.design_shape}"
            ) from None
        _require(bool((low < high).all()), f"{what}() must have low < high everywhere")


def _regularizer_probes(problem: AbstractProblem, sampled: np.ndarray) -> np.ndarray:
    """Sampled designs, then designs built from the boxes (the same at every seed) and designs far
    from the samples: where a regularizer flat around the samples has a gradient."""
    shape = problem.design_shape
    built = [sampled]
    for box in (problem.design_bounds(), soft_design_box(problem)):
        if box is not None:
            low, high = (np.broadcast_to(np.asarray(b, dtype=np.float64), shape) for b in box)
            centre, half = (low + high) / 2, (high - low) / 2
            built.append(np.stack([low, high, centre - 1.5 * half, centre + 1.5 * half]))
    centre = sampled.mean(0)
    for factor in (4.0, 25.0):
        built.append(centre + factor * (sampled[:16] - centre))
    return np.concatenate(built)


def _check_regularizer(problem: AbstractProblem, sampled: np.ndarray) -> None:
    probes = torch.tensor(_regularizer_probes(problem, np.asarray(sampled, dtype=np.float64)), requires_grad=True)
    value = problem.regularizer(probes)
    _require(
        tuple(value.shape) == (len(probes),), f"regularizer must have shape ({len(probes)},), got {tuple(value.shape)}"
    )
    grad = torch.autograd.grad(value.sum(), probes, allow_unused=True)[0] if value.requires_grad else None
    reached = False
    if grad is not None:
        rows = grad.flatten(1)
        _require(
            bool(torch.isfinite(rows[: len(sampled)]).all()),
            "the regularizer's gradient is not finite at sampled designs",
        )
        reached = bool((torch.isfinite(rows).all(1) & (rows.abs().sum(1) > 0)).any())
    _require(
        reached,
        f"with a regularizer weight the regularizer's gradient must reach theta, but it is zero at all "
        f"{len(probes)} designs tried (sampled, at and beyond the bounds and the soft box, far from the samples)",
    )


def _check_extra_parts(problem: AbstractProblem, test: Any) -> None:
    """Every goal set has goals of ``goal_shape``; every extra part of every preset names one."""
    names = ("test", *goal_sets(problem))
    for set_name in names:
        goals = np.asarray(goal_set(problem, set_name, test))
        _require(
            goals.ndim == len(problem.goal_shape) + 1
            and goals.shape[1:] == tuple(problem.goal_shape)
            and len(goals) > 0,
            f"goal_set({set_name!r}) gave shape {goals.shape}",
        )
        problem.check_goals(goals)
    for preset in problem.presets:
        for extra in extra_parts(problem, preset):
            _require(
                extra.goals in names,
                f"extra part {extra.name!r} of preset {preset!r} uses goal set "
                f"{extra.goals!r}, which goal_sets does not name",
            )

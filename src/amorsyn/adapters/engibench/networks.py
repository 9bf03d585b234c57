"""The networks of an EngiBench problem, built from its ``architecture`` table.

For a two-dimensional design they are convolutional (:mod:`amorsyn.nn.convnets`), MLPs otherwise.
An encoder's options:

* ``filter_radius = r`` and ``projection_beta = [b0, b1]``: designs density-filtered, then
  Heaviside-projected with a sharpness grown over the epochs (:mod:`amorsyn.nn.projection`);
* ``budget = "volfrac"`` (the condition the designs' mean must equal) and ``filter_by = "rmin"``
  (the condition that is the filter's radius): every design spends exactly its budget
  (:class:`amorsyn.nn.budget.BudgetedDecoder`);
* with a budget, ``latent = k``: the designs come from a bounded region of the data's first ``k``
  principal directions (:class:`amorsyn.nn.latent.LatentDecoder`; ``latent_trust``, spreads of the
  data it may go, 3 by default; ``latent_sharpness``, 12) instead of from every pixel;
* ``features = "<name>"``: the problem's known function of its goals, read by the encoder and
  the surrogate (:meth:`EngiBenchProblem.goal_features`);
* ``factory = "module:function"``: the user's own network, ``function(problem, data, **rest)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from torch import nn

from ...errors import ProblemError
from ...nn.budget import BudgetedDecoder
from ...nn.convnets import ConvDecoder, ConvSurrogate
from ...nn.latent import LatentDecoder, PCADesignSpace
from ...nn.nets import BoxOutput, ConditionedMLP, standardized_mlp
from ...nn.projection import FilteredProjection
from ...problem.registry import resolve_reference

if TYPE_CHECKING:
    from .problem import EngiBenchProblem


def factory(architecture: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """(the user's network function named by ``factory``, or None; the rest of the architecture)."""
    rest = dict(architecture)
    ref = rest.pop("factory", None)
    return (None if ref is None else resolve_reference(str(ref), ProblemError, "network factory")), rest


def surrogate(problem: EngiBenchProblem, data: Any | None, arch: dict[str, Any]) -> nn.Module:
    samples = {} if data is None else {"theta": data.theta, "conditions": problem.conditions(data.g), "u": data.u}
    if len(problem.design_shape) == 2:
        options: dict[str, Any] = {"channels": tuple(arch.get("channels", (16, 32, 64)))}
        options.update(hidden=tuple(arch.get("hidden", (128,))), log_output=problem.log_objective, **samples)
        options.update(problem.surrogate_inputs(arch))  # condition maps and features: none by default
        return ConvSurrogate(problem.design_shape, problem.condition_dim, problem.realization_shape, **options)
    hidden = tuple(arch.get("hidden", (256, 256)))
    return ConditionedMLP(problem.design_shape, problem.condition_dim, problem.realization_shape, hidden, **samples)


def encoder(problem: EngiBenchProblem, data: Any | None, arch: dict[str, Any]) -> nn.Module:
    low, high = problem.design_bounds()
    goals = None if data is None else data.g
    if len(problem.design_shape) == 2 and "budget" in arch:
        return budgeted_encoder(problem, data, arch)
    if "latent" in arch:
        raise ProblemError(f"{problem.name}: a latent design space needs a budget (architecture.budget)")
    if len(problem.design_shape) == 2:
        radius, projection = float(arch.get("filter_radius", 0.0)), arch.get("projection_beta")
        decoder = conv_decoder(
            problem,
            goals,
            arch,
            initial_design=None if data is None else float(np.mean(data.theta)),
            filter_radius=0.0 if projection else radius,
        )
        if not projection:
            return decoder
        # the filter, then a Heaviside projection sharpened from beta_start to beta_end over the epochs
        beta_start, beta_end = (float(b) for b in projection)
        return FilteredProjection(decoder, low, high, radius=radius, beta_start=beta_start, beta_end=beta_end)
    hidden = tuple(arch.get("hidden", (256, 256)))
    return standardized_mlp(problem.goal_shape, problem.design_shape, hidden, x=goals, output=BoxOutput(low, high))


def conv_decoder(problem: EngiBenchProblem, goals: np.ndarray | None, arch: dict[str, Any], **options: Any):
    low, high = problem.design_bounds()
    channels, hidden = tuple(arch.get("channels", (64, 32, 16))), tuple(arch.get("hidden", (128,)))
    return ConvDecoder(
        problem.goal_shape[0],
        problem.design_shape,
        low,
        high,
        channels=channels,
        hidden=hidden,
        goals=goals,
        features=problem.goal_features(arch.get("features")),
        **options,
    )


def latent_decoder(problem: EngiBenchProblem, data: Any | None, arch: dict[str, Any]) -> LatentDecoder:
    """The data's first ``latent`` principal directions (an empty space, for a checkpoint to fill,
    without data), an MLP onto them from the goals."""
    k = arch["latent"]
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ProblemError(f"{problem.name}: architecture.latent must be a whole number of directions, got {k!r}")
    space = PCADesignSpace.for_designs(problem.design_shape, None if data is None else data.theta, k)
    return LatentDecoder(
        problem.goal_shape[0],
        space,
        tuple(arch.get("hidden", (256, 256))),
        goals=None if data is None else data.g,
        features=problem.goal_features(arch.get("features")),
        trust=float(arch.get("latent_trust", 3.0)),
        sharpness=float(arch.get("latent_sharpness", 12.0)),
    )


def budgeted_encoder(problem: EngiBenchProblem, data: Any | None, arch: dict[str, Any]) -> nn.Module:
    """``budget``: the condition the designs' mean must equal (a volume fraction), exactly;
    ``filter_by``: the condition that is the density filter's radius, or ``filter_radius``."""
    low, high = problem.design_bounds()
    if np.any(low != 0) or np.any(high != 1):
        raise ProblemError(f"{problem.name}: a budgeted encoder needs densities in [0, 1]")
    names = problem.condition_names
    for key in ("budget", "filter_by"):
        if key in arch and arch[key] not in names:
            raise ProblemError(f"{problem.name}: {key} must name a condition ({', '.join(names)}), got {arch[key]!r}")
    by = arch.get("filter_by")
    if "latent" in arch:
        decoder: nn.Module = latent_decoder(problem, data, arch)
    else:
        decoder = conv_decoder(problem, None if data is None else data.g, arch)
    return BudgetedDecoder(
        decoder,
        names.index(arch["budget"]),
        radius_index=None if by is None else names.index(by),
        radius=float(arch.get("filter_radius", 0.0)),
    )

"""Goals that condition the simulator (:class:`amorsyn.problem.Conditioned`): the calls the core
makes alike for problems with and without conditions.

For a problem without conditions each helper is exactly the call it stands for (``model(theta)``,
``problem.simulate(theta)``), so nothing such a problem computes moves; for a conditioned one it
adds the goals' conditions: ``model(theta, c)``, ``problem.simulate(theta, c)``.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from torch import Tensor

from ..errors import ProblemError
from .base import AbstractProblem
from .protocols import Conditioned, check_conditions


def is_conditioned(problem: Any) -> bool:
    """Whether the problem's goals condition its simulator."""
    return isinstance(problem, Conditioned)


def condition_args(problem: Any, g: Any) -> tuple[Any, ...]:
    """The extra arguments of a realization map for goals ``g``: ``()`` without conditions, else
    ``(conditions(g),)`` of ``g``'s kind (array or tensor)."""
    return (problem.conditions(g),) if isinstance(problem, Conditioned) else ()


def realized(problem: Any, model: Any, theta: Tensor, g: Tensor) -> Tensor:
    """``model(theta)``, or ``model(theta, conditions(g))`` for a conditioned problem: the
    surrogate's (or a true-gradient map's) realization of designs ``theta`` for goals ``g``."""
    return model(theta, *condition_args(problem, g))


def bound_to_goals(problem: Any, model: Any, g: Tensor) -> Any:
    """``model`` itself without conditions, else the map ``theta -> model(theta, conditions(g))``
    for designs row-aligned with ``g`` (what optimizers that call ``realize(theta)`` take)."""
    if not isinstance(problem, Conditioned):
        return model
    c = problem.conditions(g)
    return lambda theta: model(theta, c.to(theta.dtype) if isinstance(c, Tensor) else c)


def goal_conditions(problem: AbstractProblem, g: Any) -> np.ndarray | None:
    """The conditions ``(n, condition_dim)`` of goals ``g`` as float64, or None without conditions."""
    if not isinstance(problem, Conditioned):
        return None
    if g is None:
        raise ProblemError(f"{problem.name} conditions its simulator on the goals: give the designs' goals")
    conditions = np.asarray(problem.conditions(np.asarray(g, dtype=np.float64)), dtype=np.float64)
    check_conditions(problem, conditions)
    return conditions


def simulate_under(problem: AbstractProblem, theta: np.ndarray, conditions: np.ndarray | None) -> np.ndarray:
    """``problem.simulate(theta)``, or ``problem.simulate(theta, conditions)`` when given."""
    if conditions is None:
        return problem.simulate(theta)
    return cast(Any, problem).simulate(theta, conditions)


def conditioned_goal(
    problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, rng: np.random.Generator, conditions: np.ndarray | None
) -> np.ndarray:
    """``problem.goal(theta, u, rng)``, or with ``conditions=`` for a conditioned problem."""
    if conditions is None:
        return problem.goal(theta, u, rng)
    return cast(Any, problem).goal(theta, u, rng, conditions=conditions)

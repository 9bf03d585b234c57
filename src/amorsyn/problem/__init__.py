"""The problem contract: the abstract problem, its optional protocols and the registry of problems.

``from amorsyn.problem import AbstractProblem`` is how a problem file starts; the names below are
the contract's whole public surface.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._exports import lazy_exports

if TYPE_CHECKING:
    from .base import (
        GOAL_LIMIT,
        AbstractProblem,
        BoundedConditions,
        Calibratable,
        Conditioned,
        DeploymentGoals,
        ExtraParts,
        ProblemError,
        SimulatedSamples,
        TrueGradients,
        check_conditions,
        deployment_families,
        extra_parts,
        goal_set,
        goal_sets,
        true_realization_model,
    )
    from .sections import PanelFigure, ReportSection

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "GOAL_LIMIT": "base",
        "AbstractProblem": "base",
        "BoundedConditions": "base",
        "Calibratable": "base",
        "Conditioned": "base",
        "DeploymentGoals": "base",
        "ExtraParts": "base",
        "ProblemError": "base",
        "SimulatedSamples": "base",
        "TrueGradients": "base",
        "check_conditions": "base",
        "deployment_families": "base",
        "extra_parts": "base",
        "goal_set": "base",
        "goal_sets": "base",
        "true_realization_model": "base",
        "PanelFigure": "sections",
        "ReportSection": "sections",
    },
)

__all__ = [
    "AbstractProblem",
    "BoundedConditions",
    "Calibratable",
    "Conditioned",
    "DeploymentGoals",
    "ExtraParts",
    "GOAL_LIMIT",
    "PanelFigure",
    "ProblemError",
    "ReportSection",
    "SimulatedSamples",
    "TrueGradients",
    "check_conditions",
    "deployment_families",
    "extra_parts",
    "goal_set",
    "goal_sets",
    "true_realization_model",
]

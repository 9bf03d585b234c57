"""The problem contract: the abstract problem, its optional protocols and the registry of problems.

``from amorsyn.problem import AbstractProblem`` is how a problem file starts; the names below are
the contract's whole public surface.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._exports import lazy_exports

if TYPE_CHECKING:
    from .base import GOAL_LIMIT, AbstractProblem, ProblemError
    from .bounds import Bounds
    from .protocols import (
        BoundedConditions,
        Calibratable,
        Conditioned,
        DeploymentGoals,
        ExtraParts,
        ReportSections,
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
        "Bounds": "bounds",
        "BoundedConditions": "protocols",
        "Calibratable": "protocols",
        "Conditioned": "protocols",
        "DeploymentGoals": "protocols",
        "ExtraParts": "protocols",
        "ReportSections": "protocols",
        "ProblemError": "base",
        "SimulatedSamples": "protocols",
        "TrueGradients": "protocols",
        "check_conditions": "protocols",
        "deployment_families": "protocols",
        "extra_parts": "protocols",
        "goal_set": "protocols",
        "goal_sets": "protocols",
        "true_realization_model": "protocols",
        "PanelFigure": "sections",
        "ReportSection": "sections",
    },
)

__all__ = [
    "AbstractProblem",
    "Bounds",
    "BoundedConditions",
    "Calibratable",
    "Conditioned",
    "DeploymentGoals",
    "ExtraParts",
    "ReportSections",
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

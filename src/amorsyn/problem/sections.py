"""What a problem's report section hands the report: its markdown, the figures to draw and the
files to write (:class:`amorsyn.problem.protocols.ReportSections`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PanelFigure:
    """A figure a report section asks for: one row per goal, one column per design set, each
    sample drawn by ``problem.draw`` from its stored true realization.

    Attributes:
        file: its file name under the report's ``figures/``.
        goals: ``(k, *goal_shape)``.
        designs, realizations: column title -> ``(k, *design_shape)`` and ``(k, *realization_shape)``.
    """

    file: str
    goals: np.ndarray
    designs: dict[str, np.ndarray]
    realizations: dict[str, np.ndarray]


@dataclass
class ReportSection:
    """A problem's section of ``results.md``: its markdown, the figures it shows (drawn by the
    report before it writes the text) and tables it writes beside it (path under the reproduce
    directory -> text)."""

    markdown: str
    figures: list[PanelFigure] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)

"""The figure of ``amorsyn plan`` (``plan.png``): target, unplanned fiber and planned fiber."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .targets import UNITS

_SCATTER_SPACING_UNITS = 0.01  # model units between the fiber points drawn (halved below)

__all__ = ["plot_plan"]


def plot_plan(
    path: Path,
    target: np.ndarray,
    unplanned: np.ndarray,
    planned: np.ndarray,
    design: np.ndarray,
    chamfer_unplanned: float,
    chamfer_planned: float,
    units: str,
) -> Path:
    """Two panels, printing the target itself and the planned path, each fiber coloured by its
    distance to the target; every array ``(k, 2)`` in ``units``, the Chamfer distances too."""
    from scipy.spatial import KDTree

    from ...problems.extruder_path.problem import fiber_points
    from ...report import pyplot

    plt = pyplot()
    tree = KDTree(target)
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), sharex=True, sharey=True)
    vmax = max(chamfer_unplanned * 3, 1e-9)
    for ax, fiber, title, chamfer in (
        (axes[0], unplanned, "without planning (print the target)", chamfer_unplanned),
        (axes[1], planned, "planned extruder path", chamfer_planned),
    ):
        ax.plot(*target.T, color="k", ls="--", lw=1, alpha=0.6, label="target")
        if fiber is planned:
            ax.plot(*design.T, color="C3", lw=0.8, label="extruder path")
        dense = fiber_points(fiber[None], 0.5 * _SCATTER_SPACING_UNITS / UNITS[units])[0]
        distance, _ = tree.query(dense)
        points = ax.scatter(*dense.T, c=distance, s=2, cmap="viridis", vmin=0, vmax=vmax, label="laid fiber")
        ax.set_title(f"{title}\nChamfer {chamfer:.4g} {units}", fontsize=9)
        ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="best")
    fig.colorbar(points, ax=axes, shrink=0.8, label=f"fiber point to target ({units})")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

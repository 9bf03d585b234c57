"""The figures of ``amorsyn plan``: ``plan.png`` of one target (:func:`plot_plan`), and of a job
``preview.png`` (:func:`plot_job`) and ``paths.png`` (:func:`plot_job_paths`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .targets import UNITS

_SCATTER_SPACING_UNITS = 0.01  # model units between the fiber points drawn (halved below)

__all__ = ["plot_job", "plot_job_paths", "plot_plan"]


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


def plot_job(
    path: Path,
    targets: list[np.ndarray],
    fibers: list[np.ndarray],
    extruder_paths: list[np.ndarray],
    bed: tuple[float, float],
    names: list[str],
) -> Path:
    """``preview.png``: the whole job on the bed (mm): every target, its planned fiber, and the
    travel moves from the bed's origin through the paths in printing order (numbered)."""
    from matplotlib.patches import Rectangle

    from ...report import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, max(3.0, min(10.0, 7 * bed[1] / bed[0]))))
    ax.add_patch(Rectangle((0, 0), bed[0], bed[1], fill=False, color="0.6", lw=1))
    position = np.zeros(2)
    for k, (target, fiber, extruder) in enumerate(zip(targets, fibers, extruder_paths, strict=True)):
        ax.plot(*target.T, color="k", ls="--", lw=0.8, alpha=0.6, label="target" if k == 0 else None)
        ax.plot(*fiber.T, color="C0", lw=1.2, label="planned fiber" if k == 0 else None)
        ax.plot(*np.stack([position, extruder[0]]).T, color="C1", lw=0.8, ls=":", label="travel" if k == 0 else None)
        ax.annotate(f"{k + 1}", extruder[0], fontsize=7, color="C3")
        position = extruder[-1]
    ax.set_title(f"{len(targets)} fiber paths, numbered in printing order; travel from the origin", fontsize=9)
    ax.set_xlim(-0.02 * bed[0], 1.02 * bed[0])
    ax.set_ylim(-0.02 * bed[1], 1.02 * bed[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_job_paths(
    path: Path, plans: list[list[np.ndarray]], names: list[str], chamfers: list[tuple[float, float]]
) -> Path:
    """``paths.png``: a panel per path (mm): target, extruder path, unplanned and planned fiber.

    ``plans`` holds per path ``[extruder path, planned fiber, unplanned fiber, target]``; ``chamfers``
    the (unplanned, planned) Chamfer distances.
    """
    from ...report import pyplot

    plt = pyplot()
    n = len(plans)
    cols = min(n, 5)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_axis_off()
    for k, (ax, (design, planned, unplanned, target), name, (c_un, c_pl)) in enumerate(
        zip(axes.flat, plans, names, chamfers, strict=False)
    ):
        ax.plot(*target.T, color="k", ls="--", lw=0.8, alpha=0.6, label="target")
        ax.plot(*design.T, color="C3", lw=0.6, label="extruder path")
        ax.plot(*unplanned.T, color="0.6", lw=0.8, label="unplanned fiber")
        ax.plot(*planned.T, color="C0", lw=1.0, label="planned fiber")
        size = np.ptp(np.concatenate([target, design]), axis=0)
        ax.set_title(
            f"{k + 1}. {name}, {size[0]:.0f} x {size[1]:.0f} mm\nChamfer {c_pl:.3g} mm (unplanned {c_un:.3g})",
            fontsize=7,
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xticks([])  # no tick labels: the panels' sizes are in their titles (and ticks are slow)
        ax.set_yticks([])
    axes.flat[0].legend(fontsize=5, loc="best")
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=1 - 0.35 / rows, wspace=0.08, hspace=0.35)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

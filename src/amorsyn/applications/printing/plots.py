"""The figures of ``amorsyn plan``: ``plan.png`` of one target (:func:`plot_plan`), and of a job
``preview.png`` (:func:`plot_job`) and ``paths.png`` (:func:`plot_job_paths`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...pipeline.report import pyplot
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
    *,
    drawing: list[np.ndarray] | None = None,
) -> Path:
    """``preview.png``: the whole job on the bed (mm): the drawing as read (every selected path,
    skipped ones too, in grey), every target, its planned fiber, and the travel moves from the
    bed's origin through the paths in printing order (numbered)."""
    from matplotlib.patches import Rectangle

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, max(3.0, min(10.0, 7 * bed[1] / bed[0]))))
    ax.add_patch(Rectangle((0, 0), bed[0], bed[1], fill=False, color="0.6", lw=1))
    for k, curve in enumerate(drawing or []):
        ax.plot(*np.asarray(curve).T, color="0.75", lw=2.0, label="drawing as read" if k == 0 else None)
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
    """``paths.png``: a cell per path: target, extruder path, unplanned and planned fiber, each path
    scaled to fill its cell (its size in mm in the cell's label).

    ``plans`` holds per path ``[extruder path, planned fiber, unplanned fiber, target]`` in mm;
    ``chamfers`` the (unplanned, planned) Chamfer distances. The cells share one set of axes: a
    figure of many small axes takes seconds to draw.
    """

    plt = pyplot()
    n = len(plans)
    cols = min(n, 5)
    rows = -(-n // cols)
    fig, ax = plt.subplots(figsize=(2.6 * cols, 2.7 * rows))
    styles = (
        ("k", "--", 0.8, "target"),
        ("C3", "-", 0.6, "extruder path"),
        ("0.6", "-", 0.8, "unplanned fiber"),
        ("C0", "-", 1.0, "planned fiber"),
    )
    for k, (curves, name, (c_un, c_pl)) in enumerate(zip(plans, names, chamfers, strict=True)):
        design, planned, unplanned, target = curves
        every = np.concatenate(curves)
        low, size = every.min(axis=0), np.ptp(every, axis=0)
        scale = 0.8 / max(float(size.max()), 1e-9)  # the cell is 1 x 1, the path 0.8 across
        origin = np.array([k % cols, -(k // cols)]) + 0.5 - 0.5 * scale * size
        for curve, (color, ls, lw, label) in zip((target, design, unplanned, planned), styles, strict=True):
            ax.plot(*((curve - low) * scale + origin).T, color=color, ls=ls, lw=lw, label=label if k == 0 else None)
        ax.text(
            k % cols + 0.5,
            -(k // cols) + 1.0,
            f"{k + 1}. {name}, {size[0]:.0f} x {size[1]:.0f} mm\nChamfer {c_pl:.3g} mm (unplanned {c_un:.3g})",
            ha="center",
            va="top",
            fontsize=7,
        )
    ax.set_xlim(0, cols)
    ax.set_ylim(-rows + 1, 1.05)
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.legend(fontsize=6, loc="lower right", ncols=4, bbox_to_anchor=(1.0, 1.0))
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.93)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

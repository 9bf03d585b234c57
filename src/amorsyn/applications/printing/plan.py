"""One target fiber shape in, a planned extruder path (CSV and G-code) out, and the fiber laying
that ``amorsyn plan`` (:mod:`.job`), the studio and this function share.

:func:`plan` plans one target (the command plans whole drawings: :func:`.job.plan_job`). It
reads a target (:func:`.targets.read_target`: a CSV of x,y points or the first path of an SVG
file), checks that one print can lay it (:func:`.targets.check_target`), runs a trained encoder
on it (optionally refined by a few BFGS steps through the surrogate stored beside the encoder),
lays the fiber of both the planned path and the target itself with the true simulator, and
writes into the output directory:

* ``extruder_path.csv`` -- the planned extruder path, x,y per line, in the target's units;
* ``extruder_path.gcode`` -- the same path as G1 moves (:func:`.gcode.write_gcode`: G21
  millimetres, or G20 inches for ``units="in"``), absolute positioning, at ``feed_rate``; the
  path's first point is put at ``origin`` on the bed (default: where the target file puts it).
  Fiber feed and cutting are printer-specific and not written;
* ``fiber_planned.csv`` / ``fiber_unplanned.csv`` -- the fibers laid by the planned path and by
  the target itself (no planning), x,y per line, in the target's units;
* ``plan.png`` -- target, unplanned fiber and planned fiber, coloured by distance to the target
  (:func:`.plots.plot_plan`);
* ``plan.json`` -- ``{"chamfer_planned", "chamfer_unplanned", "n_points", "seconds", ...}``: the
  Chamfer distances (Eq. 8, in the target's units) of the two fibers to the target, the points of
  the planned path, and the planning time (encoder and refinement) in seconds.

``units`` names the unit of the target file: ``mm`` (default), ``cm``, ``in`` or ``unit`` (the
networks' 10 cm; see :mod:`.targets`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...data.files import atomic_write_text
from ...judge.evaluation import candidates_method, network_method
from ...judge.refine import refined_method
from ...problems.extruder_path import geometry
from ...problems.extruder_path.materials import MATERIALS, load_material
from ...store.checkpoints import CheckpointError, load_companion_surrogate, load_model
from ...store.shipped import SHIPPED
from .gcode import write_gcode
from .plots import plot_plan
from .targets import UNITS, check_target, read_target

DENSIFY_STEP = 0.005
"""Extra points inserted along a path before laying it, so the output fiber is dense (model units)."""

__all__ = ["chamfer_points", "laid_fiber", "laid_fibers", "lay_paths", "load_planner", "plan", "write_points"]


def load_planner(
    material: str = "carbon-fiber",
    model_dir: str | Path | None = None,
    *,
    simulator: str = "leash",
    refine_steps: int = 0,
    corrections: int = 0,
):
    """(synthesize, problem, model_dir): the encoder as a goals -> designs map and the problem that lays
    fibers with ``material`` and ``simulator``.

    Without ``model_dir`` the encoder shipped for the material is used
    (``amorsyn/store/shipped/extruder-path-<material>/encoder``). A multi-head encoder is ranked by its
    companion surrogate; ``refine_steps`` adds BFGS steps through that surrogate, ``corrections``
    K repeats them K times, each checked and corrected by laying the fiber with ``simulator``.
    """
    from ...problems.extruder_path.problem import ExtruderPath

    if model_dir is None:
        if material not in MATERIALS:
            raise ValueError(
                f"amorsyn ships encoders only for {', '.join(MATERIALS)}; for the preset "
                f"{material!r} pass the run directory of an encoder trained for it"
            )
        model_dir = SHIPPED / f"extruder-path-{material}" / "encoder"
        if not (model_dir / "model.pt").is_file():
            raise ValueError(f"no trained encoder is shipped for {material} ({model_dir}); pass a run directory")
    model_dir = Path(model_dir)
    model, trained_for, meta = load_model(model_dir, role=("encoder", "direct-learning"))
    if not isinstance(trained_for, ExtruderPath):
        raise CheckpointError(f"{model_dir} holds a model of problem {meta['problem']!r}, not extruder-path")
    problem = ExtruderPath(
        **{**trained_for.config(), "material": str(material), "simulator": simulator, "objective": "train"}
    )
    multi = "candidates" in (meta.get("architecture") or {})
    if not (multi or refine_steps):  # the encoder alone: no surrogate to load
        return network_method(model), problem, model_dir
    surrogate = load_companion_surrogate(model_dir, problem)
    synthesize = candidates_method(problem, model, surrogate) if multi else network_method(model)
    if refine_steps:
        synthesize = refined_method(problem, synthesize, surrogate, int(refine_steps), corrections=int(corrections))
    return synthesize, problem, model_dir


# ---- planning -----------------------------------------------------------------------------------
def plan(
    target: str | Path | np.ndarray,
    out_dir: str | Path,
    *,
    material: str = "carbon-fiber",
    model_dir: str | Path | None = None,
    refine_steps: int = 0,
    corrections: int = 0,
    simulator: str = "leash",
    units: str = "mm",
    feed_rate: float | None = None,
    origin: Sequence[float] | None = None,
) -> dict[str, Any]:
    """Plan the extruder path that lays fiber along ``target`` and write the files of the module docstring.

    Args:
        target: a CSV or SVG file (:func:`read_target`), or points ``(k, 2)`` in ``units``.
        out_dir: output directory (created).
        material: ``carbon-fiber``, ``kevlar`` or a preset TOML file: the fiber the check simulates.
        model_dir: encoder run directory (default: the encoder shipped for ``material``).
        refine_steps: BFGS steps through the surrogate after the encoder (refine after amortize).
        corrections: rounds of ``refine_steps`` steps, each checked by laying the fiber with the true
            simulator and through the surrogate shifted by its misfit (needs ``refine_steps``).
        simulator: true simulator laying the fibers (``leash`` or ``bullet``).
        units: unit of the target: ``mm``, ``cm``, ``in`` or ``unit`` (1 unit = 10 cm).
        feed_rate: G-code feed rate, G-code units per minute (default 360 mm/min or 14.17 in/min).
        origin: bed position (G-code units) of the path's first point; default: as in the target.

    Returns:
        The contents of ``plan.json``.

    Raises:
        ValueError: a bad target, unit or model, with a one-line message.
    """
    t_start = time.perf_counter()
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    if refine_steps < 0:
        raise ValueError(f"refine_steps must be >= 0, got {refine_steps}")
    if corrections < 0 or (corrections and not refine_steps):
        raise ValueError(
            f"corrections must be >= 0 and need refine_steps > 0, got {corrections} with refine_steps {refine_steps}"
        )
    from ...problems.extruder_path.problem import uniform_resample

    raw = read_target(target, units) if isinstance(target, (str, Path)) else np.asarray(target, dtype=np.float64)
    points = check_target(raw, load_material(str(material)), units)  # model units
    synthesize, problem, model_dir = load_planner(
        material, model_dir, simulator=simulator, refine_steps=refine_steps, corrections=corrections
    )
    start = points[0].copy()
    goal = uniform_resample((points - start)[None], problem.n_points)  # (1, n, 2)
    t0 = time.perf_counter()
    design = np.asarray(synthesize(goal), dtype=np.float64)[0]
    seconds = time.perf_counter() - t0

    planned, unplanned = laid_fibers(
        problem, [design, points - start], ["the planned extruder path", "the target itself (unplanned)"]
    )
    scale = UNITS[units]  # model units per target unit
    target_points = goal[0]
    chamfer_planned = geometry.chamfer_distance(chamfer_points(planned), target_points) / scale
    chamfer_unplanned = geometry.chamfer_distance(chamfer_points(unplanned), target_points) / scale

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    to_file = lambda p: (p + start) / scale  # noqa: E731 - model frame -> target file frame
    write_points(out / "extruder_path.csv", to_file(design))
    write_points(out / "fiber_planned.csv", to_file(planned))
    write_points(out / "fiber_unplanned.csv", to_file(unplanned))
    write_gcode(
        out / "extruder_path.gcode",
        to_file(design),
        units=units,
        feed_rate=feed_rate,
        origin=origin,
        comment=f"amorsyn plan: {Path(str(target)).name if isinstance(target, (str, Path)) else 'points'}, "
        f"material {material}",
    )
    plot_plan(
        out / "plan.png",
        to_file(target_points),
        to_file(unplanned),
        to_file(planned),
        to_file(design),
        chamfer_unplanned,
        chamfer_planned,
        units,
    )
    summary = {
        "chamfer_planned": float(chamfer_planned),
        "chamfer_unplanned": float(chamfer_unplanned),
        "n_points": int(len(design)),
        "seconds": float(seconds),
        "seconds_total": float(time.perf_counter() - t_start),
        "units": units,
        "material": str(material),
        "model": str(model_dir),
        "refine_steps": int(refine_steps),
        "corrections": int(corrections),
        "target_length": float(np.hypot(*np.diff(points, axis=0).T).sum() / scale),
    }
    atomic_write_text(out / "plan.json", json.dumps(summary, indent=2) + "\n")
    return summary


def densify(path: np.ndarray, step: float = DENSIFY_STEP) -> np.ndarray:
    """The same polyline with points inserted at most ``step`` apart (its vertices kept).

    Segment ``a -> b`` cut into ``k = ceil(|b - a| / step)`` pieces (at least one) gets the points
    ``a + (j / k) (b - a)``, ``j = 1..k``, the last one ``b`` itself: ``np.linspace``'s values,
    computed for every segment at once (a Python loop would pay its overhead per segment)."""
    path = np.asarray(path, dtype=np.float64)
    a, b = path[:-1], path[1:]
    pieces = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / step)).astype(np.intp)
    owner = np.repeat(np.arange(len(a)), pieces)  # the segment of each new point
    j = np.arange(1, len(owner) + 1) - np.repeat(np.cumsum(pieces) - pieces, pieces)  # 1..k in each
    k = pieces[owner]
    fraction = np.where(j == k, 1.0, j * (1.0 / k))
    return np.concatenate([path[:1], a[owner] + fraction[:, None] * (b - a)[owner]])


def laid_fiber(problem: Any, path: np.ndarray, what: str = "the path") -> np.ndarray:
    """The fiber the true simulator lays along ``path`` (model units), as a dense polyline.

    The path is densified first (the nozzle's route is unchanged), so the touchdown points paired
    with its points trace the fiber closely; repeated touchdowns (the slack start) are dropped.

    Raises:
        ValueError: the simulator failed or laid no finite fiber: one line naming ``what`` (e.g.
            "the planned fiber of path 'p1'"), the simulator's own cause and what to change.
    """
    return _distinct(_lay_dense(problem, densify(np.asarray(path, dtype=np.float64)), what))


def _lay_dense(problem: Any, dense: np.ndarray, what: str) -> np.ndarray:
    """The touchdown paired with every point of a densified path, or the one-line error of :func:`laid_fiber`."""
    engine = getattr(problem, "simulator", "leash")
    hint = "scale the drawing or simplify the path" + ("" if engine == "leash" else ", or try --simulator leash")
    try:
        u = problem.lay(dense[None], strict=True)[0]
    except (RuntimeError, ValueError, ArithmeticError) as e:  # the engines' failures (Bullet's is a RuntimeError)
        cause = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"the {engine} simulator could not lay {what}: {cause}; {hint}") from None
    if not np.isfinite(u).all():
        raise ValueError(f"the {engine} simulator laid no finite fiber along {what}; {hint}")
    return u


def _distinct(u: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.any(np.abs(np.diff(u, axis=0)) > 1e-12, axis=1)])
    return u[keep]


def lay_paths(
    problem: Any, paths: Sequence[np.ndarray], whats: Sequence[str]
) -> list[tuple[np.ndarray, np.ndarray] | str]:
    """Per path, ``(fiber, out)`` or the simulator's one-line error (:func:`laid_fiber`'s) as text.

    ``fiber`` is the laid fiber as :func:`laid_fiber` gives it; ``out`` the fiber length (model
    units) that has left the nozzle when it reaches each vertex of the path: the fiber laid (the
    arc length of the touchdowns up to that vertex's place in the densified path) and the free
    span from the last touchdown up to the nozzle (its horizontal length), never decreasing. At
    the end the last value is the fiber the path takes, the span still hanging included. The leash
    lays all paths in one batch (as :func:`laid_fibers`); a failed batch, or a path that fails in
    it, is laid alone, so one path's failure never costs the others theirs."""
    paths = [np.asarray(p, dtype=np.float64) for p in paths]
    dense = [densify(p) for p in paths]
    at_vertex = [
        np.concatenate([[0], np.cumsum(np.maximum(1, np.ceil(np.hypot(*np.diff(p, axis=0).T) / DENSIFY_STEP)))]).astype(
            np.intp
        )
        for p in paths
    ]
    batch = None
    if getattr(problem, "simulator", "leash") == "leash" and len(paths) > 1:
        count = max(len(d) for d in dense)
        try:
            batch = problem.lay(
                np.stack([np.concatenate([d, np.repeat(d[-1:], count - len(d), axis=0)]) for d in dense])
            )
        except (RuntimeError, ValueError, ArithmeticError):
            batch = None
    out: list[tuple[np.ndarray, np.ndarray] | str] = []
    for k, (d, what) in enumerate(zip(dense, whats, strict=True)):
        u = batch[k] if batch is not None and np.isfinite(batch[k]).all() else None
        if u is None:
            try:
                u = _lay_dense(problem, d, what)
            except ValueError as e:
                out.append(str(e))
                continue
        touchdowns = u[: len(d)]
        run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(touchdowns, axis=0).T))])
        span = np.hypot(*(d - touchdowns).T)  # the fiber between the last touchdown and the nozzle
        out.append((_distinct(u), np.maximum.accumulate((run + span)[at_vertex[k]])))
    return out


def laid_fibers(problem: Any, paths: Sequence[np.ndarray], whats: Sequence[str]) -> list[np.ndarray]:
    """:func:`laid_fiber` of every path, the same fibers, for ``amorsyn plan``, print jobs and the studio.

    The leash lays them in one batch, since it steps every path of a batch together (two fibers
    cost about one): each densified path is padded to the batch's length by repeating its last
    point, where the nozzle rests, which lays nothing more (the touchdowns there are the fiber's
    end and are dropped). Other simulators lay path after path. If the batch fails, the paths are
    laid one by one, so that the error names the path that fails."""
    paths = [np.asarray(p, dtype=np.float64) for p in paths]
    if getattr(problem, "simulator", "leash") != "leash" or len(paths) < 2:
        return [laid_fiber(problem, p, what) for p, what in zip(paths, whats, strict=True)]
    dense = [densify(p) for p in paths]
    count = max(len(d) for d in dense)
    try:
        u = problem.lay(np.stack([np.concatenate([d, np.repeat(d[-1:], count - len(d), axis=0)]) for d in dense]))
    except (RuntimeError, ValueError, ArithmeticError):
        u = None
    fibers = []
    for k, (path, what) in enumerate(zip(paths, whats, strict=True)):
        if u is None or not np.isfinite(u[k]).all():
            fibers.append(laid_fiber(problem, path, what))  # raises the one-line error naming the path
            continue
        keep = np.concatenate([[True], np.any(np.abs(np.diff(u[k], axis=0)) > 1e-12, axis=1)])
        fibers.append(u[k][keep])
    return fibers


def chamfer_points(fiber: np.ndarray) -> np.ndarray:
    """A fiber polyline as points every 0.01 model units, as the metric samples it."""
    from ...problems.extruder_path.problem import CHAMFER_SPACING, fiber_points

    return fiber_points(fiber[None], CHAMFER_SPACING)[0]


def write_points(path: Path, points: np.ndarray) -> None:
    """A polyline as a CSV file, ``x,y`` header then one point per line (atomic)."""
    lines = ["x,y"] + [f"{x:.6f},{y:.6f}" for x, y in points]
    atomic_write_text(path, "\n".join(lines) + "\n")

"""``amorsyn plan DRAWING --printer PROFILE --out DIR``: every fiber path of a drawing -> one printer program.

:func:`plan_job` reads a drawing (:mod:`.drawings`: SVG, DXF or CSV, in millimetres), keeps the
paths selected by id or layer, places it on the bed (``origin``: where the drawing's origin goes),
orders the paths for short travel (:mod:`.ordering`), checks every path (at least the printer's
minimum fiber length, inside its bed, within the fiber one print lays, no self-intersection),
plans them all in one batch through the encoder, lays the planned and unplanned fibers with the
true simulator, checks the planned extruder paths stay on the bed, and only then writes into the
output directory (each file atomically; nothing is written when a check fails):

* ``job.gcode`` -- the program of the whole job for the printer profile (:func:`.gcode.job_gcode`);
* ``paths/NN-NAME/extruder_path.csv``, ``fiber_planned.csv``, ``fiber_unplanned.csv`` -- per path, in
  printing order NN, x,y in mm on the bed;
* ``plan.json`` -- ``{"job": {...}, "paths": [{...}, ...]}``: the job summary (paths, fiber and
  travel lengths, planning seconds, ...) and per path its name, layers, drawing index, whether it is
  closed, its lengths and the Chamfer distances (mm) of the planned and unplanned fibers;
* ``preview.png`` -- the whole job on the bed: targets, planned fibers, travel moves;
  ``paths.png`` -- one panel per path: target, extruder path, planned and unplanned fiber.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...data import atomic_write_text
from .drawings import DrawingPath, read_drawing, select_paths
from .gcode import job_gcode
from .ordering import order_paths, oriented, travel_length
from .plan import chamfer_points, laid_fibers, load_planner, write_points
from .plots import plot_job, plot_job_paths
from .profiles import load_profile
from .targets import UNITS, check_target

MM = UNITS["mm"]  # model units per millimetre

__all__ = ["plan_job"]


def plan_job(
    drawing: str | Path,
    out_dir: str | Path,
    *,
    printer: str | Path = "generic-marlin",
    material: str = "carbon-fiber",
    model_dir: str | Path | None = None,
    refine_steps: int = 0,
    corrections: int = 0,
    simulator: str = "leash",
    units: str = "mm",
    path_ids: Sequence[str] | None = None,
    layers: Sequence[str] | None = None,
    origin: Sequence[float] | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Plan every selected path of ``drawing`` for ``printer`` and write the files of the module docstring.

    Args:
        drawing: an SVG, DXF or CSV file (:func:`.drawings.read_drawing`).
        out_dir: output directory (created).
        printer: a shipped profile name or a profile TOML file (:func:`.profiles.load_profile`).
        material, model_dir, refine_steps, corrections, simulator: as :func:`.plan.plan`.
        units: unit of a CSV drawing and of drawings without a physical size.
        path_ids, layers: plan only these paths (SVG ids, DXF handles) or the paths in these layers.
        origin: bed position (mm) of the drawing's origin (default ``(0, 0)``: drawing = bed frame).
        figures: draw ``preview.png`` and ``paths.png``.

    Returns:
        The contents of ``plan.json``.

    Raises:
        ValueError: a bad drawing, path, profile or model, or a path the simulator cannot lay: one
            line naming the path.
    """
    t_start = time.perf_counter()
    if refine_steps < 0 or corrections < 0 or (corrections and not refine_steps):
        raise ValueError(
            f"refine_steps must be >= 0 and corrections need refine_steps > 0, got {refine_steps}, {corrections}"
        )
    from ...problems.extruder_path import geometry
    from ...problems.extruder_path.materials import load_material
    from ...problems.extruder_path.problem import uniform_resample

    profile = load_profile(printer)
    params = load_material(str(material))
    drawn = select_paths(read_drawing(drawing, units), list(path_ids or []), list(layers or []))
    shift = _origin(origin)
    index = {id(p): i + 1 for i, p in enumerate(drawn)}
    for p in drawn:
        p.points = np.asarray(p.points, dtype=np.float64) + shift
        _check_path(p, index[id(p)], params, profile)

    legs = order_paths([p.points for p in drawn], [p.closed for p in drawn])
    ordered = [(drawn[leg.index], oriented(drawn[leg.index].points, drawn[leg.index].closed, leg)) for leg in legs]
    targets = [_model_points(points, _label(p, index[id(p)]), params) for p, points in ordered]

    synthesize, problem, model_dir = load_planner(
        material, model_dir, simulator=simulator, refine_steps=refine_steps, corrections=corrections
    )
    starts = np.stack([t[0] for t in targets])
    goals = np.concatenate([uniform_resample((t - t[0])[None], problem.n_points) for t in targets])
    t0 = time.perf_counter()
    designs = np.asarray(synthesize(goals), dtype=np.float64)  # one batch: every path at once
    seconds = time.perf_counter() - t0

    labels = [_label(p, index[id(p)]) for p, _ in ordered]
    fibers = laid_fibers(
        problem,
        [*designs, *(t - t[0] for t in targets)],
        [f"the planned fiber of {label}" for label in labels]
        + [f"the unplanned fiber of {label} (the target itself)" for label in labels],
    )
    entries, plans = [], []
    for k, ((p, _), label, goal, design, start) in enumerate(zip(ordered, labels, goals, designs, starts, strict=True)):
        planned, unplanned = fibers[k], fibers[len(ordered) + k]
        chamfers = [geometry.chamfer_distance(chamfer_points(f), goal) / MM for f in (planned, unplanned)]
        in_mm = [(a + start) / MM for a in (design, planned, unplanned, goal)]
        check_on_printer(in_mm[0], f"the planned extruder path of {label}", profile, planned=True)
        plans.append(in_mm)
        entries.append(
            {
                "name": p.name,
                "drawing_index": index[id(p)],
                "order": k + 1,
                "layers": list(p.layers),
                "closed": p.closed,
                "dir": f"paths/{k + 1:02d}-{_safe(p.name)}",
                "start": [float(v) for v in in_mm[0][0]],
                "target_length": _length(targets[k]) / MM,
                "extruder_path_length": _length(in_mm[0]),
                "fiber_length_planned": _length(in_mm[1]),
                "chamfer_planned": float(chamfers[0]),
                "chamfer_unplanned": float(chamfers[1]),
            }
        )

    program = job_gcode(
        [(e["name"], design) for e, (design, *_) in zip(entries, plans, strict=True)],
        profile,
        comment=f"amorsyn plan: {Path(drawing).name}, material {material}, {len(entries)} paths",
    )
    travel = travel_length([(d[0], d[-1]) for d, *_ in plans], np.zeros(2))
    summary = {
        "job": {
            "drawing": str(drawing),
            "printer": profile.name,
            "material": str(material),
            "model": str(model_dir),
            "simulator": simulator,
            "units": "mm",
            "n_paths": len(entries),
            "n_points": int(problem.n_points),
            "fiber_length": float(sum(e["target_length"] for e in entries)),
            "travel_length": float(travel),
            "travel_length_drawing_order": _drawing_order_travel(drawn),
            "order": [e["name"] for e in entries],
            "refine_steps": int(refine_steps),
            "corrections": int(corrections),
            "seconds": float(seconds),
        },
        "paths": entries,
    }

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for entry, (design, planned, unplanned, _) in zip(entries, plans, strict=True):
        write_points(out / entry["dir"] / "extruder_path.csv", design)
        write_points(out / entry["dir"] / "fiber_planned.csv", planned)
        write_points(out / entry["dir"] / "fiber_unplanned.csv", unplanned)
    atomic_write_text(out / "job.gcode", program)
    if figures:
        names = [e["name"] for e in entries]
        plot_job(
            out / "preview.png",
            [p[3] for p in plans],
            [p[1] for p in plans],
            [p[0] for p in plans],
            profile.bed_mm,
            names,
        )
        plot_job_paths(
            out / "paths.png", plans, names, [(e["chamfer_unplanned"], e["chamfer_planned"]) for e in entries]
        )
    summary["job"]["seconds_total"] = float(time.perf_counter() - t_start)
    atomic_write_text(out / "plan.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _origin(origin: Sequence[float] | None) -> np.ndarray:
    if origin is None:
        return np.zeros(2)
    shift = np.asarray(origin, dtype=np.float64)
    if shift.shape != (2,) or not np.isfinite(shift).all():
        raise ValueError(f"origin must be two finite numbers X,Y, got {origin!r}")
    return shift


def _label(p: DrawingPath, drawing_index: int) -> str:
    return f"path {p.name!r} (drawing path {drawing_index})"


def _model_points(points: np.ndarray, label: str, params: Any) -> np.ndarray:
    """:func:`.targets.check_target` of a path in mm: its points in model units, or the error naming it."""
    try:
        return check_target(points, params, "mm")
    except ValueError as e:
        raise ValueError(f"{label}: {e}") from None


def _check_path(p: DrawingPath, drawing_index: int, params: Any, profile: Any) -> None:
    """The checks of one drawing path, each failure a one-line error naming it."""
    label = _label(p, drawing_index)
    _model_points(p.points, label, params)
    check_on_printer(p.points, label, profile)


def check_on_printer(
    points: np.ndarray, label: str, profile: Any, *, planned: bool = False, hint: str = "move it with --origin"
) -> None:
    """A one-line ``ValueError`` naming ``label`` when a path (mm on the bed) is too short for the
    printer (a drawn path: its shortest fiber; a ``planned`` extruder path: its cutter offset, the
    cut comes that far before the end) or leaves its bed (``hint`` says how to move it)."""
    length = _length(points)
    if planned:
        shortest = profile.cutter_offset * profile.mm_per_unit
        if length < shortest:
            raise ValueError(
                f"{label} is {length:.4g} mm long, shorter than the {shortest:.4g} mm between cutter "
                f"and nozzle of printer {profile.name}; lengthen the path"
            )
    else:
        shortest = profile.min_fiber_length * profile.mm_per_unit
        if length < shortest:
            raise ValueError(
                f"{label} is {length:.4g} mm long, shorter than the {shortest:.4g} mm printer {profile.name} can lay"
            )
    bed = np.asarray(profile.bed_mm)
    low, high = points.min(axis=0), points.max(axis=0)
    if (low < -1e-9).any() or (high > bed + 1e-9).any():
        raise ValueError(
            f"{label} spans x {low[0]:.4g}..{high[0]:.4g}, y {low[1]:.4g}..{high[1]:.4g} mm, outside the "
            f"{bed[0]:g} x {bed[1]:g} mm bed of printer {profile.name}; {hint} or scale the drawing"
        )


def _length(points: np.ndarray) -> float:
    return float(np.hypot(*np.diff(np.asarray(points), axis=0).T).sum())


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)[:40] or "path"


def _drawing_order_travel(paths: list[DrawingPath]) -> float:
    """Travel when the paths are printed as drawn (the baseline the ordering shortens)."""
    return travel_length([(p.points[0], p.points[-1]) for p in paths], np.zeros(2))

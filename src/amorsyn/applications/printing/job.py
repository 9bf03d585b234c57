"""``amorsyn plan DRAWING --out DIR``: every fiber path of a drawing -> one printer program.

:func:`plan_job` reads a drawing (:mod:`.drawings`: SVG, DXF or CSV, in millimetres; elements
larger than the bed are skipped before they are sampled), keeps the paths selected by id or layer,
places it on the bed (:func:`.checks.placement`), checks each path (:func:`.checks.path_problem`),
orders the laid ones for short travel (:mod:`.ordering`), plans them all in one batch through the
encoder, lays the planned and unplanned fibers with the true simulator, and checks each planned
extruder path on the printer. A path that fails a check, or whose planned fiber the simulator
cannot lay, is skipped with a warning (``strict``: the job fails instead); the unplanned fiber is
only a comparison and never decides. The output directory is then written whole
(:func:`.outputs.replace_directory`):

* ``job.gcode`` -- the program of the whole job (:func:`.gcode.job_program`), its fiber feed
  following the fiber the simulator lays;
* ``toolpath.svg`` -- the job at true size in millimetres (:func:`.outputs.toolpath_svg`);
* ``paths/NN-NAME/extruder_path.csv``, ``fiber_planned.csv``, ``fiber_unplanned.csv`` -- per path, in
  printing order NN, x,y in mm on the bed;
* ``plan.json`` -- ``{"job": {...}, "paths": [...], "skipped": [...]}`` (see the fiber-printing page);
* ``macros.txt`` -- the profile's firmware macros, when it has any;
* ``preview.png`` -- the job on the bed over the drawing as read; ``paths.png`` -- one panel per path;
* for a CSV target also today's files of one target, in its own units and frame:
  ``extruder_path.csv``, ``extruder_path.gcode`` (:func:`.gcode.write_gcode`), ``fiber_planned.csv``,
  ``fiber_unplanned.csv``, ``plan.png``.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...data.files import atomic_write_text
from ...problems.extruder_path import geometry
from ...problems.extruder_path.materials import load_material
from ...progress import progress as progress_bar
from .checks import check_on_printer, path_problem, placement
from .drawings import DrawingPath, crossings, load_drawing, select_paths
from .gcode import job_program, write_gcode
from .ordering import order_paths, oriented, travel_length
from .outputs import replace_directory, toolpath_svg
from .plan import chamfer_points, lay_paths, load_planner, write_points
from .plots import plot_job, plot_job_paths, plot_plan
from .profiles import load_profile, with_print_speed
from .targets import UNITS, check_target

MM = UNITS["mm"]  # model units per millimetre

PRINTABLE_CHAMFER_MM = 1.0
PRINTABLE_DEVIATION_MM = 3.0
"""A planned path is printable as drawn when its laid fiber's Chamfer distance to the drawn path is
at most 1 mm and no point of either is farther than 3 mm from the other."""

__all__ = ["check_on_printer", "list_drawing", "plan_job"]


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
    feed_rate: float | None = None,
    strict: bool = False,
    warn: Callable[[str], None] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Plan every selected path of ``drawing`` for ``printer`` and write the files of the module docstring.

    Args:
        drawing: an SVG, DXF or CSV file (:func:`.drawings.load_drawing`).
        out_dir: output directory (replaced whole; see :func:`.outputs.replace_directory`).
        printer: a shipped profile name or a profile TOML file (:func:`.profiles.load_profile`).
        material, model_dir, refine_steps, corrections, simulator: as :func:`.plan.plan`.
        units: unit of a CSV drawing and of drawings without a physical size.
        path_ids, layers: plan only these paths (SVG ids, DXF handles) or the paths in these layers.
        origin: bed position (mm) of the drawing's origin (default: the drawing centred on the bed).
        figures: draw ``preview.png`` and ``paths.png`` (and ``plan.png`` of a CSV target).
        feed_rate: the laying speed, the profile's units per minute (default: its ``print_speed``).
        strict: a path that cannot be laid fails the job instead of being skipped.
        warn: called with each warning line (a skipped path); default: none.
        progress: a progress bar over the job's steps (on a terminal only).

    Returns:
        The contents of ``plan.json``.

    Raises:
        ValueError: a bad drawing, selection, placement, profile or model, no path left to lay,
            or (``strict``) a path that cannot be laid: one line.
    """

    t_start = time.perf_counter()
    if refine_steps < 0 or corrections < 0 or (corrections and not refine_steps):
        raise ValueError(
            f"refine_steps must be >= 0 and corrections need refine_steps > 0, got {refine_steps}, {corrections}"
        )
    from ...problems.extruder_path.problem import uniform_resample

    # a job of seconds: a bar on a terminal, nothing in a log
    bar = progress_bar(total=5, desc="plan", unit="step", disable=not progress or not sys.stderr.isatty(), leave=False)
    profile = load_profile(printer)
    if feed_rate is not None:
        profile = with_print_speed(profile, feed_rate)
    params = load_material(str(material))
    read = load_drawing(drawing, units, max_extent_mm=max(profile.bed_mm))
    every = select_paths(read.paths, list(path_ids or []), list(layers or []))
    skipped = [s.to_dict() | {"stage": "read"} for s in read.skipped if _selected(s, path_ids, layers)]
    bad = [s for s in read.skipped if s.unlayable and _selected(s, path_ids, layers)]
    if strict and bad:
        raise ValueError(f"{bad[0].kind} {bad[0].name!r}: {bad[0].reason} (--strict)")
    if not every:
        why = f": {skipped[0]['name']!r} {skipped[0]['reason']}" if skipped else ""
        raise ValueError(f"drawing {drawing} contains no path to plan{why}")
    shift = placement([p.points for p in every], profile.bed_mm, origin)
    index = {id(p): i + 1 for i, p in enumerate(every)}
    for p in every:
        p.points = np.asarray(p.points, dtype=np.float64) + shift

    warnings: list[str] = []  # told once the job is written (a failed job is one error line)

    def skip(p: DrawingPath, reason: str, stage: str) -> None:
        label = _label(p, index[id(p)])
        if strict:
            raise ValueError(f"{label}: {reason} (--strict)")
        skipped.append({"name": p.name, "kind": "path", "reason": reason, "layers": list(p.layers), "stage": stage})
        warnings.append(f"{label} skipped: {reason}")

    drawn = []
    for p in every:
        problem_text = path_problem(p.points, p.closed, params, profile)
        if problem_text:
            skip(p, problem_text, "check")
        else:
            drawn.append(p)
    bar.update()
    _require_some(drawn, drawing, skipped)
    legs = order_paths([p.points for p in drawn], [p.closed for p in drawn])
    ordered = [(drawn[leg.index], oriented(drawn[leg.index].points, drawn[leg.index].closed, leg)) for leg in legs]
    targets = [check_target(points, params, "mm") for _, points in ordered]

    synthesize, problem, model_dir = load_planner(
        material, model_dir, simulator=simulator, refine_steps=refine_steps, corrections=corrections
    )
    starts = np.stack([t[0] for t in targets])
    goals = np.concatenate([uniform_resample((t - t[0])[None], problem.n_points) for t in targets])
    t0 = time.perf_counter()
    designs = np.asarray(synthesize(goals), dtype=np.float64)  # one batch: every path at once
    seconds = time.perf_counter() - t0
    bar.update()

    labels = [_label(p, index[id(p)]) for p, _ in ordered]
    laid = lay_paths(
        problem,
        [*designs, *(t - t[0] for t in targets)],
        [f"the planned fiber of {label}" for label in labels]
        + [f"the unplanned fiber of {label} (the target itself)" for label in labels],
    )
    designs, trimmed = _trim_ends(problem, list(designs), laid, targets, labels)
    bar.update()
    entries, plans, feeds = [], [], []
    for k, ((p, points), label, goal, design, start) in enumerate(
        zip(ordered, labels, goals, designs, starts, strict=True)
    ):
        planned, unplanned = laid[k], laid[len(ordered) + k]
        if isinstance(planned, str):
            skip(p, planned, "simulate")
            continue
        extruder = (design + start) / MM
        try:
            check_on_printer(extruder, f"the planned extruder path of {label}", profile, planned=True)
        except ValueError as e:
            skip(p, str(e).replace(f" of {label}", ""), "plan")
            continue
        offset = profile.cutter_offset * profile.mm_per_unit
        if planned[1][-1] / MM < offset:
            shortfall = f"it lays {planned[1][-1] / MM:.4g} mm of fiber, less than the {offset:g} mm"
            skip(p, f"{shortfall} between cutter and nozzle", "plan")
            continue
        fiber = (planned[0] + start) / MM
        entry = {
            "name": p.name,
            "drawing_index": index[id(p)],
            "order": len(entries) + 1,
            "layers": list(p.layers),
            "closed": p.closed,
            "dir": f"paths/{len(entries) + 1:02d}-{_safe(p.name)}",
            "start": [float(v) for v in extruder[0]],
            "target_length": _length(targets[k]) / MM,
            "extruder_path_length": _length(extruder),
            "fiber_length_planned": _length(fiber),
            "fiber_length_out": float(planned[1][-1] / MM),
            "end_trimmed": trimmed[k],
            "chamfer_planned": float(geometry.chamfer_distance(chamfer_points(planned[0]), goal) / MM),
            "chamfer_unplanned": None,
            **_as_drawn(points, fiber),
        }
        if isinstance(unplanned, str):
            entry["unplanned_error"] = unplanned
            unplanned_mm = None
        else:
            entry["chamfer_unplanned"] = float(geometry.chamfer_distance(chamfer_points(unplanned[0]), goal) / MM)
            unplanned_mm = (unplanned[0] + start) / MM
        entries.append(entry)
        plans.append([extruder, fiber, unplanned_mm, (goal + start) / MM])
        feeds.append(planned[1] / MM)
    _require_some(entries, drawing, skipped)

    program = job_program(
        [(e["name"], plan[0], feed) for e, plan, feed in zip(entries, plans, feeds, strict=True)],
        profile,
        comment=f"amorsyn plan: {Path(drawing).name}, material {material}, {len(entries)} paths",
    )
    pairs = crossings([plan[3] for plan in plans])
    travel = travel_length([(d[0], d[-1]) for d, *_ in plans], np.zeros(2))
    summary = {
        "job": {
            "drawing": str(drawing),
            "printer": profile.name,
            "firmware": profile.firmware,
            "requires": list(profile.requires),
            "material": str(material),
            "model": str(model_dir),
            "simulator": simulator,
            "units": "mm",
            "origin": [float(v) for v in shift],
            "n_paths": len(entries),
            "n_skipped": len(skipped),
            "n_points": int(problem.n_points),
            "fiber_length": float(sum(e["target_length"] for e in entries)),
            "fiber_length_laid": float(sum(e["fiber_length_planned"] for e in entries)),
            "fiber_length_out": float(sum(program.fiber_per_path)),
            "fiber_fed": float(program.fiber_fed),
            "print_speed": float(profile.print_speed),
            "estimated_seconds": float(program.seconds),
            "travel_length": float(travel),
            "travel_length_drawing_order": _drawing_order_travel(drawn),
            "order": [e["name"] for e in entries],
            "crossings": [[entries[i]["name"], entries[j]["name"]] for i, j in pairs],
            "printable_as_drawn": all(e["printable_as_drawn"] for e in entries),
            "refine_steps": int(refine_steps),
            "corrections": int(corrections),
            "seconds": float(seconds),
        },
        "paths": entries,
        "skipped": skipped,
    }
    bar.update()
    csv_units = units if Path(drawing).suffix.lower() not in (".svg", ".dxf") else None

    def write(out: Path) -> None:
        for entry, (design, planned, unplanned, _) in zip(entries, plans, strict=True):
            write_points(out / entry["dir"] / "extruder_path.csv", design)
            write_points(out / entry["dir"] / "fiber_planned.csv", planned)
            if unplanned is not None:
                write_points(out / entry["dir"] / "fiber_unplanned.csv", unplanned)
        atomic_write_text(out / "job.gcode", program.text)
        if profile.macros.strip():
            atomic_write_text(out / "macros.txt", profile.macros.strip() + "\n")
        names = [e["name"] for e in entries]
        as_read = [p.points for p in every]
        svg = toolpath_svg(profile.bed_mm, as_read, [p[0] for p in plans], [p[1] for p in plans], names)
        atomic_write_text(out / "toolpath.svg", svg)
        if figures:
            fibers = [p[1] for p in plans]
            previewed = ([p[3] for p in plans], fibers, [p[0] for p in plans], profile.bed_mm, names)
            plot_job(out / "preview.png", *previewed, drawing=as_read)
            plot_job_paths(
                out / "paths.png",
                [[d, f, u if u is not None else f[:1], t] for d, f, u, t in plans],
                names,
                [(e["chamfer_unplanned"] or float("nan"), e["chamfer_planned"]) for e in entries],
            )
        if csv_units is not None:
            _write_single_target(out, plans[0], entries[0], shift, csv_units, profile, figures)
            summary.update(_single_target_keys(entries[0], plans[0], csv_units, summary["job"]))
        summary["job"]["seconds_total"] = float(time.perf_counter() - t_start)
        atomic_write_text(out / "plan.json", json.dumps(summary, indent=2) + "\n")

    replace_directory(out_dir, write)
    bar.update()
    bar.close()
    for line in warnings if warn else []:
        warn(line)  # type: ignore[misc]
    return summary


def _trim_ends(
    problem: Any, designs: list[np.ndarray], laid: list, targets: list[np.ndarray], labels: list[str]
) -> tuple[list[np.ndarray], list[int]]:
    """Each planned path with its end trimmed where that lays the fiber closer to the drawing.

    The encoder's path often runs on past the target's end, and the fiber is laid to where the
    nozzle stops (the leash lays its free span there), so the fiber overshoots. The candidate is
    the path cut at the vertex of its second half nearest the target's end; it is laid with the
    true simulator and kept when it lowers ``chamfer / 1 mm + deviation / 3 mm`` against the drawn
    path (:func:`_as_drawn`). ``laid`` is updated in place; returns the designs and the number of
    vertices cut from each (0: kept whole)."""
    candidates = {}
    for k, (design, target) in enumerate(zip(designs, targets, strict=True)):
        if isinstance(laid[k], str):
            continue
        half = len(design) // 2
        j = half + int(np.argmin(np.hypot(*(design[half:] - (target[-1] - target[0])).T)))
        if j < len(design) - 1:
            candidates[k] = design[: j + 1]
    trimmed = [0] * len(designs)
    if not candidates:
        return designs, trimmed
    again = lay_paths(problem, list(candidates.values()), [f"the trimmed fiber of {labels[k]}" for k in candidates])

    def score(target: np.ndarray, fiber: np.ndarray) -> float:
        found = _as_drawn((target - target[0]) / MM, fiber / MM)
        return found["chamfer_drawn"] / PRINTABLE_CHAMFER_MM + found["deviation_drawn"] / PRINTABLE_DEVIATION_MM

    for (k, design), result in zip(candidates.items(), again, strict=True):
        if not isinstance(result, str) and score(targets[k], result[0]) < score(targets[k], laid[k][0]):
            trimmed[k] = len(designs[k]) - len(design)
            designs[k], laid[k] = design, result
    return designs, trimmed


def list_drawing(
    drawing: str | Path,
    *,
    printer: str | Path = "generic-marlin",
    material: str = "carbon-fiber",
    units: str = "mm",
    path_ids: Sequence[str] | None = None,
    layers: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """The paths of a drawing as read, without planning: per path its name, layers, whether it is
    closed, its length (mm) and points, and why it would be skipped (None: it would be planned);
    then the elements skipped while reading."""

    profile = load_profile(printer)
    params = load_material(str(material))
    read = load_drawing(drawing, units, max_extent_mm=max(profile.bed_mm))
    rows = []
    for p in select_paths(read.paths, list(path_ids or []), list(layers or [])):
        rows.append(
            {
                "name": p.name,
                "kind": "path",
                "layers": list(p.layers),
                "closed": p.closed,
                "length": p.length,
                "n_points": len(p.points),
                "skip": path_problem(p.points, p.closed, params, profile),
            }
        )
    for s in read.skipped:
        if _selected(s, path_ids, layers):
            rows.append(s.to_dict() | {"closed": None, "length": None, "n_points": 0, "skip": s.reason})
    return rows


def _selected(skipped: Any, ids: Sequence[str] | None, layers: Sequence[str] | None) -> bool:
    if not ids and not layers:
        return True
    return skipped.name in (ids or []) or bool(set(skipped.layers) & set(layers or []))


def _require_some(kept: list, drawing: Any, skipped: list[dict]) -> None:
    if not kept:
        first = skipped[-1] if skipped else None
        why = f"; {first['name']!r}: {first['reason']}" if first else ""
        raise ValueError(f"no path of {drawing} can be laid{why}")


def _as_drawn(drawn: np.ndarray, fiber: np.ndarray) -> dict[str, Any]:
    """The laid fiber against the drawn path itself (mm): Chamfer distance and largest deviation,
    both sampled evenly every 0.25 mm at most, and whether they are within the printable-as-drawn limits."""
    from scipy.spatial import KDTree

    a, b = _sampled(drawn, 0.25), _sampled(fiber, 0.25)
    to_b, _ = KDTree(b).query(a)
    to_a, _ = KDTree(a).query(b)
    chamfer = 0.5 * (float(to_b.mean()) + float(to_a.mean()))
    deviation = float(max(to_b.max(), to_a.max()))
    ok = chamfer <= PRINTABLE_CHAMFER_MM and deviation <= PRINTABLE_DEVIATION_MM
    return {"chamfer_drawn": chamfer, "deviation_drawn": deviation, "printable_as_drawn": bool(ok)}


def _sampled(points: np.ndarray, step: float) -> np.ndarray:
    """Points evenly spaced along a polyline, at most ``step`` apart (so dense vertices weigh no more)."""
    points = np.asarray(points, dtype=np.float64)
    run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    at = np.linspace(0.0, run[-1], max(2, int(np.ceil(run[-1] / step)) + 1))
    return np.stack([np.interp(at, run, points[:, 0]), np.interp(at, run, points[:, 1])], axis=1)


def _write_single_target(out: Path, plan: list, entry: dict, shift: np.ndarray, units: str, profile, figures) -> None:
    """A CSV target's files as a one-target plan writes them, in the target's units and frame."""
    scale = UNITS["mm"] / UNITS[units]  # target units per mm
    design, planned, target = ((plan[i] - shift) * scale for i in (0, 1, 3))
    unplanned = None if plan[2] is None else (plan[2] - shift) * scale
    write_points(out / "extruder_path.csv", design)
    write_points(out / "fiber_planned.csv", planned)
    if unplanned is not None:
        write_points(out / "fiber_unplanned.csv", unplanned)
    write_gcode(
        out / "extruder_path.gcode",
        design,
        units=units,
        feed_rate=profile.print_speed * profile.mm_per_unit / (25.4 if units == "in" else 1.0),
        comment="amorsyn plan: the planned path alone, in the target's frame (job.gcode is the printer's program)",
    )
    if figures:
        chamfers = ((entry["chamfer_unplanned"] or 0.0) * scale, entry["chamfer_planned"] * scale)
        comparison = unplanned if unplanned is not None else planned[:1]
        plot_plan(out / "plan.png", target, comparison, planned, design, *chamfers, units)


def _single_target_keys(entry: dict, plan: list, units: str, job: dict) -> dict[str, Any]:
    """The keys a one-target ``plan.json`` has always had, in the target's units, for a CSV target."""
    scale = UNITS["mm"] / UNITS[units]  # target units per mm
    unplanned = entry["chamfer_unplanned"]
    return {
        "chamfer_planned": entry["chamfer_planned"] * scale,
        "chamfer_unplanned": None if unplanned is None else unplanned * scale,
        "n_points": len(plan[0]),
        "seconds": job["seconds"],
        "units": units,
        "material": job["material"],
        "model": job["model"],
        "refine_steps": job["refine_steps"],
        "corrections": job["corrections"],
        "target_length": entry["target_length"] * scale,
    }


def _label(p: DrawingPath, drawing_index: int) -> str:
    return f"path {p.name!r} (drawing path {drawing_index})"


def _length(points: np.ndarray) -> float:
    return float(np.hypot(*np.diff(np.asarray(points), axis=0).T).sum())


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)[:40] or "path"


def _drawing_order_travel(paths: list[DrawingPath]) -> float:
    """Travel when the paths are printed as drawn (the baseline the ordering shortens)."""
    return travel_length([(p.points[0], p.points[-1]) for p in paths], np.zeros(2))

"""The fiber-planning tab: a drawn or uploaded target in, the planned path and both fibers out.

The same steps as :func:`amorsyn.applications.printing.plan.plan` (check the target, encode it,
lay the fiber of the planned path and of the target itself with the true simulator, by the same
:func:`~amorsyn.applications.printing.plan.laid_fibers`, both Chamfer distances), kept in memory:
no plot, and the CSV and G-code returned as text for the page to offer as downloads: the plain
G-code of ``amorsyn plan``, or with a shipped printer profile chosen by name the printer program
of ``amorsyn plan --printer`` (:func:`.gcode.job_gcode`), after the same checks of the path
against the printer (long enough, on the bed). An uploaded file is written under a fresh
temporary directory with a name the server picks (``target.csv`` or ``target.svg``), so the
client's file name never reaches a path.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...problems.extruder_path import geometry
from ...problems.extruder_path.polylines import CHAMFER_SPACING, fiber_points, uniform_resample
from ..printing.profiles import load_profile, shipped_profiles
from .validation import MAX_POINTS, RequestError

UPLOAD_KINDS = {".csv": "target.csv", ".txt": "target.csv", ".svg": "target.svg"}
"""Upload extensions accepted -> the server's file name for them."""


def read_upload(name: str, text: str) -> np.ndarray:
    """The points of an uploaded CSV or SVG target (a 422 naming the problem when it cannot be read)."""
    from ..printing.targets import read_target

    suffix = Path(name).suffix.lower()
    if suffix not in UPLOAD_KINDS:
        raise RequestError(f"upload a .csv or .svg file, got {Path(name).name[:60]!r}", 415)
    with tempfile.TemporaryDirectory(prefix="amorsyn-studio-") as tmp:
        path = Path(tmp) / UPLOAD_KINDS[suffix]
        try:
            path.write_text(text, encoding="utf-8")
        except UnicodeEncodeError:  # a lone surrogate, which JSON strings may carry
            raise RequestError(f"{Path(name).name[:60]} is not valid text") from None
        try:
            points = read_target(path)
        except ValueError as e:
            message = str(e).splitlines()[0].replace(str(path), Path(name).name[:60])
            raise RequestError(message) from None
    if len(points) > MAX_POINTS:
        raise RequestError(f"the target has {len(points)} points; at most {MAX_POINTS}", 413)
    return points


def demo_target() -> np.ndarray:
    """A 200 mm sine wave (the warm-up request and the benchmark's drawn curve)."""
    s = np.linspace(0.0, 1.0, 200)
    return np.stack([20 + 200 * s, 80 + 30 * np.sin(2 * np.pi * s)], axis=1)


SCRATCH = Path("/dev/shm") if Path("/dev/shm").is_dir() else None
"""Where the G-code is written and read back (``write_gcode`` writes files, atomically with an
fsync): memory where the system has it, which makes the fsync free."""


def load_printer(name: str) -> Any:
    """The shipped printer profile ``name`` (the app has checked it is one of ``shipped_profiles()``)."""

    return load_profile(name)


def describe_printers() -> list[dict[str, Any]]:
    """Every shipped printer profile: name, convention, units, bed, shortest fiber, cut (``GET /api/printers``)."""

    out = []
    for name in shipped_profiles():
        p = load_printer(name)
        out.append(
            {
                "name": p.name,
                "description": p.description,
                "units": p.units,
                "bed": list(p.bed),
                "min_fiber_length": p.min_fiber_length,
                "cutter_offset": p.cutter_offset,
                "cut_gcode": p.cut_gcode,
                "feed_axis": p.feed_axis,
            }
        )
    return out


def check_on_printer(points_mm: np.ndarray, label: str, profile: Any, *, planned: bool = False) -> None:
    """``amorsyn plan --printer``'s checks of a path (mm on the bed) as a 422."""
    from ..printing.job import check_on_printer as check

    try:
        check(points_mm, label, profile, planned=planned, hint="move it (the bed's corner is at 0, 0)")
    except ValueError as e:
        raise RequestError(str(e)) from None


def plan_points(
    entry: Any, raw: np.ndarray, units: str, feed_rate: float | None = None, printer: Any = None
) -> dict[str, Any]:
    """Plan the target ``raw`` (points in ``units``) with the shipped fiber encoder ``entry``; the
    G-code is the plain listing, or the program for ``printer`` (a :class:`.profiles.PrinterProfile`)."""
    from ..printing.gcode import job_gcode, write_gcode
    from ..printing.plan import laid_fibers
    from ..printing.targets import UNITS, check_target

    if len(raw) > MAX_POINTS:
        raise RequestError(f"the target has {len(raw)} points; at most {MAX_POINTS}", 413)
    problem = entry.problem
    t0 = time.perf_counter()
    try:
        points = check_target(raw, problem.params, units)
    except ValueError as e:
        raise RequestError(str(e).splitlines()[0].replace("--units", "the units")) from None
    mm = UNITS["mm"]
    if printer is not None:
        check_on_printer(points / mm, "the target", printer)
    start = points[0].copy()
    goal = uniform_resample((points - start)[None], problem.n_points)
    design = np.asarray(entry.synthesize(goal), dtype=np.float64)[0]
    t1 = time.perf_counter()
    try:  # amorsyn plan's fibers: both in one batch of the leash
        planned, unplanned = laid_fibers(
            problem, [design, points - start], ["the planned extruder path", "the target itself (unplanned)"]
        )
    except ValueError as e:
        raise RequestError(str(e)) from None
    scale = UNITS[units]
    chamfer = lambda fiber: geometry.chamfer_distance(fiber_points(fiber[None], CHAMFER_SPACING)[0], goal[0]) / scale  # noqa: E731
    to_file = lambda p: (p + start) / scale  # noqa: E731 - model frame -> the target's frame and units
    path = to_file(design)
    if printer is not None:
        path_mm = (design + start) / mm
        check_on_printer(path_mm, "the planned extruder path", printer, planned=True)
        gcode = job_gcode([("target", path_mm)], printer, comment=f"amorsyn studio, printer {printer.name}")
    else:
        with tempfile.TemporaryDirectory(prefix="amorsyn-studio-", dir=SCRATCH) as tmp:
            gcode_file = write_gcode(
                Path(tmp) / "extruder_path.gcode", path, units=units, feed_rate=feed_rate, comment="amorsyn studio"
            )
            gcode = gcode_file.read_text()
    csv = "x,y\n" + "".join(f"{x:.6f},{y:.6f}\n" for x, y in path)
    return {
        "units": units,
        "printer": None if printer is None else printer.name,
        "target": to_file(goal[0]).tolist(),
        "path": path.tolist(),
        "planned": to_file(planned).tolist(),
        "unplanned": to_file(unplanned).tolist(),
        "chamfer_planned": float(chamfer(planned)),
        "chamfer_unplanned": float(chamfer(unplanned)),
        "n_points": len(design),
        "csv": csv,
        "gcode": gcode,
        "seconds": {"synthesize": t1 - t0, "total": time.perf_counter() - t0},
    }

"""G-code of ``amorsyn plan``: the listing of one planned extruder path (``extruder_path.gcode``,
:func:`write_gcode`) and the program of a whole job for a printer profile (``job.gcode``,
:func:`job_gcode`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...data import atomic_write_text
from .profiles import PrinterProfile
from .targets import UNITS

DEFAULT_FEED_RATE_MM_PER_MIN = 360.0
"""0.06 units/s, the authors' simulated printing speed (``simulationPrintingSpeed``)."""

__all__ = ["DEFAULT_FEED_RATE_MM_PER_MIN", "job_gcode", "write_gcode"]


def write_gcode(
    path: str | Path,
    points: np.ndarray,
    *,
    units: str = "mm",
    feed_rate: float | None = None,
    origin: Sequence[float] | None = None,
    comment: str = "",
) -> Path:
    """Write an extruder path ``(k, 2)`` given in ``units`` as G-code: a G0 move to the start, then G1 moves.

    Coordinates are millimetres (G21), or inches (G20) when ``units == "in"``; positioning is
    absolute. ``origin`` is the bed position of the first point in those units (default: the
    points' own coordinates). Fiber feed and cutting are printer-specific and not written.
    """
    inches = units == "in"
    per_unit = 1.0 if inches else UNITS[units] * 100.0  # G-code units per target unit (1 model unit = 100 mm)
    xy = np.asarray(points, dtype=np.float64) * per_unit
    if origin is not None:
        start = np.asarray(origin, dtype=np.float64)
        if start.shape != (2,) or not np.isfinite(start).all():
            raise ValueError(f"origin must be two finite numbers, got {start!r}")
        xy = xy - xy[0] + start
    if feed_rate is None:
        feed_rate = DEFAULT_FEED_RATE_MM_PER_MIN / (25.4 if inches else 1.0)
    if not (feed_rate > 0 and math.isfinite(feed_rate)):
        raise ValueError(f"feed_rate must be positive, got {feed_rate}")
    name = "in" if inches else "mm"
    lines = [
        f"; {comment}" if comment else "; amorsyn plan",
        f"; {len(xy)} points, {name}, feed {feed_rate:g} {name}/min; fiber feed and cut are printer-specific",
        "G20 ; inches" if inches else "G21 ; millimetres",
        "G90 ; absolute positioning",
        f"G0 X{xy[0, 0]:.4f} Y{xy[0, 1]:.4f}",
    ]
    lines.append(f"G1 X{xy[1, 0]:.4f} Y{xy[1, 1]:.4f} F{feed_rate:g}")
    lines += [f"G1 X{x:.4f} Y{y:.4f}" for x, y in xy[2:]]
    path = Path(path)
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def job_gcode(paths: Sequence[tuple[str, np.ndarray]], profile: PrinterProfile, comment: str = "") -> str:
    """The G-code program of a job: each ``(name, points (k, 2) in mm on the bed)`` laid in order.

    Per path: lift to ``travel_height``, travel (G0) to its first point, lower to ``print_height``,
    then G1 moves along it at ``print_speed``, each carrying the fiber feed on ``feed_axis``
    (``feed_ratio`` per unit of travel; relative values, or the axis position reset by ``G92`` at
    the path's start); the segment in which the nozzle has ``cutter_offset`` of path left is split
    there and ``cut_gcode`` issued at that point (after the last move when the offset is 0).
    """
    to_units = 1.0 / profile.mm_per_unit
    axis = profile.feed_axis.upper()
    absolute = profile.feed_mode == "absolute"
    name = profile.units
    lines = [
        f"; {comment}" if comment else "; amorsyn plan",
        f"; printer profile {profile.name}: {profile.description}",
        f"; {len(paths)} fiber paths, {name}; fiber fed on {axis} ({profile.feed_mode}, ratio {profile.feed_ratio:g}); "
        f"cut {profile.cutter_offset:g} {name} before each path's end",
        "G20 ; inches" if profile.units == "in" else "G21 ; millimetres",
        "G90 ; absolute positioning",
        *_block(profile.start_gcode),
    ]
    if axis == "E":
        lines.append("M82 ; absolute E" if absolute else "M83 ; relative E")
    for index, (path_name, points) in enumerate(paths, 1):
        xy = np.asarray(points, dtype=np.float64) * to_units
        xy = xy[np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0, axis=1)])]
        steps = np.hypot(*np.diff(xy, axis=0).T)
        total = float(steps.sum())
        lines += [
            f"; path {index}: {path_name}, {total:.4f} {name}",
            f"G0 Z{profile.travel_height:.4f} F{profile.travel_speed:g}",
            f"G0 X{xy[0, 0]:.4f} Y{xy[0, 1]:.4f}",
            f"G0 Z{profile.print_height:.4f}",
        ]
        if absolute:
            lines.append(f"G92 {axis}0")
        cut_at = total - profile.cutter_offset  # path length laid when the cut is issued
        fed = 0.0
        done = 0.0
        cut = False
        first = True
        for (x, y), step, (x0, y0) in zip(xy[1:], steps, xy[:-1], strict=True):
            pieces = [(x, y, step)]
            if not cut and profile.cutter_offset > 0 and done + step > cut_at + 1e-9:
                f = (cut_at - done) / step
                if f > 1e-9:
                    pieces = [(x0 + f * (x - x0), y0 + f * (y - y0), f * step), None, (x, y, (1 - f) * step)]
                else:
                    pieces = [None, (x, y, step)]
            for piece in pieces:
                if piece is None:
                    lines += _block(profile.cut_gcode)
                    cut = True
                    continue
                px, py, length = piece
                fed += length * profile.feed_ratio
                feed = fed if absolute else length * profile.feed_ratio
                speed = f" F{profile.print_speed:g}" if first else ""
                lines.append(f"G1 X{px:.4f} Y{py:.4f} {axis}{feed:.5f}{speed}")
                first = False
            done += step
        if not cut:
            lines += _block(profile.cut_gcode)
    lines += [f"G0 Z{profile.travel_height:.4f} F{profile.travel_speed:g}", *_block(profile.end_gcode)]
    return "\n".join(lines) + "\n"


def _block(text: str) -> list[str]:
    return [line.strip() for line in text.strip().splitlines() if line.strip()]

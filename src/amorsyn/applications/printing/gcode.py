"""G-code of ``amorsyn plan``: the listing of one planned extruder path (``extruder_path.gcode``,
:func:`write_gcode`) and the program of a whole job for a printer profile (``job.gcode``,
:func:`job_gcode`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...data.files import atomic_write_text
from .profiles import PrinterProfile
from .targets import UNITS

DEFAULT_FEED_RATE_MM_PER_MIN = 360.0
"""0.06 units/s, the authors' simulated printing speed (``simulationPrintingSpeed``)."""

__all__ = ["DEFAULT_FEED_RATE_MM_PER_MIN", "Program", "job_gcode", "job_program", "write_gcode"]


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


@dataclass(frozen=True)
class Program:
    """A job's G-code and what it does: ``seconds`` of motion at the programmed speeds (no
    acceleration, heating, dwells or pauses), the feed axis's travel (its units; re-feeds
    included) and the fiber that leaves the nozzle per path (mm)."""

    text: str
    seconds: float
    fiber_fed: float
    fiber_per_path: tuple[float, ...]


def job_gcode(
    paths: Sequence[tuple[str, np.ndarray] | tuple[str, np.ndarray, np.ndarray]],
    profile: PrinterProfile,
    comment: str = "",
) -> str:
    """The G-code program of a job (:func:`job_program`'s text)."""
    return job_program(paths, profile, comment).text


def job_program(
    paths: Sequence[tuple[str, np.ndarray] | tuple[str, np.ndarray, np.ndarray]],
    profile: PrinterProfile,
    comment: str = "",
) -> Program:
    """The program of a job: each ``(name, points (k, 2) in mm on the bed[, fiber (k,)])`` laid in order.

    ``fiber`` is the fiber length (mm) that has left the nozzle when it reaches each point (0 at
    the first; :func:`.plan.lay_paths`); without it the fiber is taken to follow the nozzle's travel. Before the
    job: the profile's temperatures (bed and nozzle heated and waited for), then its start G-code.
    Per path: lift to ``travel_height``, travel (G0) to its first point; after the first path of
    a profile with an upstream cutter, re-feed ``cutter_offset`` of fiber (the cut left its end at
    the cutter); lower to ``print_height``; then G1 moves along it at ``print_speed``, each feeding
    on ``feed_axis`` ``feed_ratio`` times the fiber that leaves the nozzle during the move (relative values, or the
    axis position reset by ``G92`` at the path's start). The move during which ``cutter_offset``
    of the path's fiber is left to leave the nozzle is split there and ``cut_gcode`` issued at
    that point (after the last move when the offset is 0): the piece cut off, the fiber already
    out and the ``cutter_offset`` between cutter and tip, is the path's fiber. The moves after an
    upstream cut feed nothing (the nozzle draws out the fiber below the cutter). Without any
    ``fiber`` the feed follows the nozzle's travel through the cut, the cut comes when the nozzle
    has ``cutter_offset`` of path left, and nothing is re-fed (the studio's programs).
    """
    to_units = 1.0 / profile.mm_per_unit
    axis = profile.feed_axis.upper()
    absolute = profile.feed_mode == "absolute"
    name = profile.units
    ratio = profile.feed_ratio
    upstream = profile.cutter_offset > 0
    # without the laid fiber (the studio's one-target programs) the earlier convention: the feed
    # follows the nozzle's travel through the cut, and nothing is re-fed
    as_laid = any(len(entry) > 2 for entry in paths)
    body: list[str] = []
    seconds = 0.0  # minutes until the end, converted below
    fed_total = 0.0
    per_path = []
    position = np.zeros(2)
    z = None
    for index, entry in enumerate(paths, 1):
        path_name, points = entry[0], entry[1]
        xy = np.asarray(points, dtype=np.float64) * to_units
        steps_all = np.hypot(*np.diff(xy, axis=0).T)
        fiber = np.asarray(entry[2], dtype=np.float64) * to_units if len(entry) > 2 else None  # type: ignore[misc]
        if fiber is None:
            fiber = np.concatenate([[0.0], np.cumsum(steps_all)])
        keep = np.concatenate([steps_all > 0, [True]])  # the last of repeated points: the fiber it has laid
        keep[0] = True
        xy, fiber = xy[keep], fiber[keep]
        steps = np.hypot(*np.diff(xy, axis=0).T)
        laid = np.maximum(np.diff(fiber), 0.0)  # fiber out of the nozzle per move
        total = float(steps.sum())
        per_path.append(float(laid.sum()) * profile.mm_per_unit)
        body += [
            f"; path {index}: {path_name}, {total:.4f} {name} of nozzle path, {laid.sum():.4f} {name} of fiber",
            f"G0 Z{profile.travel_height:.4f} F{profile.travel_speed:g}",
            f"G0 X{xy[0, 0]:.4f} Y{xy[0, 1]:.4f}",
        ]
        seconds += (abs(profile.travel_height - z) if z is not None else 0.0) / profile.travel_speed
        seconds += float(np.hypot(*(xy[0] - position))) / profile.travel_speed
        feed_position = 0.0
        if absolute:
            body.append(f"G92 {axis}0")
        if upstream and as_laid and index > 1:
            refeed = profile.cutter_offset * ratio
            feed_position += refeed
            fed_total += refeed
            value = feed_position if absolute else refeed
            body.append(f"G1 {axis}{value:.5f} F{profile.print_speed:g} ; re-feed the cutter-to-nozzle fiber")
            seconds += profile.cutter_offset / profile.print_speed
        body.append(f"G0 Z{profile.print_height:.4f} F{profile.travel_speed:g}")
        seconds += (profile.travel_height - profile.print_height) / profile.travel_speed
        # the cut comes when cutter_offset is left of the fiber to leave the nozzle (without the
        # fiber: of the nozzle's path), so the piece cut off is exactly the path's fiber
        measure = np.concatenate([[0.0], np.cumsum(laid if as_laid else steps)])
        cut_at = float(measure[-1]) - profile.cutter_offset
        done = 0.0
        cut = False
        first = True
        for (x, y), step, (x0, y0), fiber_step in zip(xy[1:], steps, xy[:-1], laid, strict=True):
            pieces = [(x, y, step, fiber_step)]
            advance = fiber_step if as_laid else step
            if not cut and upstream and done + advance > cut_at + 1e-9:
                f = (cut_at - done) / advance
                if f > 1e-9:
                    before = (x0 + f * (x - x0), y0 + f * (y - y0), f * step, f * fiber_step)
                    pieces = [before, None, (x, y, (1 - f) * step, (1 - f) * fiber_step)]
                else:
                    pieces = [None, (x, y, step, fiber_step)]
            for piece in pieces:
                if piece is None:
                    body += _block(profile.cut_gcode)
                    cut = True
                    continue
                px, py, length, fiber_length = piece
                feed = 0.0 if cut and as_laid else fiber_length * ratio
                feed_position += feed
                fed_total += feed
                value = feed_position if absolute else feed
                speed = f" F{profile.print_speed:g}" if first else ""
                body.append(f"G1 X{px:.4f} Y{py:.4f} {axis}{value:.5f}{speed}")
                first = False
            done += advance
        if not cut:
            body += _block(profile.cut_gcode)
        seconds += total / profile.print_speed
        position, z = xy[-1], profile.print_height
    body += [f"G0 Z{profile.travel_height:.4f} F{profile.travel_speed:g}", *_block(profile.end_gcode)]
    seconds += (profile.travel_height - profile.print_height) / profile.travel_speed if paths else 0.0
    if profile.nozzle_temperature > 0:
        body.append("M104 S0 ; nozzle heater off")
    if profile.bed_temperature > 0:
        body.append("M140 S0 ; bed heater off")
    seconds *= 60.0
    fiber_mm = sum(per_path)
    header = [
        f"; {comment}" if comment else "; amorsyn plan",
        f"; printer profile {profile.name} ({profile.firmware}): {profile.description}",
        f"; {len(paths)} fiber paths, {name}; fiber fed on {axis} ({profile.feed_mode}, ratio {ratio:g}) as the "
        f"simulator lays it; cut {profile.cutter_offset:g} {name} before each path's end",
        f"; fiber out of the nozzle {fiber_mm:.1f} mm; fed on {axis} {fed_total:.3f} {name}; "
        f"estimated time {seconds / 60:.2f} min "
        "(moves at their programmed speeds; no acceleration, heating, dwells or pauses)",
        *(f"; requires: {line}" for line in profile.requires),
        "G20 ; inches" if profile.units == "in" else "G21 ; millimetres",
        "G90 ; absolute positioning",
        *_heating(profile),
        *_block(profile.start_gcode),
    ]
    if axis == "E":
        header.append("M82 ; absolute E" if absolute else "M83 ; relative E")
    return Program("\n".join(header + body) + "\n", seconds, fed_total, tuple(per_path))


def _heating(profile: PrinterProfile) -> list[str]:
    lines = []
    if profile.bed_temperature > 0:
        lines.append(f"M140 S{profile.bed_temperature:g} ; bed heating")
    if profile.nozzle_temperature > 0:
        lines.append(f"M104 S{profile.nozzle_temperature:g} ; nozzle heating")
    if profile.bed_temperature > 0:
        lines.append(f"M190 S{profile.bed_temperature:g} ; wait for the bed")
    if profile.nozzle_temperature > 0:
        lines.append(f"M109 S{profile.nozzle_temperature:g} ; wait for the nozzle")
    return lines


def _block(text: str) -> list[str]:
    return [line.strip() for line in text.strip().splitlines() if line.strip()]

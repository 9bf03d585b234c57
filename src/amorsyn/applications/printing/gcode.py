"""The G-code listing of a planned extruder path (``extruder_path.gcode`` of ``amorsyn plan``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...data import atomic_write_text
from .targets import UNITS

DEFAULT_FEED_RATE_MM_PER_MIN = 360.0
"""0.06 units/s, the authors' simulated printing speed (``simulationPrintingSpeed``)."""

__all__ = ["DEFAULT_FEED_RATE_MM_PER_MIN", "write_gcode"]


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

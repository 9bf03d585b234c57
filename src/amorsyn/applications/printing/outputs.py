"""The output directory of a print job, written whole or not at all, and its toolpath SVG.

:func:`replace_directory` writes a job into a fresh hidden directory beside ``out`` and then
swaps it in, so a failed run leaves the earlier result untouched and a rerun leaves no stale
files (per-path folders of an earlier drawing, a ``job.gcode`` of a failed run). Only a directory
that is empty or holds a plan (a ``plan.json``) is replaced: a user's other files are never
deleted. :func:`toolpath_svg` is the job drawn at true size in millimetres.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

__all__ = ["replace_directory", "toolpath_svg"]


def replace_directory(out: str | Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a fresh directory beside ``out``, then put it in ``out``'s place.

    Raises:
        ValueError: ``out`` is a file, or a directory holding files that are not a plan's.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output {out} is a file, not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / "plan.json").is_file():
        raise ValueError(f"output directory {out} holds files that are not a plan's; choose a new or empty --out")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)  # mkdtemp's 0700 would differ from a directory made by mkdir
        write(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def toolpath_svg(
    bed: Sequence[float],
    drawing: Sequence[np.ndarray],
    extruder_paths: Sequence[np.ndarray],
    fibers: Sequence[np.ndarray],
    names: Sequence[str],
) -> str:
    """An SVG of the job on the bed at true size (``width``/``height`` in mm, one user unit = 1 mm,
    y up as on the bed): the drawing as read (grey, dashed), the travel from the bed's origin (orange,
    dotted), each planned extruder path (red) and its planned fiber (blue), in printing order."""
    width, height = float(bed[0]), float(bed[1])

    def polyline(points: np.ndarray, style: str, ident: str = "") -> str:
        xy = " ".join(f"{x:.3f},{y:.3f}" for x, y in np.asarray(points))
        name = f' id="{ident}"' if ident else ""
        return f'<polyline{name} points="{xy}" fill="none" {style}/>'

    travel, position = [], np.zeros(2)
    for path in extruder_paths:
        travel.append(np.stack([position, path[0]]))
        position = path[-1]
    parts = [
        f'<rect x="0" y="0" width="{width:g}" height="{height:g}" fill="none" stroke="#999" stroke-width="0.5"/>',
        '<g id="drawing">',
        *(polyline(p, 'stroke="#888" stroke-width="0.3" stroke-dasharray="2,1"') for p in drawing),
        '</g><g id="travel">',
        *(polyline(t, 'stroke="#e67e00" stroke-width="0.3" stroke-dasharray="1,1"') for t in travel),
        '</g><g id="extruder-paths">',
        *(
            polyline(p, 'stroke="#c0392b" stroke-width="0.3"', f"extruder-{k + 1}-{_xml_id(n)}")
            for k, (p, n) in enumerate(zip(extruder_paths, names, strict=True))
        ),
        '</g><g id="fibers">',
        *(
            polyline(p, 'stroke="#1f77b4" stroke-width="0.5"', f"fiber-{k + 1}-{_xml_id(n)}")
            for k, (p, n) in enumerate(zip(fibers, names, strict=True))
        ),
        "</g>",
    ]
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:g}mm" height="{height:g}mm" '
        f'viewBox="0 0 {width:g} {height:g}">\n'
        f"<title>amorsyn plan: the job on the {width:g} x {height:g} mm bed</title>\n"
        f'<g transform="matrix(1 0 0 -1 0 {height:g})">\n' + "\n".join(parts) + "\n</g>\n</svg>\n"
    )


def _xml_id(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:40]

"""``amorsyn plan``: a target fiber shape in, a planned extruder path (CSV and G-code) out.

:func:`plan` is the single entry point. It reads a target (:func:`read_target`: a CSV of x,y points
or the first path of an SVG file), checks that one print can lay it (:func:`check_target`), runs a
trained encoder on it (optionally refined by a few BFGS steps through the surrogate stored beside
the encoder), lays the fiber of both the planned path and the target itself with the true
simulator, and writes into the output directory:

* ``extruder_path.csv`` -- the planned extruder path, x,y per line, in the target's units;
* ``extruder_path.gcode`` -- the same path as G1 moves (G21 millimetres, or G20 inches for
  ``units="in"``), absolute positioning, at ``feed_rate``; the path's first point is put at
  ``origin`` on the bed (default: where the target file puts it). Fiber feed and cutting are
  printer-specific and not written;
* ``fiber_planned.csv`` / ``fiber_unplanned.csv`` -- the fibers laid by the planned path and by
  the target itself (no planning), x,y per line, in the target's units;
* ``plan.png`` -- target, unplanned fiber and planned fiber, coloured by distance to the target;
* ``plan.json`` -- ``{"chamfer_planned", "chamfer_unplanned", "n_points", "seconds", ...}``: the
  Chamfer distances (Eq. 8, in the target's units) of the two fibers to the target, the points of
  the planned path, and the planning time (encoder and refinement) in seconds.

Units: the networks work in the paper's units, 1 unit = 10 cm (the authors' 4.35 units of fiber
per print = 43.5 cm). ``units`` names the unit of the target file: ``mm`` (default), ``cm``,
``in`` or ``unit``; SVG user units are read as that unit, with y pointing up (SVG's y axis is
flipped so the drawing is not mirrored).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...data import atomic_write_text
from ...problems.extruder_path.intersect import is_simple
from ...problems.extruder_path.leash import LeashParams

UNITS = {"mm": 0.01, "cm": 0.1, "in": 0.254, "unit": 1.0}
"""Model units (1 unit = 10 cm) per unit of a target file."""

DEFAULT_FEED_RATE_MM_PER_MIN = 360.0
"""0.06 units/s, the authors' simulated printing speed (``simulationPrintingSpeed``)."""

DENSIFY_STEP = 0.005
"""Extra points inserted along a path before laying it, so the output fiber is dense (model units)."""

__all__ = ["UNITS", "check_target", "load_planner", "plan", "read_target", "write_gcode"]


# ---- reading targets ----------------------------------------------------------------------------
def read_target(path: str | Path) -> np.ndarray:
    """The points of a target file, ``(k, 2)``, in the file's own units.

    A ``.svg`` file gives its first path (document order; shapes such as polylines, polygons and
    rectangles count as paths, transforms applied; of a path with several subpaths, the first),
    sampled densely along curves, with y flipped to point up. Any other file is read as CSV: one
    ``x,y`` point per line (further columns ignored), an optional header line, blank lines and
    ``#`` comments allowed.

    Raises:
        ValueError: with a one-line message if the file is missing or cannot be read as a target.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"target file {path} does not exist")
    if path.suffix.lower() == ".svg":
        return _read_svg(path)
    return _read_csv(path)


def _read_csv(path: Path) -> np.ndarray:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (UnicodeDecodeError, OSError) as e:
        raise ValueError(f"cannot read target {path} as text: {type(e).__name__}") from None
    points: list[tuple[float, float]] = []
    seen_line = False
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")] if "," in line else line.split()
        first = not seen_line
        seen_line = True
        try:
            if len(cells) < 2:
                raise ValueError
            x, y = float(cells[0]), float(cells[1])
        except ValueError:
            if first:
                continue  # a header line
            raise ValueError(f"{path}, line {number}: expected two numbers x,y, got {line[:60]!r}") from None
        points.append((x, y))
    if len(points) < 2:
        raise ValueError(f"target {path} has {len(points)} point(s); a target needs at least 2 (x,y per line)")
    return np.array(points, dtype=np.float64)


def _read_svg(path: Path) -> np.ndarray:
    try:
        from svgpathtools import Document, Line
        from svgpathtools.document import CONVERSIONS
    except ImportError:  # pragma: no cover - a dependency
        raise ValueError("reading SVG targets needs svgpathtools: pip install svgpathtools") from None
    try:
        document = Document(str(path))
        # svgpathtools flattens group by group; pick the first drawable element in document order.
        elements = [e for e in document.tree.getroot().iter()
                    if isinstance(e.tag, str) and e.tag.rsplit("}", 1)[-1] in CONVERSIONS]
        paths = []
        for element in elements:
            paths = [p for p in document.paths(path_filter=lambda e, element=element: e is element) if len(p)]
            if paths:
                break
        if not paths:  # drawable elements outside plain groups
            paths = [p for p in document.paths() if len(p)]
    except Exception as e:
        message = str(e).strip().splitlines()[0][:120] if str(e).strip() else type(e).__name__
        raise ValueError(f"cannot read SVG target {path}: {message}") from None
    if not paths:
        raise ValueError(f"SVG target {path} contains no path")
    first = paths[0].continuous_subpaths()[0]
    total = float(first.length())
    if not total > 0 or not math.isfinite(total):
        raise ValueError(f"the first path of SVG target {path} has no length")
    points = [first[0].start]
    for segment in first:
        if isinstance(segment, Line):
            points.append(segment.end)
            continue
        k = max(8, int(math.ceil(2000 * float(segment.length()) / total)))
        points += [segment.point(t) for t in np.linspace(0.0, 1.0, k + 1)[1:]]
    z = np.array(points, dtype=np.complex128)
    return np.stack([z.real, -z.imag], axis=1)  # SVG's y axis points down


# ---- validation ---------------------------------------------------------------------------------
def check_target(points: np.ndarray, params: LeashParams, units: str = "mm") -> np.ndarray:
    """Validate a target and return it in model units, ``(k, 2)`` (consecutive duplicates removed).

    Raises:
        ValueError: with a one-line message if the target has NaN or infinite values, fewer than 2
            distinct points, is shorter than two free fiber spans, longer than the fiber one print
            lays, or crosses or touches itself (a closed outline whose last point is its first is fine).
    """
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"a target must be (k, 2) points, got shape {points.shape}")
    if not np.isfinite(points).all():
        bad = int(np.argmax(~np.isfinite(points).all(axis=1)))
        raise ValueError(f"the target has NaN or infinite coordinates (first at point {bad + 1})")
    keep = np.concatenate([[True], np.any(np.diff(points, axis=0) != 0, axis=1)])
    points = points[keep] * UNITS[units]
    if len(points) < 2:
        raise ValueError("the target has fewer than 2 distinct points")
    length = float(np.hypot(*np.diff(points, axis=0).T).sum())
    per_unit = UNITS[units]
    if length > params.fiber_limit * (1 + 1e-6):
        raise ValueError(f"the target is {length / per_unit:.4g} {units} long, more than the "
                         f"{params.fiber_limit / per_unit:.4g} {units} of fiber one print lays; "
                         "scale it down or check --units")
    shortest = 2 * params.free_length
    if length < shortest:
        raise ValueError(f"the target is {length / per_unit:.4g} {units} long, shorter than the "
                         f"{shortest / per_unit:.4g} {units} (two free fiber spans) a print needs; check --units")
    if not is_simple(points, closed=False):
        raise ValueError("the target crosses or touches itself; fiber cannot be laid over itself")
    return points


# ---- models -------------------------------------------------------------------------------------
def load_planner(material: str = "carbon-fiber", model_dir: str | Path | None = None, *,
                 simulator: str = "leash", refine_steps: int = 0, corrections: int = 0):
    """(synthesize, problem, model_dir): the encoder as a goals -> designs map and the problem that lays
    fibers with ``material`` and ``simulator``.

    Without ``model_dir`` the encoder shipped for the material is used
    (``amorsyn/models/extruder-path-<material>/encoder``). A multi-head encoder is ranked by its
    companion surrogate; ``refine_steps`` adds BFGS steps through that surrogate, ``corrections``
    K repeats them K times, each checked and corrected by laying the fiber with ``simulator``.
    """
    from ...evaluate import candidates_method, network_method
    from ...refine import refined_method
    from ...runs import SHIPPED, CheckpointError, load_companion_surrogate, load_model
    from ...problems.extruder_path.materials import MATERIALS
    from ...problems.extruder_path.problem import ExtruderPath

    if model_dir is None:
        if material not in MATERIALS:
            raise ValueError(f"amorsyn ships encoders only for {', '.join(MATERIALS)}; for the preset "
                             f"{material!r} pass the run directory of an encoder trained for it")
        model_dir = SHIPPED / f"extruder-path-{material}" / "encoder"
        if not (model_dir / "model.pt").is_file():
            raise ValueError(f"no trained encoder is shipped for {material} ({model_dir}); pass a run directory")
    model_dir = Path(model_dir)
    model, trained_for, meta = load_model(model_dir, role=("encoder", "direct-learning"))
    if not isinstance(trained_for, ExtruderPath):
        raise CheckpointError(f"{model_dir} holds a model of problem {meta['problem']!r}, not extruder-path")
    problem = ExtruderPath(**{**trained_for.config(), "material": str(material), "simulator": simulator,
                              "objective": "train"})
    multi = "candidates" in (meta.get("architecture") or {})
    surrogate = load_companion_surrogate(model_dir, problem) if (multi or refine_steps) else None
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
        raise ValueError(f"corrections must be >= 0 and need refine_steps > 0, got {corrections} "
                         f"with refine_steps {refine_steps}")
    from ...problems.extruder_path import geometry
    from ...problems.extruder_path.materials import load_material
    from ...problems.extruder_path.problem import uniform_resample

    raw = read_target(target) if isinstance(target, (str, Path)) else np.asarray(target, dtype=np.float64)
    points = check_target(raw, load_material(str(material)), units)  # model units
    synthesize, problem, model_dir = load_planner(material, model_dir, simulator=simulator,
                                                  refine_steps=refine_steps, corrections=corrections)
    start = points[0].copy()
    goal = uniform_resample((points - start)[None], problem.n_points)  # (1, n, 2)
    t0 = time.perf_counter()
    design = np.asarray(synthesize(goal), dtype=np.float64)[0]
    seconds = time.perf_counter() - t0

    planned = _laid_fiber(problem, design)
    unplanned = _laid_fiber(problem, points - start)
    scale = UNITS[units]  # model units per target unit
    target_points = goal[0]
    chamfer_planned = geometry.chamfer_distance(_fiber_points(planned), target_points) / scale
    chamfer_unplanned = geometry.chamfer_distance(_fiber_points(unplanned), target_points) / scale

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    to_file = lambda p: (p + start) / scale  # noqa: E731 - model frame -> target file frame
    _write_csv(out / "extruder_path.csv", to_file(design))
    _write_csv(out / "fiber_planned.csv", to_file(planned))
    _write_csv(out / "fiber_unplanned.csv", to_file(unplanned))
    write_gcode(out / "extruder_path.gcode", to_file(design), units=units, feed_rate=feed_rate, origin=origin,
                comment=f"amorsyn plan: {Path(str(target)).name if isinstance(target, (str, Path)) else 'points'}, "
                        f"material {material}")
    _plot(out / "plan.png", to_file(target_points), to_file(unplanned), to_file(planned), to_file(design),
          chamfer_unplanned, chamfer_planned, units)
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


def _densify(path: np.ndarray, step: float = DENSIFY_STEP) -> np.ndarray:
    """The same polyline with points inserted at most ``step`` apart (its vertices kept)."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        out.append(a + np.linspace(0.0, 1.0, k + 1)[1:, None] * (b - a))
    return np.concatenate(out)


def _laid_fiber(problem: Any, path: np.ndarray) -> np.ndarray:
    """The fiber the true simulator lays along ``path`` (model units), as a dense polyline.

    The path is densified first (the nozzle's route is unchanged), so the touchdown points paired
    with its points trace the fiber closely; repeated touchdowns (the slack start) are dropped.
    """
    u = problem.lay(_densify(np.asarray(path, dtype=np.float64))[None])[0]
    if not np.isfinite(u).all():
        raise ValueError("the simulator could not lay fiber along the path")
    keep = np.concatenate([[True], np.any(np.abs(np.diff(u, axis=0)) > 1e-12, axis=1)])
    return u[keep]


_SCATTER_SPACING_UNITS = 0.01


def _fiber_points(fiber: np.ndarray, spacing: float | None = None) -> np.ndarray:
    """A fiber polyline as points every ``spacing`` (default: the metric's 0.01 model units)."""
    from ...problems.extruder_path.problem import CHAMFER_SPACING, fiber_points

    return fiber_points(fiber[None], CHAMFER_SPACING if spacing is None else spacing)[0]


def _write_csv(path: Path, points: np.ndarray) -> None:
    lines = ["x,y"] + [f"{x:.6f},{y:.6f}" for x, y in points]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_gcode(path: str | Path, points: np.ndarray, *, units: str = "mm", feed_rate: float | None = None,
                origin: Sequence[float] | None = None, comment: str = "") -> Path:
    """Write an extruder path ``(k, 2)`` given in ``units`` as G-code: a G0 move to the start, then G1 moves.

    Coordinates are millimetres (G21), or inches (G20) when ``units == "in"``. ``origin`` is the bed
    position of the first point in those units (default: the points' own coordinates).
    """
    inches = units == "in"
    per_unit = 1.0 if inches else UNITS[units] * 100.0  # G-code units per target unit (1 model unit = 100 mm)
    xy = np.asarray(points, dtype=np.float64) * per_unit
    if origin is not None:
        origin = np.asarray(origin, dtype=np.float64)
        if origin.shape != (2,) or not np.isfinite(origin).all():
            raise ValueError(f"origin must be two finite numbers, got {origin!r}")
        xy = xy - xy[0] + origin
    if feed_rate is None:
        feed_rate = DEFAULT_FEED_RATE_MM_PER_MIN / (25.4 if inches else 1.0)
    if not (feed_rate > 0 and math.isfinite(feed_rate)):
        raise ValueError(f"feed_rate must be positive, got {feed_rate}")
    name = "in" if inches else "mm"
    lines = [f"; {comment}" if comment else "; amorsyn plan",
             f"; {len(xy)} points, {name}, feed {feed_rate:g} {name}/min; fiber feed and cut are printer-specific",
             "G20 ; inches" if inches else "G21 ; millimetres", "G90 ; absolute positioning",
             f"G0 X{xy[0, 0]:.4f} Y{xy[0, 1]:.4f}"]
    lines.append(f"G1 X{xy[1, 0]:.4f} Y{xy[1, 1]:.4f} F{feed_rate:g}")
    lines += [f"G1 X{x:.4f} Y{y:.4f}" for x, y in xy[2:]]
    path = Path(path)
    atomic_write_text(Path(path), "\n".join(lines) + "\n")
    return path


def _plot(path: Path, target: np.ndarray, unplanned: np.ndarray, planned: np.ndarray, design: np.ndarray,
          chamfer_unplanned: float, chamfer_planned: float, units: str) -> None:
    from scipy.spatial import cKDTree

    from ...report import _pyplot

    plt = _pyplot()
    tree = cKDTree(target)
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), sharex=True, sharey=True)
    vmax = max(chamfer_unplanned * 3, 1e-9)
    for ax, fiber, title, chamfer in ((axes[0], unplanned, "without planning (print the target)", chamfer_unplanned),
                                      (axes[1], planned, "planned extruder path", chamfer_planned)):
        ax.plot(*target.T, color="k", ls="--", lw=1, alpha=0.6, label="target")
        if fiber is planned:
            ax.plot(*design.T, color="C3", lw=0.8, label="extruder path")
        dense = _fiber_points(fiber, 0.5 * _SCATTER_SPACING_UNITS / UNITS[units])
        distance, _ = tree.query(dense)
        points = ax.scatter(*dense.T, c=distance, s=2, cmap="viridis", vmin=0, vmax=vmax, label="laid fiber")
        ax.set_title(f"{title}\nChamfer {chamfer:.4g} {units}", fontsize=9)
        ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="best")
    fig.colorbar(points, ax=axes, shrink=0.8, label=f"fiber point to target ({units})")
    fig.savefig(path, dpi=120)
    plt.close(fig)

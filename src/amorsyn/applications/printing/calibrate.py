"""Calibrate the taut-fiber leash to printed sine waves, following the paper's procedure.

The procedure (paper, appendix "Simulator"):

1. Print sine-shaped extruder paths of several amplitudes, for example 3.0-6.5 cm = 0.30-0.65
   units, on the real printer. Measure each printed fiber's amplitude.
2. Fit a line, printed = slope * commanded + intercept, for each wavelength.
3. Grid-search the simulator's parameters: for each setting, simulate the same sines and
   measure the simulated amplitudes. Pick the setting whose points have the smallest sum of
   squared (perpendicular) distances to the fitted line.

The leash has two calibration parameters: the free length l, and the bending length
lambda_b = ratio * l with ratio in [0, 1/3]. Searching over (l, ratio) keeps the constraint
lambda_b <= l / 3 a box. The search can be refined by "zooming": each round lays a 7 x 7
grid around the best setting, spanning one spacing of the previous grid on each side.
Every grid is one batched simulation.

The simulated sine ``sine_path(A, wavelength)``:
- starts at the origin with a straight lead-in of 0.3 along +x;
- then follows y = A sin(2 pi (x - 0.3) / wavelength) for 3 periods.

Its printed amplitude is half the peak-to-peak y of the laid fiber over the second period, in
the window x in [0.3 + 0.9 wavelength, 0.3 + 2.1 wavelength]. Each peak is refined by a
parabola through its three nearest fiber points.

Real calibration prints are not cut at 4.35 units of fiber, so calibration simulates them
without the fiber limit. The returned preset keeps ``fiber_limit`` (4.35 by default).

Measurements file: a CSV with a header row naming the columns ``commanded_amplitude``,
``printed_amplitude`` and ``wavelength``, in any order; other columns are ignored. The
wavelength is either given on every row, or only on the first row (then it applies to all).
Amplitude is the half peak-to-peak, in the units of the extruder path (1 unit ~ 10 cm).

The shipped example ``data/example_sine_measurements.csv`` is synthetic. It is the
``carbon-fiber`` preset's simulated response to sines of wavelength 1.0 and amplitudes
0.30, 0.35, ..., 0.65, "printed twice" with deviations of +0.002 and -0.002. Those deviations
leave the fitted line unchanged. It was written by::

    write_measurements(
        "example_sine_measurements.csv",
        synthetic_measurements(material("carbon-fiber"), np.arange(30, 66, 5) / 100, 1.0),
    )

Calibrating on it recovers l = 0.15, lambda_b = 0.05 (the test suite checks this).

``amorsyn calibrate extruder-path`` runs :func:`calibrate_extruder` (``amorsyn.cli.commands.CALIBRATIONS``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from amorsyn.problems.extruder_path.leash import FIBER_LIMIT, LeashParams, lay_fibers

from ...problems.extruder_path.materials import save_preset
from .sine_limits import check_representable

__all__ = [
    "MEASUREMENT_COLUMNS",
    "CalibrationGrid",
    "CalibrationResult",
    "SineLine",
    "calibrate",
    "calibrate_extruder",
    "check_measurements",
    "fit_lines",
    "read_measurements",
    "sine_amplitude",
    "sine_path",
    "sine_response",
    "synthetic_measurements",
    "write_measurements",
    "zoom_search",
]

MEASUREMENT_COLUMNS = ("commanded_amplitude", "printed_amplitude", "wavelength")
"""Columns of a measurements array `(k, 3)` and of the CSV header, in array order."""

LEAD_IN = 0.3
"""Straight lead-in of every calibration sine, along +x from the origin."""

_PERIODS = 3
_POINTS_PER_WAVELENGTH = 600  # chord error at the crests < 1e-4 for A / wavelength <= 0.65
_LEAD_IN_POINTS = 31
_MAX_RATIO = 1.0 / 3.0  # lambda_b <= l / 3 (see leash.py)
_ZOOM_POINTS = 7


@dataclass(frozen=True)
class CalibrationGrid:
    """The coarse search grid over free length l and bending ratio lambda_b / l.

    Zoom refinement stays inside the box these values span.

    Attributes:
        free_lengths: values of l, all > 0.
        bending_ratios: values of lambda_b / l, all in [0, 1/3].
    """

    free_lengths: tuple[float, ...] = tuple(round(0.02 * i, 10) for i in range(1, 16))
    bending_ratios: tuple[float, ...] = (0.0, 1 / 12, 1 / 6, 1 / 4, 1 / 3)

    def __post_init__(self) -> None:
        object.__setattr__(self, "free_lengths", tuple(sorted(map(float, self.free_lengths))))
        object.__setattr__(self, "bending_ratios", tuple(sorted(map(float, self.bending_ratios))))
        if not self.free_lengths or not self.bending_ratios:
            raise ValueError("CalibrationGrid needs at least one free length and one ratio")
        if self.free_lengths[0] <= 0 or not math.isfinite(self.free_lengths[-1]):
            raise ValueError(f"free_lengths must be finite and > 0, got {self.free_lengths}")
        if self.bending_ratios[0] < 0 or self.bending_ratios[-1] > _MAX_RATIO * (1 + 1e-9):
            raise ValueError(f"bending_ratios must lie in [0, 1/3], got {self.bending_ratios}")


@dataclass(frozen=True)
class SineLine:
    """A fitted amplitude line for one wavelength: printed = slope * commanded + intercept."""

    wavelength: float
    slope: float
    intercept: float

    def __call__(self, commanded: np.ndarray) -> np.ndarray:
        return self.slope * np.asarray(commanded, dtype=float) + self.intercept


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes:
        params: the calibrated parameters (a preset; save with ``materials.save_preset``).
        lines: the lines fitted to the measurements, one per wavelength.
        wavelength: wavelength of each simulated sine, `(k,)`.
        commanded: commanded amplitude of each simulated sine, `(k,)`.
        simulated: printed amplitude the calibrated simulator gives for each sine, `(k,)`.
        objective: sum of squared distances of the simulated points to their lines.
        grid: the coarse grid that was searched.
        grid_objective: objective at every coarse grid setting,
            `(len(grid.free_lengths), len(grid.bending_ratios))`.
    """

    params: LeashParams
    lines: tuple[SineLine, ...]
    wavelength: np.ndarray
    commanded: np.ndarray
    simulated: np.ndarray
    objective: float
    grid: CalibrationGrid = field(repr=False)
    grid_objective: np.ndarray = field(repr=False)


# ---- measurements -------------------------------------------------------------------------------


def read_measurements(path: str | Path) -> np.ndarray:
    """Read a sine-calibration measurements CSV (format in the module docstring).

    Args:
        path: the CSV file.

    Returns:
        Measurements `(k, 3)`, with columns ``MEASUREMENT_COLUMNS``.

    Raises:
        ValueError: with a one-line reason for an empty file, missing columns, a non-numeric
            or non-finite value, a missing wavelength, or fewer than 2 rows.
    """
    path = Path(path)
    with path.open(newline="", encoding="utf-8-sig") as file:
        reader = csv.reader(file)
        header = next(reader, None)
        if header is None:
            expected = ",".join(MEASUREMENT_COLUMNS)
            raise ValueError(f"{path}: empty file; expected a header {expected}")
        names = [name.strip() for name in header]
        missing = [name for name in MEASUREMENT_COLUMNS if name not in names]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)} in header {header}")
        index = [names.index(name) for name in MEASUREMENT_COLUMNS]
        rows = []
        for cells in reader:
            if not any(cell.strip() for cell in cells):
                continue  # blank line
            rows.append(_parse_row(path, reader.line_num, cells, index, first=not rows))
    if rows and any(math.isnan(row[2]) for row in rows):
        if not all(math.isnan(row[2]) for row in rows[1:]):
            raise ValueError(f"{path}: give the wavelength on every row or only on the first row")
        rows = [(c, p, rows[0][2]) for c, p, _ in rows]
    measurements = np.array(rows, dtype=float).reshape(-1, 3)
    try:
        return check_measurements(measurements)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


def _parse_row(path: Path, line: int, cells: list[str], index: list[int], *, first: bool) -> tuple[float, float, float]:
    values = []
    for name, i in zip(MEASUREMENT_COLUMNS, index, strict=True):
        text = cells[i].strip() if i < len(cells) else ""
        if not text and name == "wavelength" and not first:
            values.append(math.nan)  # inherits the first row's wavelength
            continue
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{path}, line {line}: {name} {text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{path}, line {line}: {name} is {text!r}, not a finite number")
        values.append(value)
    return values[0], values[1], values[2]


def check_measurements(measurements: np.ndarray) -> np.ndarray:
    """Measurements ``(k, 3)`` as floats; ``ValueError`` unless finite, positive and 2+ amplitudes per wavelength."""
    measurements = np.asarray(measurements, dtype=float)
    if measurements.ndim != 2 or measurements.shape[1] != 3:
        raise ValueError(f"measurements must have shape (k, 3), got {measurements.shape}")
    if measurements.shape[0] < 2:
        raise ValueError(f"need at least 2 measurement rows, got {measurements.shape[0]}")
    if not np.isfinite(measurements).all():
        raise ValueError("measurements have non-finite values")
    commanded, printed, wavelength = measurements.T
    if (commanded <= 0).any() or (printed < 0).any() or (wavelength <= 0).any():
        raise ValueError("amplitudes must be >= 0 (commanded > 0) and wavelengths > 0")
    for lam in np.unique(wavelength):
        if np.unique(commanded[wavelength == lam]).size < 2:
            raise ValueError(f"wavelength {lam:g} needs at least 2 distinct commanded amplitudes")
    return measurements


def write_measurements(path: str | Path, measurements: np.ndarray) -> Path:
    """Write measurements `(k, 3)` as a CSV that :func:`read_measurements` reads back exactly."""
    measurements = check_measurements(measurements)
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file, lineterminator="\n")
        writer.writerow(MEASUREMENT_COLUMNS)
        writer.writerows([[repr(float(v)) for v in row] for row in measurements])
    return path


def fit_lines(measurements: np.ndarray) -> tuple[SineLine, ...]:
    """Least-squares line printed = slope * commanded + intercept, per wavelength.

    Args:
        measurements: `(k, 3)`, columns ``MEASUREMENT_COLUMNS``.

    Returns:
        One line per distinct wavelength, in increasing wavelength.
    """
    measurements = check_measurements(measurements)
    commanded, printed, wavelength = measurements.T
    lines = []
    for lam in np.unique(wavelength):
        rows = wavelength == lam
        slope, intercept = np.polyfit(commanded[rows], printed[rows], 1)
        lines.append(SineLine(float(lam), float(slope), float(intercept)))
    return tuple(lines)


# ---- simulated sines ----------------------------------------------------------------------------


def sine_path(amplitude: float, wavelength: float) -> np.ndarray:
    """The calibration extruder path: lead-in, then 3 periods of a sine, `(n, 2)`.

    The number of points n does not depend on the arguments, so sines batch together.
    """
    lead = np.linspace(0.0, LEAD_IN, _LEAD_IN_POINTS)[:-1]
    x = np.linspace(0.0, _PERIODS * wavelength, _PERIODS * _POINTS_PER_WAVELENGTH + 1)
    y = amplitude * np.sin(2.0 * np.pi * x / wavelength)
    return np.concatenate([np.stack([lead, np.zeros_like(lead)], axis=1), np.stack([LEAD_IN + x, y], axis=1)])


def sine_response(
    params: LeashParams | Sequence[LeashParams],
    amplitudes: np.ndarray,
    wavelength: float | np.ndarray,
) -> np.ndarray:
    """Printed amplitudes the simulator gives for calibration sines (no fiber limit).

    Args:
        params: one parameter set for all sines, or one per sine (length k).
        amplitudes: commanded amplitudes, `(k,)`.
        wavelength: one wavelength, or one per sine `(k,)`.

    Returns:
        Printed (simulated) amplitudes, `(k,)`. NaN where the fiber misses the second period.
    """
    amplitudes = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    wavelengths = np.broadcast_to(np.asarray(wavelength, dtype=float), amplitudes.shape)
    if isinstance(params, LeashParams):
        params = [params] * amplitudes.size
    paths = np.stack([sine_path(a, lam) for a, lam in zip(amplitudes, wavelengths, strict=True)])
    path_length = np.hypot(*np.moveaxis(np.diff(paths, axis=1), -1, 0)).sum(axis=1)
    # The leash lays about as much fiber as the nozzle travels (less at bends), so a limit
    # of twice the path length never binds.
    uncapped = [
        LeashParams(p.free_length, p.bending_length, p.element_length, 2.0 * length + 1.0)
        for p, length in zip(params, path_length, strict=True)
    ]
    laid = lay_fibers(paths, uncapped)
    return np.array([sine_amplitude(f.fiber, lam) for f, lam in zip(laid, wavelengths, strict=True)])


def sine_amplitude(fiber: np.ndarray, wavelength: float) -> float:
    """Half peak-to-peak of a laid fiber over a calibration sine's second period (NaN if it misses it)."""
    x, y = fiber[:, 0], fiber[:, 1]
    inside = np.flatnonzero((x > LEAD_IN + 0.9 * wavelength) & (x < LEAD_IN + 2.1 * wavelength))
    inside = inside[(inside > 0) & (inside < y.size - 1)]
    if inside.size < 3:
        return math.nan

    def crest(sign: float) -> float:
        j = inside[np.argmax(sign * y[inside])]
        a, b, c = sign * y[j - 1 : j + 2]
        curvature = a - 2.0 * b + c
        # Vertex of the parabola through the crest and its two neighbours.
        return sign * (b - (a - c) ** 2 / (8.0 * curvature) if curvature < 0 else b)

    return 0.5 * (crest(1.0) - crest(-1.0))


def synthetic_measurements(
    params: LeashParams,
    amplitudes: np.ndarray,
    wavelength: float,
    *,
    repeats: int = 2,
    spread: float = 0.002,
    decimals: int = 4,
) -> np.ndarray:
    """Measurements a printer behaving exactly like ``params`` would give (for tests, examples).

    Each sine is "printed" ``repeats`` times. The deviations are spread evenly over
    [-spread, +spread] and are symmetric, so the fitted line is that of the noise-free
    response. Values are rounded to ``decimals``, as a ruler would read them.

    Args:
        params: the simulator standing in for the printer.
        amplitudes: commanded amplitudes, `(k,)`.
        wavelength: the sines' wavelength.
        repeats: prints per amplitude.
        spread: largest deviation of a print from the simulated amplitude.
        decimals: rounding of the printed amplitudes.

    Returns:
        Measurements `(k * repeats, 3)`, columns ``MEASUREMENT_COLUMNS``.
    """
    amplitudes = np.asarray(amplitudes, dtype=float)
    printed = sine_response(params, amplitudes, wavelength)
    deviation = spread * (np.linspace(-1.0, 1.0, repeats) if repeats > 1 else np.zeros(1))
    rows = [
        (a, round(p + e, decimals), wavelength)
        for a, p in zip(amplitudes, printed, strict=True)
        for e in deviation[::-1]
    ]
    return np.array(rows, dtype=float)


# ---- calibration --------------------------------------------------------------------------------


def calibrate(
    measurements: np.ndarray | str | Path,
    *,
    grid: CalibrationGrid | None = None,
    refine: int = 3,
    element_length: float = 0.01,
    fiber_limit: float = FIBER_LIMIT,
) -> CalibrationResult:
    """Fit the leash's (l, lambda_b) to printed sine amplitudes (the paper's procedure).

    Args:
        measurements: measurements `(k, 3)` (columns ``MEASUREMENT_COLUMNS``) or a CSV path.
        grid: the coarse grid over l and lambda_b / l; ``CalibrationGrid()`` if None.
        refine: rounds of zoom refinement after the coarse grid; 0 keeps the grid optimum.
        element_length: d of the simulator being calibrated (the response depends on it
            slightly).
        fiber_limit: fiber budget stored in the returned preset (not used while calibrating).

    Returns:
        The calibrated preset, the measured lines, the simulated amplitudes and the grid's
        objective values.

    Raises:
        ValueError: on invalid measurements (see :func:`read_measurements`).
    """
    if isinstance(measurements, str | Path):
        measurements = read_measurements(measurements)
    measurements = check_representable(check_measurements(measurements), element_length, LEAD_IN, _PERIODS)
    grid = CalibrationGrid() if grid is None else grid
    lines = fit_lines(measurements)
    sines = np.unique(measurements[:, [2, 0]], axis=0)  # (k, 2): distinct (wavelength, A)
    wavelength, commanded = sines[:, 0], sines[:, 1]
    line_of = {line.wavelength: line for line in lines}
    target = np.array([line_of[lam](a) for lam, a in sines])  # the line at each sine, (k,)
    slope = np.array([line_of[lam].slope for lam in wavelength])

    def objective(settings: list[tuple[float, float]]) -> np.ndarray:
        """Sum of squared distances to the lines for each (l, ratio) setting, `(s,)`."""
        params = [
            LeashParams(free, ratio * free, element_length, fiber_limit)
            for free, ratio in settings
            for _ in range(commanded.size)
        ]
        printed = sine_response(params, np.tile(commanded, len(settings)), np.tile(wavelength, len(settings))).reshape(
            len(settings), commanded.size
        )
        # Perpendicular distance to a line of slope s is the residual / sqrt(1 + s^2).
        cost = ((printed - target) ** 2 / (1.0 + slope**2)).sum(axis=1)
        return np.where(np.isfinite(cost), cost, np.inf)

    best, best_cost, grid_objective = zoom_search(
        objective, (np.array(grid.free_lengths), np.array(grid.bending_ratios)), refine
    )

    free, ratio = (float(v) for v in best)
    params = LeashParams(free, min(ratio, _MAX_RATIO) * free, element_length, fiber_limit)
    return CalibrationResult(
        params=params,
        lines=lines,
        wavelength=wavelength,
        commanded=commanded,
        simulated=sine_response(params, commanded, wavelength),
        objective=float(best_cost),
        grid=grid,
        grid_objective=grid_objective,
    )


def zoom_search(
    objective: Callable[[list[tuple[float, float]]], np.ndarray],
    axes: tuple[np.ndarray, np.ndarray],
    rounds: int,
) -> tuple[tuple[float, float], float, np.ndarray]:
    """Minimize ``objective`` over a 2-D grid, then zoom ``rounds`` times around the best point.

    Each zoom is a 7 x 7 grid spanning one spacing of the previous grid on either side, clipped
    to the first grid's box. ``objective`` maps a list of settings to their costs ``(s,)``.

    Returns:
        The best setting, its cost, and the costs on the first grid ``(len(axes[0]), len(axes[1]))``.
    """
    a0, a1 = (np.asarray(a, dtype=float) for a in axes)
    first = objective([(f, r) for f in a0 for r in a1]).reshape(a0.size, a1.size)
    i, j = (int(k) for k in np.unravel_index(np.argmin(first), first.shape))
    best, best_cost = (float(a0[i]), float(a1[j])), float(first[i, j])
    step = (_local_spacing(a0, i), _local_spacing(a1, j))
    box = ((a0[0], a0[-1]), (a1[0], a1[-1]))
    for _ in range(rounds):
        zoom = [
            np.unique(np.clip(np.linspace(c - s, c + s, _ZOOM_POINTS), lo, hi))
            for c, s, (lo, hi) in zip(best, step, box, strict=True)
        ]
        settings = [(f, r) for f in zoom[0] for r in zoom[1]]
        costs = objective(settings)
        k = int(np.argmin(costs))
        if costs[k] < best_cost:
            best, best_cost = settings[k], float(costs[k])
        step = tuple(2.0 * s / (_ZOOM_POINTS - 1) for s in step)
    return best, best_cost, first


def _local_spacing(axis: np.ndarray, i: int) -> float:
    """Largest gap from axis[i] to its neighbours; 0 for a single value (no refinement)."""
    gaps = np.diff(axis)
    neighbours = [gaps[k] for k in (i - 1, i) if 0 <= k < gaps.size]
    return float(max(neighbours)) if neighbours else 0.0


def calibrate_extruder(problem, measurements: str | Path, out: str | Path) -> dict:
    """Fit the leash of an ``ExtruderPath`` (keeping its d and fiber limit), write the preset TOML ``out``."""

    measurements, out = Path(measurements), Path(out)
    result = calibrate(
        measurements, element_length=problem.params.element_length, fiber_limit=problem.params.fiber_limit
    )
    save_preset(out, result.params, name=out.stem, source=f"calibrated by amorsyn calibrate on {measurements.name}")
    return {
        "preset": str(out),
        "free_length": result.params.free_length,
        "bending_length": result.params.bending_length,
        "objective": result.objective,
        "lines": [
            {"wavelength": line.wavelength, "slope": line.slope, "intercept": line.intercept} for line in result.lines
        ],
    }

"""Calibrate the Bullet fiber simulator to printed sine waves, with the leash's sine procedure.

The procedure, sines and amplitude measurement are those of
:mod:`amorsyn.applications.printing.calibrate`:

1. Fit a line, printed = slope x commanded + intercept, per wavelength, to measured sines.
2. For each setting on a grid of 1-3 ``BulletParams`` fields, simulate the same sines. The
   paper calibrated the authors' two, ``spring_stiffness`` and ``head_friction``, which is
   the default grid.
3. Keep the setting whose simulated amplitudes have the smallest sum of squared perpendicular
   distances to the lines.

There is no zoom refinement: a Bullet sine costs seconds, not milliseconds.

Two things differ from the leash. The amplitude is read over the second period, so each sine
is simulated only up to 0.6 wavelengths past it; this leaves room for the lag and the fallen
tail. And the fiber limit is lifted while calibrating, since real calibration prints are not
cut at 4.35.

Cost: about (settings x distinct sines) Bullet runs, each of seconds. Pass ``executor`` to spread
the runs.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from amorsyn.applications.printing.calibrate import (
    LEAD_IN,
    SineLine,
    check_measurements,
    fit_lines,
    read_measurements,
    sine_amplitude,
    sine_path,
)
from amorsyn.problems.extruder_path.bullet import (
    BulletParams,
    BulletSimulationError,
    bullet_material,
    lay_fiber_bullet,
)

__all__ = [
    "BulletCalibrationReport",
    "BulletGrid",
    "bullet_sine_response",
    "calibrate_bullet",
]

_MEASURED_UNTIL = 2.1  # wavelengths after the lead-in: the end of the measured window
_TAIL = 0.6  # extra wavelengths simulated past it (lag + the fallen tail)
_NUMERIC_FIELDS = {f.name for f in fields(BulletParams)}


@dataclass(frozen=True)
class BulletGrid:
    """The calibration grid: candidate values for 1-3 ``BulletParams`` fields.

    Attributes:
        values: field name -> candidate values. Every combination is simulated.
    """

    values: Mapping[str, tuple[float, ...]] = field(
        default_factory=lambda: {
            "spring_stiffness": (10.0, 15.0, 20.0),
            "head_friction": (1.2, 1.5, 1.8),
        }
    )

    def __post_init__(self) -> None:
        if not 1 <= len(self.values) <= 3:
            raise ValueError(f"BulletGrid takes 1-3 parameters, got {len(self.values)}")
        frozen = {}
        for name, candidates in self.values.items():
            if name not in _NUMERIC_FIELDS:
                raise ValueError(f"{name!r} is not a BulletParams field")
            candidates = tuple(sorted(float(v) for v in candidates))
            if not candidates or not all(math.isfinite(v) for v in candidates):
                raise ValueError(f"BulletGrid.{name} needs finite values, got {candidates}")
            frozen[name] = candidates
        object.__setattr__(self, "values", frozen)

    def settings(self, base: BulletParams) -> list[BulletParams]:
        """Every combination of the candidate values, applied to ``base``.

        Raises:
            ValueError: if a combination is not valid ``BulletParams``.
        """
        names = list(self.values)
        return [
            replace(base, **dict(zip(names, combo, strict=True)))
            for combo in itertools.product(*(self.values[n] for n in names))
        ]


@dataclass(frozen=True, eq=False)
class BulletCalibrationReport:
    """Outcome of :func:`calibrate_bullet`.

    Attributes:
        lines: the lines fitted to the measurements, one per wavelength.
        wavelength: wavelength of each simulated sine, `(k,)`.
        commanded: commanded amplitude of each simulated sine, `(k,)`.
        simulated: printed amplitudes of the chosen setting, `(k,)` (NaN for a failed run).
        objective: sum of squared distances of the chosen setting's points to their lines.
        grid: the grid searched.
        settings: every setting tried, in grid order.
        objectives: objective of each setting, `(len(settings),)`; inf if a run failed.
        amplitudes: printed amplitudes of every setting, `(len(settings), k)`.
    """

    lines: tuple[SineLine, ...]
    wavelength: np.ndarray
    commanded: np.ndarray
    simulated: np.ndarray
    objective: float
    grid: BulletGrid
    settings: tuple[BulletParams, ...] = field(repr=False)
    objectives: np.ndarray = field(repr=False)
    amplitudes: np.ndarray = field(repr=False)


def _calibration_sine(amplitude: float, wavelength: float) -> np.ndarray:
    """The leash's calibration sine, cut 0.6 wavelengths after the measured window."""
    path = sine_path(amplitude, wavelength)
    keep = path[:, 0] <= LEAD_IN + (_MEASURED_UNTIL + _TAIL) * wavelength
    return path[keep]


def _one_sine(job: tuple[BulletParams, float, float]) -> float:
    """Printed amplitude of one sine (NaN if the run fails). Top-level, so it pickles."""
    params, amplitude, wavelength = job
    path = _calibration_sine(amplitude, wavelength)
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    # Lift the fiber limit (the fiber is never longer than the path) and allow the travel.
    travel_time = length / params.speed
    uncapped = replace(
        params,
        fiber_limit=max(params.fiber_limit, 2.0 * length + 1.0),
        time_limit=max(params.time_limit, 2.0 * travel_time + 10.0),
    )
    try:
        laid = lay_fiber_bullet(path, uncapped)
    except BulletSimulationError:
        return math.nan
    return sine_amplitude(laid.fiber, wavelength)


def bullet_sine_response(
    params: BulletParams | Sequence[BulletParams],
    amplitudes: np.ndarray,
    wavelength: float | np.ndarray,
    *,
    executor: Executor | None = None,
) -> np.ndarray:
    """Printed amplitudes the Bullet simulator gives for the calibration sines.

    Args:
        params: one parameter set for all sines, or one per sine (length k).
        amplitudes: commanded amplitudes, `(k,)`.
        wavelength: one wavelength, or one per sine `(k,)`.
        executor: optional executor to run the sines on (e.g. a process pool); default: here.

    Returns:
        Printed amplitudes `(k,)`, measured as in ``calibrate``: half the peak-to-peak of the
        laid fiber over the second period. NaN where a run failed.
    """
    amplitudes = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    wavelengths = np.broadcast_to(np.asarray(wavelength, dtype=float), amplitudes.shape)
    if isinstance(params, BulletParams):
        params = [params] * amplitudes.size
    jobs = list(zip(params, amplitudes.tolist(), wavelengths.tolist(), strict=True))
    mapper = map if executor is None else executor.map
    return np.array(list(mapper(_one_sine, jobs)), dtype=float)


def calibrate_bullet(
    measurements: np.ndarray | str | Path,
    *,
    grid: BulletGrid | None = None,
    base: BulletParams | None = None,
    executor: Executor | None = None,
) -> tuple[BulletParams, BulletCalibrationReport]:
    """Grid-search 1-3 Bullet parameters so simulated sines match printed ones.

    Args:
        measurements: measurements `(k, 3)` (columns ``calibrate.MEASUREMENT_COLUMNS``) or a
            CSV path, as for ``calibrate.calibrate``.
        grid: parameters and candidate values; ``BulletGrid()`` (stiffness x head friction)
            if None.
        base: the values of every other field; the ``carbon-fiber`` preset if None.
        executor: optional executor for the Bullet runs.

    Returns:
        The best setting, and the report with every setting's objective and amplitudes.

    Raises:
        ValueError: on invalid measurements or grid values, or if every setting failed.
    """
    if isinstance(measurements, str | Path):
        measurements = read_measurements(measurements)
    measurements = check_measurements(measurements)
    grid = BulletGrid() if grid is None else grid
    base = bullet_material("carbon-fiber") if base is None else base
    settings = grid.settings(base)

    lines = fit_lines(measurements)
    sines = np.unique(measurements[:, [2, 0]], axis=0)  # distinct (wavelength, amplitude)
    wavelength, commanded = sines[:, 0], sines[:, 1]
    line_of = {line.wavelength: line for line in lines}
    target = np.array([line_of[lam](a) for lam, a in sines])
    slope = np.array([line_of[lam].slope for lam in wavelength])

    k = commanded.size
    printed = bullet_sine_response(
        [s for s in settings for _ in range(k)],
        np.tile(commanded, len(settings)),
        np.tile(wavelength, len(settings)),
        executor=executor,
    ).reshape(len(settings), k)
    # Perpendicular distance to a line of slope s is the residual / sqrt(1 + s^2).
    cost = ((printed - target) ** 2 / (1.0 + slope**2)).sum(axis=1)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    if not np.isfinite(cost).any():
        raise ValueError("every Bullet calibration run failed")
    best = int(np.argmin(cost))
    report = BulletCalibrationReport(
        lines=lines,
        wavelength=wavelength,
        commanded=commanded,
        simulated=printed[best],
        objective=float(cost[best]),
        grid=grid,
        settings=tuple(settings),
        objectives=cost,
        amplitudes=printed,
    )
    return settings[best], report

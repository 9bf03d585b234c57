"""What a calibration sine may be: measurements the leash simulator can represent, checked before
any simulation (:func:`amorsyn.applications.printing.calibrate.calibrate` calls it)."""

from __future__ import annotations

import numpy as np

MAX_SINE_PATH = 100.0
"""Most path one simulated calibration sine may have, in units (a print lays 4.35): the simulation's
time and memory grow with it."""
MIN_ELEMENTS_PER_WAVELENGTH = 10
"""A wavelength shorter than this many fiber elements is below what the laid fiber resolves."""


def check_representable(measurements: np.ndarray, element_length: float, lead_in: float, periods: int) -> np.ndarray:
    """Measurements ``(k, 3)`` (commanded, printed, wavelength), or a one-line ``ValueError`` naming the
    first row outside the limits above. A sine's path is at most lead-in + periods (wavelength + 4
    amplitude): each period runs one wavelength along x and at most 4 amplitudes along y."""
    commanded, _, wavelength = np.asarray(measurements, dtype=float).T
    with np.errstate(over="ignore"):
        too_long = lead_in + periods * (wavelength + 4.0 * commanded) > MAX_SINE_PATH
    shortest = MIN_ELEMENTS_PER_WAVELENGTH * element_length
    for bad, limit in (
        (
            wavelength < shortest,
            f"a wavelength of at least {shortest:g} ({MIN_ELEMENTS_PER_WAVELENGTH} fiber elements)",
        ),
        (too_long, f"at most {MAX_SINE_PATH:g} units of path per sine (1 unit = 10 cm)"),
    ):
        if bad.any():
            row = int(np.argmax(bad))
            raise ValueError(
                f"measurement row {row + 1} (amplitude {commanded[row]:g}, wavelength {wavelength[row]:g}) is "
                f"outside what the simulator represents: {limit}"
            )
    return np.asarray(measurements, dtype=float)

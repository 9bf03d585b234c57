"""Calibrating the Bullet simulator to sine measurements (slow: a dozen short Bullet prints)."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from amorsyn.applications.printing.calibrate_bullet import BulletGrid, bullet_sine_response, calibrate_bullet
from amorsyn.problems.extruder_path.bullet import bullet_material


@pytest.mark.slow
def test_calibration_recovers_the_generating_setting():
    # Short, low sines (wavelength 0.4) keep this to a few seconds per run.
    amplitudes, wavelength = np.array([0.06, 0.1]), 0.4
    truth = bullet_material("kevlar")
    printed = bullet_sine_response(truth, amplitudes, wavelength)
    assert np.all((printed > 0) & (printed < amplitudes)) and printed[1] > printed[0]
    measurements = np.stack([amplitudes, printed, np.full(2, wavelength)], axis=1)
    grid = BulletGrid({"head_friction": (1.51, 2.1)})
    best, report = calibrate_bullet(measurements, grid=grid, base=truth)
    assert best.head_friction == 1.51 and report.objective < 1e-20  # deterministic runs
    assert report.objectives.shape == (2,) and report.objectives[1] > 0

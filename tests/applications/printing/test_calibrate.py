"""The sine calibration of the leash (``amorsyn calibrate extruder-path``): measurements, grid search, presets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import amorsyn.applications.printing as printing
from amorsyn.applications.printing.calibrate import (
    CalibrationGrid,
    calibrate,
    calibrate_extruder,
    fit_lines,
    read_measurements,
    synthetic_measurements,
    write_measurements,
)
from amorsyn.problems.extruder_path.leash import FIBER_LIMIT
from amorsyn.problems.extruder_path.materials import MATERIALS, load_material, load_preset, save_preset
from amorsyn.problems.extruder_path.problem import ExtruderPath

EXAMPLE_CSV = Path(printing.__file__).parent / "data" / "example_sine_measurements.csv"
CARBON = MATERIALS["carbon-fiber"]


def test_example_measurements_are_the_documented_synthetic_carbon_fiber_prints():
    regenerated = synthetic_measurements(CARBON, np.arange(30, 66, 5) / 100, 1.0)
    np.testing.assert_allclose(read_measurements(EXAMPLE_CSV), regenerated, atol=1e-12)


def test_calibration_recovers_the_preset_that_generated_the_measurements(tmp_path):
    result = calibrate(EXAMPLE_CSV)
    assert result.params.free_length == pytest.approx(CARBON.free_length, rel=0.02)
    assert result.params.bending_length == pytest.approx(CARBON.bending_length, rel=0.05)
    assert result.params.element_length == CARBON.element_length
    assert result.params.fiber_limit == FIBER_LIMIT
    (line,) = result.lines
    np.testing.assert_allclose(result.simulated, line(result.commanded), atol=2e-3)
    assert result.grid_objective.shape == (15, 5)
    path = save_preset(tmp_path / "calibrated.toml", result.params, name="calibrated")
    assert load_preset(path) == result.params


def test_calibration_grid_search_without_refinement_picks_the_best_grid_point():
    measurements = read_measurements(EXAMPLE_CSV)
    grid = CalibrationGrid(free_lengths=(0.05, 0.15, 0.25), bending_ratios=(0.0, 1 / 3))
    result = calibrate(measurements, grid=grid, refine=0)
    assert (result.params.free_length, result.params.bending_length) == pytest.approx((0.15, 0.05))
    assert result.objective == pytest.approx(result.grid_objective.min())


def test_measurement_csv_round_trip_and_single_wavelength_form(tmp_path):
    measurements = read_measurements(EXAMPLE_CSV)
    path = write_measurements(tmp_path / "m.csv", measurements)
    np.testing.assert_array_equal(read_measurements(path), measurements)
    path.write_text("printed_amplitude,commanded_amplitude,wavelength,note\n0.25,0.3,2.0,first print\n0.55,0.6,,\n")
    np.testing.assert_array_equal(read_measurements(path), [[0.3, 0.25, 2.0], [0.6, 0.55, 2.0]])
    (line,) = fit_lines(read_measurements(path))
    assert (line.wavelength, line.slope, line.intercept) == pytest.approx((2.0, 1.0, -0.05))


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty file"),
        ("commanded_amplitude,printed_amplitude\n0.3,0.25\n0.6,0.55\n", "missing column"),
        ("commanded_amplitude,printed_amplitude,wavelength\n0.3,nan,1\n0.6,0.5,1\n", "finite"),
        ("commanded_amplitude,printed_amplitude,wavelength\n0.3,0.25,1\n", "at least 2"),
        ("commanded_amplitude,printed_amplitude,wavelength\n0.3,abc,1\n0.6,0.5,1\n", "number"),
        ("commanded_amplitude,printed_amplitude,wavelength\n0.3,0.2,1\n0.3,0.2,1\n", "distinct"),
        (
            "commanded_amplitude,printed_amplitude,wavelength\n0.3,0.2,\n0.6,0.5,1\n",
            "not a number",
        ),
        (
            "commanded_amplitude,printed_amplitude,wavelength\n0.3,0.2,1\n0.5,0.4,\n0.6,0.5,1\n",
            "every row or only on the first",
        ),
    ],
)
def test_read_measurements_rejects_bad_csvs_with_one_line_errors(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        read_measurements(path)
    assert "\n" not in str(err.value)


def test_calibrate_extruder_writes_a_preset_the_problem_loads(tmp_path):
    problem = ExtruderPath()
    summary = calibrate_extruder(problem, EXAMPLE_CSV, tmp_path / "mine.toml")
    assert summary["preset"] == str(tmp_path / "mine.toml")
    params = load_material(tmp_path / "mine.toml")
    assert (params.free_length, params.bending_length) == (summary["free_length"], summary["bending_length"])
    assert (params.element_length, params.fiber_limit) == (problem.params.element_length, problem.params.fiber_limit)
    assert ExtruderPath(material=str(tmp_path / "mine.toml")).params == params
    (line,) = summary["lines"]
    assert line["wavelength"] == 1.0 and 0.8 < line["slope"] < 1.0

"""Table numbers: means with standard errors over seeds, and their text."""

import math

import numpy as np

from amorsyn.formatting import fmt, mean_and_se


def test_mean_and_standard_error_over_seeds():
    mean, se = mean_and_se([1.0, 2.0, 3.0])
    assert mean == 2.0 and math.isclose(se, 1 / math.sqrt(3))
    assert np.isnan(mean_and_se([5.0])[1])  # one seed: no error bar


def test_error_bars_are_printed_unless_at_rounding_level():
    assert fmt(0.0226, 0.0017) == "0.0226 ± 0.0017"
    assert fmt(998.7, 0.67) == "998.7 ± 0.67"
    # identical values over seeds (a lookup baseline) leave only float noise in the error
    values = [0.02114] * 3
    assert fmt(*map(float, mean_and_se(values))) == "0.0211"
    assert fmt(820.0, 0.0) == "820" and fmt(820.0, float("nan")) == "820"
    assert fmt(None) == "–"


def test_cells_switch_notation_by_magnitude():
    assert fmt(0.00012345) == "1.23e-04" and fmt(0.5) == "0.5000" and fmt(123.456) == "123.5"
    assert fmt(float("nan")) == "–" and fmt(3.0) == "3"


def test_means_and_errors_are_taken_over_the_first_axis():
    mean, se = mean_and_se([[1.0, 10.0], [3.0, 10.0]])
    np.testing.assert_allclose(mean, [2.0, 10.0])
    np.testing.assert_allclose(se, [1.0, 0.0])
    assert np.isnan(mean_and_se([[1.0, 2.0]])[1]).all()

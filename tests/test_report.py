import math

import numpy as np

from amorsyn.report import fmt, mean_and_se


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

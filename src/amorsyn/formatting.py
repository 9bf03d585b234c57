"""Numbers as report tables print them: means with standard errors over seeds, and their text.

Below the report and the pipeline, so a problem's own report section formats as the core does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def mean_and_se(values: Any) -> tuple[Any, Any]:
    """Mean and standard error over the first axis (the seeds); the error is NaN for one value."""
    a = np.asarray(values, dtype=float)
    se = a.std(axis=0, ddof=1) / np.sqrt(len(a)) if len(a) > 1 else np.full(a.shape[1:], np.nan)
    return a.mean(axis=0), se


def fmt(value: float | None, se: float | None = None) -> str:
    """A table cell: 4 decimals (scientific below 1e-3, one decimal from 100), `` ± se`` if any."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    a = abs(value)
    if float(value).is_integer() and a < 1e7:
        text = f"{value:.0f}"
    elif a >= 100:
        text = f"{value:.1f}"
    else:
        text = f"{value:.4f}" if a >= 1e-3 else f"{value:.2e}"
    # an error at rounding level (identical values over seeds, e.g. a lookup) is no error
    if se is not None and not math.isnan(se) and se > 1e-9 * a:
        text += f" ± {se:.2g}"
    return text

"""The quick presets of the three problems, at smoke size, against their committed expected figures.

Each figure must lie within its tolerance of the expected value. The tolerances come from measured
variation, not from a guess: ``python scripts/measure_guard_variation.py`` runs every guarded preset
several times with each BLAS kernel and thread count and writes, beside the expected figures,
``tolerances.json`` (3 times each figure's spread over those runs; a figure that moves more than 5 %
is not guarded, and tests/expected/TOLERANCES.md says so). A change that moves a figure fails here;
if the move is intended, rewrite the expected figures in the same commit
(``python scripts/update_expected_figures.py``, then the tolerance script) and say why in its message.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

EXPECTED = Path(__file__).resolve().parents[1] / "expected"
SHARED_RUN = pytest.mark.xdist_group("extruder-path-quick")
"""On the test process of the extruder's report test, which reads the same finished run."""
GUARDS = (
    ("ballistic", "quick"),
    pytest.param("extruder-path", "quick", marks=SHARED_RUN),
    ("soft-robot", "smoke"),
)
"""(problem, preset) of each guarded run: each problem's quick preset, soft-robot's at smoke size
(its quick preset takes minutes)."""


def figures(results: dict[str, Any]) -> dict[str, float]:
    """``weight/method/metric`` -> value of every figure of a reproduce report (timings are not figures)."""
    from amorsyn.pipeline.compare import tables

    return {
        f"{weight}/{method}/{metric}": float(value)
        for weight, methods in tables(results).items()
        for method, row in methods.items()
        for metric, value in row["metrics"].items()
        if value is not None
    }


def moved(found: dict[str, float], rows: dict[str, dict[str, Any]]) -> list[str]:
    """Every guarded figure outside its tolerance, missing, or not measured, one line each."""
    lines = [f"{name}: not in the tolerance table (rerun the tolerance script)" for name in found if name not in rows]
    for name, row in rows.items():
        if "dropped" in row:
            continue
        if name not in found:
            lines.append(f"{name}: missing from this run")
        elif abs(found[name] - row["expected"]) > row["tolerance"]:
            lines.append(f"{name}: {found[name]!r}, expected {row['expected']!r} +- {row['tolerance']:.3g}")
    return lines


def test_moved_flags_a_figure_outside_its_tolerance():
    rows = {"0/a/x": {"expected": 1.0, "tolerance": 0.1}, "0/a/y": {"expected": 1.0, "dropped": "unstable"}}
    assert moved({"0/a/x": 1.05, "0/a/y": 9.0}, rows) == []
    assert moved({"0/a/x": 1.2, "0/a/y": 9.0}, rows) == ["0/a/x: 1.2, expected 1.0 +- 0.1"]
    assert moved({"0/a/y": 1.0, "0/b/z": 2.0}, rows) == [
        "0/b/z: not in the tolerance table (rerun the tolerance script)",
        "0/a/x: missing from this run",
    ]


@pytest.mark.parametrize(("problem", "preset"), GUARDS)
def test_quick_preset_reproduces_its_expected_figures(finished_reproductions, problem, preset):
    out = finished_reproductions(problem, preset)
    expected = EXPECTED / f"{problem}-{preset}"
    table = json.loads((expected / "tolerances.json").read_text())
    reference = figures(json.loads((expected / "results.json").read_text()))
    assert {k: r["expected"] for k, r in table["figures"].items()} == reference, "tolerances.json is stale"
    lines = moved(figures(json.loads((out / "results.json").read_text())), table["figures"])
    assert not lines, (
        f"{problem} --preset {preset} moved figures from {expected}; if intended, run "
        "`python scripts/update_expected_figures.py` and `python scripts/measure_guard_variation.py` "
        "and say why in the commit message:\n" + "\n".join(lines)
    )

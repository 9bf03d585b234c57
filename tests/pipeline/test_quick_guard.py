"""The quick presets of the three problems, at smoke size, against their committed expected figures.

A change that moves one of these figures fails here; if the move is intended, rewrite the expected
figures in the same commit (``python scripts/update_expected_figures.py``) and say why in its
message. The comparison is ``amorsyn reproduce ... --compare-to`` itself (one seed: each figure
agrees within 3 % of its size, :mod:`amorsyn.pipeline.compare`).
"""

from __future__ import annotations

from pathlib import Path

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


@pytest.mark.parametrize(("problem", "preset"), GUARDS)
def test_quick_preset_reproduces_its_expected_figures(reproduced, capsys, problem, preset):
    from amorsyn.cli import main

    out = reproduced(problem, preset)
    capsys.readouterr()
    expected = EXPECTED / f"{problem}-{preset}"
    code = main(["reproduce", problem, "--preset", preset, "--out", str(out), "--compare-to", str(expected)])
    printed = capsys.readouterr().out
    moved = [line for line in printed.splitlines() if "DISAGREES" in line or "only in" in line]
    assert code == 0 and not moved, (
        f"{problem} --preset {preset} moved figures (or rows) from {expected}; if intended, run "
        "`python scripts/update_expected_figures.py` and say why in the commit message:\n" + "\n".join(moved)
    )

"""`amorsyn reproduce ... --compare-to`: the rule, committed reports against themselves, a changed preset."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import pytest

from amorsyn.cli.main import main
from amorsyn.config import TrainConfig
from amorsyn.pipeline.compare import RELATIVE_FLOOR, compare, load_results, z_score
from amorsyn.problems.ballistic import Ballistic

RESULTS = Path(__file__).resolve().parents[2] / "results"
COMMITTED = sorted(p.parent for p in RESULTS.glob("*/results.json") if "methods" in json.loads(p.read_text()))
"""The committed reproduce reports (a benchmark's report, such as EngiBench's anytime one, is not one)."""


def test_z_is_the_difference_in_combined_standard_errors_with_a_relative_floor():
    assert z_score(1.0, 0.03, 1.2, 0.04) == pytest.approx(-0.2 / 0.05)
    # zero errors (one seed): the floor, 1 % of the larger value, is the unit
    assert z_score(100.0, 0.0, 97.0, 0.0) == pytest.approx(3.0 / (RELATIVE_FLOOR * 100.0))
    assert z_score(0.0, 0.0, 0.0, 0.0) == 0.0 and z_score(5.0, 0.0, 5.0, 0.0) == 0.0
    # a tiny error still cannot make a 0.1 % difference significant
    assert abs(z_score(1.000, 1e-9, 1.001, 1e-9)) < 0.2


@pytest.mark.parametrize("report", COMMITTED, ids=lambda p: p.name)
def test_every_committed_report_agrees_with_itself(report):
    results = load_results(report)
    rows = compare(results, results)
    assert rows and all(r.z == 0.0 and r.agrees() for r in rows)
    assert {r.method for r in rows} == set(results["methods"]) | {
        m for table in results.get("tables", {}).get("by_reg_weight", {}).values() for m in table
    }


def test_the_command_compares_a_report_without_its_parts_and_runs_nothing(tmp_path, capsys):
    report = tmp_path / "ballistic-quick"
    shutil.copytree(RESULTS / "ballistic-quick", report)
    before = {p.relative_to(report): p.read_bytes() for p in report.rglob("*") if p.is_file()}
    code = main(["reproduce", "ballistic", "--preset", "quick", "--out", str(report), "--compare-to", str(report)])
    out = capsys.readouterr().out
    assert code == 0 and "DISAGREES" not in out and "figures agree within |z| <= 3" in out
    assert {p.relative_to(report): p.read_bytes() for p in report.rglob("*") if p.is_file()} == before


def test_a_missing_reference_and_no_aggregate_are_one_line_errors(tmp_path, capsys):
    base = ["reproduce", "ballistic", "--preset", "quick", "--out", str(tmp_path / "r")]
    assert main([*base, "--compare-to", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has no results.json" in err
    assert not (tmp_path / "r").exists()  # refused before anything ran
    assert main([*base, "--compare-to", str(RESULTS / "ballistic-quick"), "--no-aggregate"]) == 2
    assert "drop --no-aggregate" in capsys.readouterr().err


def _small_preset(**changes):
    settings = {
        "n_samples": 400,
        "split": (300, 50, 50),
        "seeds": (0,),
        "n_optimize": 3,
        "surrogate": TrainConfig(epochs=4, batch_size=32, lr=3e-3),
        "encoder": TrainConfig(epochs=3, batch_size=32, lr=3e-3),
        "direct": TrainConfig(epochs=3, batch_size=32, lr=3e-3),
    }
    return dataclasses.replace(Ballistic.presets["quick"], **{**settings, **changes})


def test_a_changed_preset_is_flagged_where_its_figures_moved(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(Ballistic.presets, "compare-a", _small_preset())
    # the encoder trains 40 epochs instead of 3: its row moves (one seed: by far more than 3 % of its
    # figures), the surrogate's and the others' do not
    monkeypatch.setitem(
        Ballistic.presets, "compare-b", _small_preset(encoder=TrainConfig(epochs=40, batch_size=32, lr=3e-3))
    )
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["reproduce", "ballistic", "--preset", "compare-a", "--out", str(a), "--quiet"]) == 0
    assert main(["reproduce", "ballistic", "--preset", "compare-b", "--out", str(b), "--quiet"]) == 0
    capsys.readouterr()
    # b is finished: compared without running again
    code = main(["reproduce", "ballistic", "--preset", "compare-b", "--out", str(b), "--compare-to", str(a)])
    out = capsys.readouterr().out
    assert code == 1 and "training" not in out
    flagged = {line.split("`")[1] for line in out.splitlines() if "DISAGREES" in line}
    assert flagged == {"encoder"}, out
    rows = compare(load_results(b), load_results(a))
    assert all(r.agrees() for r in rows if r.method != "encoder")
    assert any(r.method == "direct-optimization" and r.z == 0.0 for r in rows)
    # a looser threshold lets the moved row pass: the exit code follows --compare-threshold
    worst = max(abs(r.z) for r in rows)
    loose = ["--compare-threshold", str(math.ceil(worst + 1))]
    assert (
        main(["reproduce", "ballistic", "--preset", "compare-b", "--out", str(b), "--compare-to", str(a), *loose]) == 0
    )
    # and the aggregated file of b is what it compared
    assert json.loads((b / "results.json").read_text())["preset"] == "compare-b"

"""Reports: the results-table script and the reproduce figures."""

import numpy as np


def test_results_table_script_prints_ours_beside_the_papers(tmp_path, capsys, monkeypatch):
    import json
    import runpy
    import sys
    from pathlib import Path

    import pytest

    row = {
        "metrics": {"successes": 990.0},
        "metrics_se": {"successes": 2.0},
        "seconds_per_design": 1e-4,
        "designs_per_second": 1e5,
        "seeds": [0, 1, 2],
    }
    (tmp_path / "results.json").write_text(
        json.dumps(
            {
                "problem": "soft-robot",
                "methods": {"encoder": row},
                "tables": {"by_reg_weight": {"0.03": {"encoder": row}, "0.05": {"encoder": row}}},
            }
        )
    )
    script = str(Path(__file__).parents[1] / "scripts" / "results_table.py")
    monkeypatch.setattr(sys, "argv", [script, str(tmp_path), "successes", "--sweep"])
    runpy.run_path(script, run_name="__main__")
    out = capsys.readouterr().out
    assert "| `encoder` | 990 ± 2 / 986.3 | 990 ± 2 / 975 |" in out  # the paper's encoder at 0.03 and 0.05
    monkeypatch.setattr(sys, "argv", [script, str(tmp_path), "successes", "--reg-weight", "0.5"])
    with pytest.raises(SystemExit, match="no weight 0.5"):
        runpy.run_path(script, run_name="__main__")


def test_figures_skip_the_worst_cases_when_no_designs_cover_them(tmp_path):
    # a fresh clone keeps the encoder's per-goal costs but not its designs: the report must still
    # draw what it can, not fail on a figure with no columns
    from types import SimpleNamespace

    from amorsyn.data.dataset import Dataset
    from amorsyn.pipeline.report import write_figures

    n = 10
    test = Dataset(np.zeros((n, 2)), np.zeros((n, 2)), np.arange(2 * n, dtype=float).reshape(n, 2), np.arange(n))
    from amorsyn.store.rundir import RunDir

    runs = RunDir(tmp_path)
    parts = runs.part(0, 1.0, "encoder").parent
    parts.mkdir(parents=True)
    repro = SimpleNamespace(
        out=tmp_path,
        runs=runs,
        preset=SimpleNamespace(seeds=[0]),
        default_reg=1.0,
        splits=lambda: (test, test, test),
        method_table=lambda: {},
    )
    problem = SimpleNamespace(
        design_shape=(2,),
        goal_shape=(2,),
        evaluation_goals=lambda data: data.g,
        simulate=lambda theta: theta,
        draw=lambda ax, theta, u, g: ax.plot(*u, "o"),
    )
    cost = np.arange(n, dtype=float)  # the worst goals are the last four
    np.save(parts / "encoder.true_cost.npy", cost)
    np.save(parts / "direct-optimization.theta.npy", np.zeros((4, 2)))  # designs for the first four goals only
    assert [p.name for p in write_figures(repro, problem)] == ["samples.png"]
    np.save(parts / "direct-optimization.theta.npy", np.zeros((n, 2)))  # now they cover every goal
    assert [p.name for p in write_figures(repro, problem)] == ["samples.png", "encoder_worst_cases.png"]
    assert (tmp_path / "figures" / "encoder_worst_cases.png").stat().st_size > 0


def test_the_report_shows_each_methods_tails_and_the_best_of_k_by_the_true_simulator(tmp_path, monkeypatch):
    import json

    from amorsyn.config import Preset, TrainConfig
    from amorsyn.pipeline import Reproduction
    from amorsyn.problems.ballistic import Ballistic

    preset = Preset(
        n_samples=300,
        split=(200, 50, 50),
        seeds=(0,),
        surrogate=TrainConfig(epochs=3, batch_size=16),
        encoder=TrainConfig(epochs=2, batch_size=16),
        direct=TrainConfig(epochs=1, batch_size=16),
        n_optimize=3,
        candidates=3,
    )
    monkeypatch.setitem(Ballistic.presets, "tails", preset)
    out = tmp_path / "run"
    Reproduction("ballistic", "tails", out, progress=False, log=lambda m: None).run()
    methods = json.loads((out / "results.json").read_text())["methods"]
    for name, row in methods.items():
        t = row["tails"]
        assert t["p50"] <= t["p90"] <= t["p99"] <= t["max"], name
        # the worst goal's error is the problem's own max metric; the mean lies inside the range
        assert np.isclose(t["max"], row["metrics"]["max_abs_error"]), name
        assert 0.0 <= t["failure_rate"] <= 1.0
    k_row = methods["encoder-candidates3"]["best_of_k"]
    assert k_row["k"] == 3
    first, best = k_row["first"]["mean"], k_row["best_of_k"]["mean"]
    # the first candidate is what the row itself returns; the best of 3 by the true simulator is
    # never worse on any goal, so on no quantile either
    assert np.isclose(first["max"], methods["encoder-candidates3"]["tails"]["max"])
    assert all(best[k] <= first[k] + 1e-12 for k in ("p50", "p90", "p99", "max", "failure_rate"))
    assert best["p50"] < first["p50"]  # three different heads: the best of them is really better
    report = (out / "results.md").read_text()
    assert "### Tails" in report and "| `encoder-candidates3`: best of 3 by the true simulator |" in report
    assert "No tails for" not in report


def test_methods_whose_parts_recorded_no_tails_are_named_not_given_numbers():
    from amorsyn.pipeline.report import tails_table

    row = {"metrics": {"err": 1.0}, "seconds_per_design": 1.0, "designs_per_second": 1.0}
    with_tails = {**row, "tails": {"p50": 0.5, "p90": 0.9, "p99": 1.5, "max": 2.0, "failure_rate": 0.1}}
    text = tails_table({"new": with_tails, "old": row})
    assert "| method | p50 | p90 | p99 | max | failure rate | goals without the metric |" in text
    assert "| `new` | 0.5000 | 0.9000 | 1.5000 | 2 | 0.1000 | – |" in text
    assert "No tails for `old`" in text and "`old` |" not in text


def test_tails_are_averaged_over_seeds_with_their_spread_and_a_missing_value_left_out():
    from amorsyn.pipeline.aggregate import mean_over_seeds

    def part(seed, p50, p99):
        return {
            "seed": seed,
            "n_goals": 10,
            "metrics": {"err": p50},
            "seconds_per_design": 1.0,
            "designs_per_second": 1.0,
            "tails": {"p50": p50, "p99": p99, "failure_rate": 0.1 * seed},
        }

    # a seed whose goals all lacked the metric has a null quantile (NaN written as JSON null)
    row = mean_over_seeds([part(0, 1.0, 3.0), part(1, 2.0, None), part(2, 3.0, 5.0)])
    assert row["tails"]["p50"] == 2.0 and np.isclose(row["tails_se"]["p50"], 1 / np.sqrt(3))
    assert row["tails"]["p99"] == 4.0 and np.isclose(row["tails"]["failure_rate"], 0.1)
    # a part made before tails were recorded: no tails for the row rather than a partial mean
    old = {k: v for k, v in part(1, 2.0, 4.0).items() if k != "tails"}
    assert "tails" not in mean_over_seeds([part(0, 1.0, 3.0), old])

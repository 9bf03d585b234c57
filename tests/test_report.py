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

    from amorsyn.data import Dataset
    from amorsyn.report import write_figures

    n = 10
    test = Dataset(np.zeros((n, 2)), np.zeros((n, 2)), np.arange(2 * n, dtype=float).reshape(n, 2), np.arange(n))
    from amorsyn.runs import RunDir

    runs = RunDir(tmp_path)
    parts = runs.part(0, 1.0, "encoder").parent
    parts.mkdir(parents=True)
    repro = SimpleNamespace(
        out=tmp_path, runs=runs, preset=SimpleNamespace(seeds=[0]), default_reg=1.0, splits=lambda: (test, test, test)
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

"""The extruder path's section of results.md: made from extra parts the quick preset makes, read only."""

import json
import math

import numpy as np
import pytest

from amorsyn.problem.protocols import evaluation_goals
from amorsyn.problems.extruder_path.problem import ExtruderPath
from amorsyn.problems.extruder_path.shapes import SHAPES
from amorsyn.store.rundir import RunDir


@pytest.mark.xdist_group("extruder-path-quick")  # the quick guard reads the same finished run
def test_quick_preset_runs_end_to_end(tmp_path, reproduced):
    from amorsyn.fit.optimize import direct_optimize
    from amorsyn.pipeline import Reproduction
    from amorsyn.store.checkpoints import load_model

    reproduced("extruder-path", "quick").rename(tmp_path / "q")
    repro = Reproduction("extruder-path", "quick", tmp_path / "q", progress=False, log=lambda m: None)
    results = json.loads((tmp_path / "q" / "results.json").read_text())
    methods = results["methods"]
    for method in (
        "encoder",
        "direct-learning",
        "direct-optimization",
        "direct-optimization-batched",
        "nearest-neighbour",
        "encoder-refined",
        "encoder-refined+bfgs3",
        "encoder-refined+corrected1x2",
        "direct-optimization-refined",
    ):
        assert math.isfinite(methods[method]["metrics"]["chamfer"])
    text = (tmp_path / "q" / "results.md").read_text()
    for heading in ("Baselines on the test goals", "Table 6", "Shape test", "L_do"):
        assert heading in text
    shapes = json.loads((tmp_path / "q" / "extruder" / "shapes.json").read_text())["seed-0"]
    assert set(shapes["no-planning"]) == set(SHAPES)
    assert {
        "encoder",
        "encoder-refined",
        "encoder+bfgs3",
        "encoder-refined+bfgs3",
        "encoder+corrected1x2",
        "encoder-refined+corrected1x2",
    } <= set(shapes)
    for figure in ("fig3_test_paths.png", "fig3_shapes.png"):
        assert (tmp_path / "q" / "figures" / figure).stat().st_size > 10_000
    # the section's L_do run at the pipeline's lambda_do took the direct-optimization part's designs:
    # they are what the same BFGS run gives
    runs = RunDir(tmp_path / "q")
    assert runs.read_extra(0, 1.5, "tune-L_do-0.0006")["designs_from"] == "parts/seed-0/reg-1.5/direct-optimization"
    problem = ExtruderPath(iterations=60)
    surrogate = load_model(runs.model(0, "surrogate"), problem)[0]
    goals = evaluation_goals(problem, repro.splits()[2])
    fresh = direct_optimize(problem.direct_optimization_problem(6e-4), surrogate, goals[:1], gtol=1e-7, maxiter=15)
    np.testing.assert_allclose(
        runs.extra_array(0, 1.5, "tune-L_do-0.0006", "theta")[0], fresh.theta[0], rtol=0, atol=1e-12
    )
    # the section only reads: without its extra parts it has nothing to say, whatever the data
    for path in (tmp_path / "q" / "extra").rglob("test-no-planning.json"):
        path.unlink()
    assert problem.report_section(runs, "quick", results) == ""


def test_best_weight_table_gives_no_best_weight_to_designs_shared_by_the_grid(tmp_path):
    from amorsyn.problems.extruder_path.report import ExtruderSection

    # the grid's direct-optimization runs once, at its first weight, and serves 1.5 too
    runs = RunDir(tmp_path)
    for reg, record in ((0.1, {}), (1.5, {"designs_from_reg_weight": 0.1})):
        path = runs.part(0, reg, "direct-optimization")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"method": "direct-optimization", **record}))

    def row(chamfer):
        return {"metrics": {"chamfer": chamfer}, "metrics_se": {"chamfer": 0.0}}

    table = {
        "0.1": {"encoder": row(0.010), "direct-optimization": row(0.0099)},
        "1.5": {"encoder": row(0.0088), "direct-optimization": row(0.0099)},
    }
    section = ExtruderSection(ExtruderPath(n_points=16), runs, "paper", {"tables": {"by_reg_weight": table}})
    lines = "\n".join(section.best_table(None))
    assert "| `encoder` | 1.5 | 0.0088 |" in lines
    assert "| `direct-optimization` | any (one run for the grid) | 0.0099 |" in lines


def test_extra_parts_follow_the_preset():
    problem = ExtruderPath()
    quick = {p.name: p for p in problem.extra_parts("quick")}
    paper = {p.name: p for p in problem.extra_parts("paper")}
    # the quick preset's L_do runs are shorter than its figure: the figure draws the table's designs
    assert "test-direct-optimization" in quick and "test-direct-optimization" not in paper
    # with refinement, the plain encoder's refinement is the refined row built from the plain encoder
    assert quick["shapes-encoder+bfgs3"].method == "encoder-refined+bfgs3"
    assert quick["shapes-encoder+bfgs3"].variant == {"start": "encoder", "refined_surrogate": False}
    assert not any(name.startswith("shapes-encoder-refined") or "+" in name for name in paper)
    assert paper["test-L_do"].best_of == tuple(f"tune-L_do-{w:g}" for w in (1e-4, 3e-4, 6e-4, 1e-3))
    assert paper["tune-L_do-0.0003"].n_goals == 40 and paper["test-L_do"].n_goals == 50
    assert problem.goal_set("shapes", None).shape == (len(SHAPES), problem.n_points, 2)

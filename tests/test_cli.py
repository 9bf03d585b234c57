import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from amorsyn.cli.main import main

ROOT = Path(__file__).parents[1]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """generate -> train surrogate, encoder, direct-learning on ballistic through the CLI."""
    d = tmp_path_factory.mktemp("cli")
    data, sur, enc, dl = d / "data", d / "sur", d / "enc", d / "dl"
    fast = ["--epochs", "15", "--batch-size", "32", "--lr", "3e-3", "--quiet"]
    assert (
        main(["generate", "ballistic", "--n", "1200", "--out", str(data), "--seed", "0", "--workers", "2", "--quiet"])
        == 0
    )
    assert main(["train", "ballistic", "--method", "surrogate", "--data", str(data), "--out", str(sur), *fast]) == 0
    assert (
        main(
            [
                "train",
                "ballistic",
                "--method",
                "encoder",
                "--data",
                str(data),
                "--out",
                str(enc),
                "--surrogate",
                str(sur),
                *fast,
            ]
        )
        == 0
    )
    assert (
        main(["train", "ballistic", "--method", "direct-learning", "--data", str(data), "--out", str(dl), *fast]) == 0
    )
    return d


def test_problems_lists_the_builtins(capsys):
    code, out, _ = run(capsys, "problems")
    assert code == 0 and "ballistic" in out


def test_python_m_and_version():
    out = subprocess.run([sys.executable, "-m", "amorsyn", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("amorsyn ")


def test_evaluate_every_method(pipeline, capsys):
    d = pipeline
    results = {}
    for method, model in [("encoder", "enc"), ("direct-learning", "dl"), ("direct-optimization", "sur")]:
        out = d / f"{method}.json"
        code, _, err = run(
            capsys,
            "evaluate",
            "ballistic",
            "--method",
            method,
            "--model",
            d / model,
            "--data",
            d / "data",
            "--out",
            out,
            "--n-goals",
            "40",
        )
        assert code == 0, err
        results[method] = json.loads(out.read_text())
        assert set(results[method]) >= {"metrics", "seconds_per_design", "designs_per_second", "n_goals"}
    err = {m: r["metrics"]["mean_abs_error"] for m, r in results.items()}
    assert err["encoder"] < 0.3 * err["direct-learning"]
    assert err["direct-optimization"] < 0.3 * err["direct-learning"]


def test_evaluate_writes_strict_json_a_figure_that_is_not_finite_being_null(pipeline, capsys, monkeypatch, tmp_path):
    from amorsyn.judge.evaluation import Evaluation

    summary = Evaluation.summary
    monkeypatch.setattr(Evaluation, "summary", lambda self: {**summary(self), "extra": [float("nan"), 1.0]})
    out = tmp_path / "e.json"
    args = ("evaluate", "ballistic", "--method", "encoder", "--model", pipeline / "enc", "--data", pipeline / "data")
    code, printed, err = run(capsys, *args, "--out", out, "--n-goals", "5")
    assert code == 0, err

    def refuse(constant):
        raise AssertionError(f"{constant} is not JSON")

    for text in (out.read_text(), printed):
        assert json.loads(text, parse_constant=refuse)["extra"] == [None, 1.0]


def test_simulate_and_synthesize(pipeline, capsys, tmp_path):
    goals = np.array([[3.0], [6.0], [9.0]])
    np.save(tmp_path / "g.npy", goals)
    code, _, err = run(
        capsys,
        "synthesize",
        "ballistic",
        "--model",
        pipeline / "enc",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "theta.npy",
    )
    assert code == 0, err
    theta = np.load(tmp_path / "theta.npy")
    assert theta.shape == (3, 1)
    code, _, err = run(
        capsys, "simulate", "ballistic", "--designs", tmp_path / "theta.npy", "--out", tmp_path / "u.npy"
    )
    assert code == 0, err
    np.testing.assert_allclose(np.load(tmp_path / "u.npy"), goals, atol=0.3)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["generate", "no-such-problem", "--n", "3", "--out", "{tmp}/x"], "unknown problem"),
        (["generate", "ballistic", "--n", "0", "--out", "{tmp}/x"], "must be positive"),
        (["generate", "ballistic", "--n", "3", "--out", "{tmp}/x", "--simulator", "warp"], "simulators"),
        (["simulate", "ballistic", "--designs", "{tmp}/missing.npy", "--out", "{tmp}/u.npy"], "does not exist"),
        (["simulate", "ballistic", "--designs", "{tmp}/text.npy", "--out", "{tmp}/u.npy"], "cannot read"),
        (["simulate", "ballistic", "--designs", "{tmp}/wide.npy", "--out", "{tmp}/u.npy"], "must have shape"),
        (["simulate", "ballistic", "--designs", "{tmp}/outside.npy", "--out", "{tmp}/u.npy"], "outside the design"),
        (
            ["synthesize", "ballistic", "--model", "{enc}", "--goals", "{tmp}/nan.npy", "--out", "{tmp}/t.npy"],
            "NaN or infinite",
        ),
        (
            ["synthesize", "ballistic", "--model", "{tmp}", "--goals", "{tmp}/ok.npy", "--out", "{tmp}/t.npy"],
            "no model checkpoint",
        ),
        (
            ["synthesize", "ballistic", "--model", "{sur}", "--goals", "{tmp}/ok.npy", "--out", "{tmp}/t.npy"],
            "holds a surrogate",
        ),
        (["train", "ballistic", "--method", "encoder", "--data", "{data}", "--out", "{tmp}/r"], "needs --surrogate"),
        (
            ["train", "ballistic", "--method", "surrogate", "--data", "{tmp}", "--out", "{tmp}/r"],
            "not an amorsyn dataset",
        ),
        (["reproduce", "ballistic", "--preset", "nope", "--out", "{tmp}/r"], "no preset"),
    ],
)
def test_bad_input_gives_one_line_error_and_nonzero_exit(pipeline, capsys, tmp_path, argv, message):
    np.save(tmp_path / "wide.npy", np.zeros((3, 2)))
    np.save(tmp_path / "outside.npy", np.array([[0.3], [2.0]]))
    np.save(tmp_path / "nan.npy", np.array([[1.0], [np.nan]]))
    np.save(tmp_path / "ok.npy", np.array([[1.0]]))
    (tmp_path / "text.npy").write_text("not an array")
    subs = {"tmp": tmp_path, "enc": pipeline / "enc", "sur": pipeline / "sur", "data": pipeline / "data"}
    code, out, err = run(capsys, *[a.format(**subs) for a in argv])
    assert code != 0
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_reproduce_quick_meets_the_foundation_targets(tmp_path, capsys):
    code, out, err = run(capsys, "reproduce", "ballistic", "--preset", "quick", "--out", tmp_path, "--quiet")
    assert code == 0, err
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["problem"] == "ballistic" and results["preset"] == "quick"
    m = {k: v["metrics"]["mean_abs_error"] for k, v in results["methods"].items()}
    goal_range = 100 / 9.81
    assert m["encoder"] < 0.01 * goal_range and m["direct-optimization"] < 0.01 * goal_range
    assert m["encoder"] <= 0.1 * m["direct-learning"] and m["direct-optimization"] <= 0.1 * m["direct-learning"]
    for v in results["methods"].values():
        assert v["seconds_per_design"] > 0 and v["designs_per_second"] > 0
    assert (tmp_path / "results.md").read_text().count("|") > 10
    assert (tmp_path / "figures" / "goal_to_design.png").stat().st_size > 10_000
    # rerunning resumes: nothing is retrained, the same numbers come back, also in a directory made
    # before a preset field existed (a missing field counts as its default)
    record = json.loads((tmp_path / "preset.json").read_text())
    del record["encoder_options"], record["n_optimize_batched"]
    (tmp_path / "preset.json").write_text(json.dumps(record))
    code, _, err = run(capsys, "reproduce", "ballistic", "--preset", "quick", "--out", tmp_path, "--quiet")
    assert code == 0, err
    assert json.loads((tmp_path / "results.json").read_text())["methods"] == results["methods"]
    # --status reads the directory without changing it: everything done, then one part undone
    code, out, err = run(capsys, "reproduce", "ballistic", "--preset", "quick", "--out", tmp_path, "--status")
    n_parts = len(results["methods"])
    assert code == 0, err
    assert f"{n_parts} of {n_parts} evaluations done" in out and "to do" not in out
    (tmp_path / "parts/seed-0/reg-0/encoder.json").unlink()
    code, out, err = run(capsys, "reproduce", "ballistic", "--preset", "quick", "--out", tmp_path, "--status")
    assert f"{n_parts - 1} of {n_parts} evaluations done" in out
    assert [line.split()[-1] for line in out.splitlines() if " encoder " in line] == ["trained"]
    assert not (tmp_path / "parts/seed-0/reg-0/encoder.json").exists()
    import torch

    direct = tmp_path / "runs/seed-0/reg-0/direct-learning"
    (tmp_path / "parts/seed-0/reg-0/direct-learning.json").unlink()
    (direct / "model.pt").unlink()
    torch.save({"epoch": 3}, direct / "training-state.pt")
    code, out, err = run(capsys, "reproduce", "ballistic", "--preset", "quick", "--out", tmp_path, "--status")
    assert [line.split(" direct-learning ")[1].strip() for line in out.splitlines() if " direct-learning " in line] == [
        "training  epoch 3/40"
    ]


def test_the_demo_runs_end_to_end(tmp_path, capsys):
    # the README's first command
    code, out, err = run(capsys, "demo", "--out", tmp_path / "demo", "--quiet")
    assert code == 0, err
    assert "demo finished" in out
    assert (tmp_path / "demo" / "figures" / "goal_to_design.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "demo" / "results.json").read_text())["problem"] == "ballistic"


def test_same_seed_same_trained_model(pipeline, tmp_path):
    from amorsyn.store.checkpoints import read_checkpoint

    fast = ["--epochs", "15", "--batch-size", "32", "--lr", "3e-3", "--quiet"]
    assert (
        main(
            [
                "train",
                "ballistic",
                "--method",
                "surrogate",
                "--data",
                str(pipeline / "data"),
                "--out",
                str(tmp_path / "again"),
                *fast,
            ]
        )
        == 0
    )
    a, b = read_checkpoint(pipeline / "sur")[1], read_checkpoint(tmp_path / "again")[1]
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)


def test_refine_after_amortize_and_nearest_neighbour(pipeline, capsys):
    d = pipeline
    base = ["--data", d / "data", "--n-goals", "30"]
    run(capsys, "evaluate", "ballistic", "--method", "encoder", "--model", d / "enc", "--out", d / "e.json", *base)
    code, _, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "encoder",
        "--model",
        d / "enc",
        "--refine-steps",
        "10",
        "--out",
        d / "er.json",
        *base,
    )
    assert code == 0, err
    plain, refined = (json.loads((d / f).read_text()) for f in ("e.json", "er.json"))
    assert refined["refine_steps"] == 10
    assert refined["metrics"]["mean_abs_error"] <= plain["metrics"]["mean_abs_error"] + 1e-9
    code, _, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "encoder",
        "--model",
        d / "enc",
        "--refine-steps",
        "10",
        "--corrections",
        "2",
        "--out",
        d / "ec.json",
        *base,
    )
    assert code == 0, err
    corrected = json.loads((d / "ec.json").read_text())
    assert corrected["corrections"] == 2
    assert corrected["metrics"]["mean_abs_error"] <= plain["metrics"]["mean_abs_error"] + 1e-12
    code, _, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "encoder",
        "--model",
        d / "enc",
        "--corrections",
        "2",
        "--out",
        d / "bad.json",
        *base,
    )
    assert code == 2 and "--corrections needs --refine-steps" in err and not (d / "bad.json").exists()
    code, _, err = run(capsys, "evaluate", "ballistic", "--method", "nearest-neighbour", "--out", d / "nn.json", *base)
    assert code == 0, err
    assert json.loads((d / "nn.json").read_text())["metrics"]["mean_abs_error"] < 0.1


def test_evaluate_judges_by_the_data_problem_at_the_models_weight(pipeline, capsys, tmp_path):
    # options a model was trained with (here a drag the closed-form simulator ignores, and a
    # regularizer weight) do not change the physics or cost it is judged by, except the weight
    d = pipeline
    code, _, err = run(
        capsys,
        "train",
        "ballistic",
        "--method",
        "encoder",
        "--data",
        d / "data",
        "--surrogate",
        d / "sur",
        "--out",
        tmp_path / "enc",
        "--epochs",
        "2",
        "--quiet",
        "--option",
        "drag=0.2",
        "--reg-weight",
        "0.01",
    )
    assert code == 0, err
    code, _, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "encoder",
        "--model",
        tmp_path / "enc",
        "--data",
        d / "data",
        "--n-goals",
        "5",
        "--out",
        tmp_path / "e.json",
    )
    assert code == 0, err
    config = json.loads((tmp_path / "e.json").read_text())["problem_config"]
    assert config["drag"] == 0.05 and config["reg_weight"] == 0.01


def test_candidates_through_the_cli(pipeline, capsys, tmp_path):
    d = pipeline
    np.save(tmp_path / "g.npy", np.array([[3.0], [6.0]]))
    code, _, err = run(
        capsys,
        "synthesize",
        "ballistic",
        "--model",
        d / "enc",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "t.npy",
        "--candidates",
        "2",
    )
    assert code == 2 and "candidate heads" in err
    code, _, err = run(
        capsys,
        "train",
        "ballistic",
        "--method",
        "encoder",
        "--candidates",
        "2",
        "--data",
        d / "data",
        "--surrogate",
        d / "sur",
        "--out",
        tmp_path / "enc2",
        "--epochs",
        "3",
        "--quiet",
    )
    assert code == 0, err
    code, _, err = run(
        capsys,
        "synthesize",
        "ballistic",
        "--model",
        tmp_path / "enc2",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "t.npy",
        "--candidates",
        "2",
    )
    assert code == 0, err
    assert np.load(tmp_path / "t.npy").shape == (2, 2, 1)
    # evaluate: the surrogate's first candidate, and beside it the best of the two by the true simulator
    code, _, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "encoder",
        "--model",
        tmp_path / "enc2",
        "--data",
        d / "data",
        "--n-goals",
        "20",
        "--out",
        tmp_path / "e.json",
    )
    assert code == 0, err
    assert "r_K: the best of 2 candidates by the true simulator (2 true simulations per goal)" in err
    summary = json.loads((tmp_path / "e.json").read_text())
    ranked = summary["best_of_k"]
    assert ranked["k"] == 2 and ranked["simulations"] == 40
    first, best = ranked["first"], ranked["best_of_k"]
    assert np.isclose(first["mean_abs_error"], summary["metrics"]["mean_abs_error"])  # what the method returns
    assert first["max"] == summary["tails"]["max"]
    assert all(best[k] <= first[k] for k in ("mean_abs_error", "p50", "p90", "max", "failure_rate"))
    # a single-design encoder has no r_K to report
    code, _, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "encoder",
        "--model",
        d / "enc",
        "--data",
        d / "data",
        "--n-goals",
        "5",
        "--out",
        tmp_path / "one.json",
    )
    assert code == 0 and "best_of_k" not in json.loads((tmp_path / "one.json").read_text()) and "r_K" not in err


def test_shipped_soft_robot_model_synthesizes_without_training(capsys, tmp_path):
    goals = np.array([[0.8, 9.6, -1.0, 4.5], [-2.0, 9.0, 1.5, 4.2]])
    np.save(tmp_path / "g.npy", goals)
    code, _, err = run(capsys, "synthesize", "soft-robot", "--goals", tmp_path / "g.npy", "--out", tmp_path / "t.npy")
    assert code == 0, err
    theta = np.load(tmp_path / "t.npy")
    assert theta.shape == (2, 40) and (theta >= 0.8).all() and (theta <= 1.2).all()
    code, _, err = run(capsys, "simulate", "soft-robot", "--designs", tmp_path / "t.npy", "--out", tmp_path / "u.npy")
    assert code == 0, err
    tip = np.load(tmp_path / "u.npy")[:, 61]
    assert (np.linalg.norm(tip - goals[:, :2], axis=1) < 0.1).all()
    # the paper preset's encoder ships beside it, chosen by name
    code, _, err = run(
        capsys,
        "synthesize",
        "soft-robot",
        "--model",
        "soft-robot-paper",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "p.npy",
    )
    assert code == 0, err
    code, _, err = run(capsys, "simulate", "soft-robot", "--designs", tmp_path / "p.npy", "--out", tmp_path / "v.npy")
    assert code == 0, err
    shape = np.load(tmp_path / "v.npy")
    assert (np.linalg.norm(shape[:, 61] - goals[:, :2], axis=1) < 0.1).all()
    assert all(np.linalg.norm(shape[i] - goals[i, 2:], axis=1).min() > 0.9 for i in range(2))  # clear of the obstacle


def test_a_shipped_model_is_chosen_by_name(capsys, tmp_path):
    np.save(tmp_path / "g.npy", np.array([[0.8, 9.6, -1.0, 4.5]]))
    code, out, err = run(
        capsys,
        "synthesize",
        "soft-robot",
        "--model",
        "soft-robot",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "t.npy",
    )
    assert code == 0 and "shipped/soft-robot/encoder" in out, err
    code, _, err = run(
        capsys,
        "synthesize",
        "soft-robot",
        "--model",
        "extruder-path-carbon-fiber",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "t.npy",
    )
    assert code == 2 and "trained for problem 'extruder-path'" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(
        capsys,
        "synthesize",
        "soft-robot",
        "--model",
        "nonesuch",
        "--goals",
        tmp_path / "g.npy",
        "--out",
        tmp_path / "t.npy",
    )
    assert code == 2 and "nor a shipped model" in err and "extruder-path-kevlar" in err


def test_calibrate_extruder_path_through_the_cli(capsys, tmp_path):
    csv = ROOT / "src" / "amorsyn" / "applications" / "printing" / "data" / "example_sine_measurements.csv"
    code, out, err = run(capsys, "calibrate", "extruder-path", "--measurements", csv, "--out", tmp_path / "p.toml")
    assert code == 0, err
    assert "free_length" in (tmp_path / "p.toml").read_text()
    code, _, err = run(
        capsys, "calibrate", "extruder-path", "--measurements", tmp_path / "nope.csv", "--out", tmp_path / "q.toml"
    )
    assert code == 2 and "does not exist" in err


def test_plan_with_the_shipped_carbon_fiber_model(capsys, tmp_path):
    (tmp_path / "t.csv").write_text("x,y\n0,0\n10,0\n20,5\n30,0\n40,-5\n50,0\n60,5\n")
    code, out, err = run(capsys, "plan", tmp_path / "t.csv", "--out", tmp_path / "plan")
    assert code == 0, err
    summary = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert summary["chamfer_planned"] < summary["chamfer_unplanned"]
    for name in ["extruder_path.csv", "extruder_path.gcode", "plan.png", "fiber_planned.csv", "fiber_unplanned.csv"]:
        assert (tmp_path / "plan" / name).stat().st_size > 0


def test_plan_with_the_shipped_kevlar_model(capsys, tmp_path):
    (tmp_path / "t.csv").write_text("0,0\n10,0\n20,5\n30,0\n40,-5\n50,0\n60,5\n")
    code, _, err = run(capsys, "plan", tmp_path / "t.csv", "--out", tmp_path / "plan", "--material", "kevlar")
    assert code == 0, err
    summary = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert summary["chamfer_planned"] < summary["chamfer_unplanned"]

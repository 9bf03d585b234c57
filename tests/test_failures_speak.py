"""Failures that speak and inputs checked at the door: every case a new user met, as a command
line sees it (exit status, one line, no traceback, no work wasted)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from amorsyn.cli.main import main
from amorsyn.judge.ladder import RungSettings
from amorsyn.judge.verify import synthesize_verified
from amorsyn.problems.ballistic import Ballistic
from test_verify import ClosedForm, low_angles
from toy_problems import CountingBallistic


class BrokenBallistic(Ballistic):
    """Its simulator raises on every design (with ``broken``, the default; else it is the ball's)."""

    def __init__(self, reg_weight=None, *, broken: bool = True, **kw):
        super().__init__(reg_weight, **kw)
        self.broken = bool(broken)
        self.options["broken"] = self.broken

    def simulate(self, theta):
        if self.broken:
            raise RuntimeError("solver diverged at step 3")
        return super().simulate(theta)


def test_the_ladder_gives_every_rung_a_share_so_none_is_starved():
    # a wrong surrogate whose corrections never pass: with the whole budget they took every
    # simulation and the later rungs were "tried 0"
    problem = CountingBallistic()
    goals = np.array([[3.0], [5.0], [7.0]])
    result = synthesize_verified(
        problem,
        low_angles(problem, 0.3),
        goals,
        surrogate=ClosedForm(problem, 3.0),
        rungs=["corrections", "direct-optimization", "true-optimization"],
        budget_sims=13,
        settings=RungSettings(correction_steps=1),
    )
    records = {r.rung: r for r in result.records}
    assert records["corrections"].given_simulations == 3 * 4  # 12 left, 3 rungs: 4 each
    assert records["corrections"].simulations <= 12
    assert records["direct-optimization"].tried > 0 and records["true-optimization"].tried > 0
    assert all(r.simulations <= r.given_simulations for r in result.records)
    assert (result.simulations <= 13).all() and result.passed.any()
    assert "sims given" in result.table()


def test_a_verify_whose_every_simulation_fails_says_why(tmp_path, capsys):
    problem = BrokenBallistic()
    result = synthesize_verified(problem, low_angles(problem), np.array([[3.0], [5.0]]), budget_sims=2)
    assert result.first_error() == "RuntimeError: solver diverged at step 3"
    rows = result.goal_rows()
    assert all(r["simulator_error"] == "RuntimeError: solver diverged at step 3" for r in rows)
    assert result.summary()["failed_simulations"] == result.summary()["simulations"] > 0
    assert "the first error: RuntimeError: solver diverged" in result.table()


@pytest.fixture(scope="module")
def ballistic_run(tmp_path_factory):
    from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
    from amorsyn.store.checkpoints import save_model
    from amorsyn.testing import sample_dataset

    root = tmp_path_factory.mktemp("run")
    problem = Ballistic()
    data = root / "data"
    assert main(["generate", "ballistic", "--n", "300", "--out", str(data), "--quiet"]) == 0
    train, val = sample_dataset(problem, 300, seed=0).split((250, 50, 0))[:2]
    config = TrainConfig(epochs=2, batch_size=32)
    surrogate = fit_surrogate(problem, train, val, config, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, config, progress=False).model
    save_model(
        root / "enc", encoder, problem=problem, role="encoder", train_config=config.to_dict(), companion=surrogate
    )
    return root, data, root / "enc"


def test_evaluate_whose_every_simulation_fails_exits_non_zero_with_the_first_error(tmp_path, capsys):
    name = "test_failures_speak:BrokenBallistic"
    data = tmp_path / "data"  # made while the simulator worked; judged after it broke
    assert main(["generate", name, "--n", "100", "--out", str(data), "--option", "broken=false", "--quiet"]) == 0
    argv = ["evaluate", name, "--method", "nearest-lookup", "--data", str(data), "--option", "broken=true"]
    code = main([*argv, "--out", str(tmp_path / "r.json"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1, err
    assert err[0].startswith("amorsyn evaluate: error: every one of the ")
    assert err[0].endswith(" simulations failed; the first error: RuntimeError: solver diverged at step 3")
    assert json.loads((tmp_path / "r.json").read_text())["first_simulator_error"].startswith("RuntimeError")


def test_a_report_of_the_wrong_structure_is_one_line_with_its_own_exit_code(tmp_path, capsys):
    for bad in ({"methods": [1, 2]}, {"methods": {"encoder": 3}}, {"methods": {"encoder": {"metrics": {"x": "hi"}}}}):
        (tmp_path / "ref").mkdir(exist_ok=True)
        (tmp_path / "ref" / "results.json").write_text(json.dumps(bad))
        argv = ["reproduce", "ballistic", "--preset", "quick", "--out", str(tmp_path / "o"), "--compare-to"]
        code = main([*argv, str(tmp_path / "ref"), "--aggregate-only"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "is not a reproduce report's results.json" in err[0], err


def test_an_unwritable_out_is_refused_before_the_work(ballistic_run, tmp_path, capsys):
    _, data, model = ballistic_run
    blocker = tmp_path / "file"
    blocker.write_text("")
    t = ["train", "ballistic", "--method", "surrogate", "--data", str(data), "--out", str(blocker), "--quiet"]
    assert main(t) == 2 and "is a file, expected a directory" in capsys.readouterr().err
    np.save(tmp_path / "g.npy", np.array([[3.0], [5.0]]))
    s = ["synthesize", "ballistic", "--model", str(model), "--goals", str(tmp_path / "g.npy"), "--verify"]
    assert main([*s, "--out", str(blocker / "d.npy")]) == 2
    assert "not a directory" in capsys.readouterr().err
    (tmp_path / "d.verdicts.json").mkdir()  # the verdicts file cannot be written: nothing is simulated
    assert main([*s, "--out", str(tmp_path / "d.npy")]) == 2
    assert "is a directory" in capsys.readouterr().err and not (tmp_path / "d.npy").exists()


def test_engibench_conditions_outside_its_bounds_are_refused_on_every_way_in(tmp_path, capsys):
    pytest.importorskip("engibench")
    import amorsyn.data as data
    from amorsyn.errors import ProblemError
    from amorsyn.problem.registry import make_problem

    problem = make_problem("engibench:beams2d")
    bad = np.array([[0.3, 2.0, 0.5, 0.0], [2.0, -1.0, 0.5, 0.0]])
    with pytest.raises(ProblemError, match=r"1 of 2 goals have conditions outside .*volfrac: 2.0"):
        problem.check_goals(bad)
    theta = np.full((2, *problem.design_shape), 0.3)
    with pytest.raises(ProblemError, match="outside engibench:beams2d's bounds"):
        data.simulate(problem, theta, goals=bad)
    np.save(tmp_path / "g.npy", bad)
    np.save(tmp_path / "t.npy", theta)
    argv = ["simulate", "engibench:beams2d", "--designs", str(tmp_path / "t.npy"), "--goals", str(tmp_path / "g.npy")]
    assert main([*argv, "--out", str(tmp_path / "u.npy")]) == 2
    assert "rmin: -1.0" in capsys.readouterr().err and not (tmp_path / "u.npy").exists()
    assert problem.condition_errors(np.array([[0.05, 2.0, 0.5, 1.0]])) == [""]  # EngiBench's warnings pass
    assert "not 0 or 1" in problem.condition_errors(np.array([[0.3, 2.0, 0.5, 0.5]]))[0]


def test_a_hand_edited_split_that_tests_on_training_rows_is_refused(ballistic_run, tmp_path, capsys):
    import shutil

    _, data, model = ballistic_run
    edited = tmp_path / "data"
    shutil.copytree(data, edited)
    manifest = json.loads((edited / "dataset.json").read_text())
    manifest["split"] = {"train": list(range(0, 200)), "val": list(range(200, 250)), "test": list(range(0, 50))}
    (edited / "dataset.json").write_text(json.dumps(manifest))
    code = main(
        [
            "evaluate",
            "ballistic",
            "--method",
            "nearest-lookup",
            "--data",
            str(edited),
            "--out",
            str(tmp_path / "r.json"),
        ]
    )
    assert code == 2 and "row 0 is in both train and test" in capsys.readouterr().err


def test_float64_goals_go_to_a_loaded_float32_model():
    from amorsyn.store.checkpoints import load_model
    from amorsyn.store.shipped import shipped_model

    model, problem, _ = load_model(shipped_model("soft-robot"))
    goals = torch.zeros((3, *problem.goal_shape), dtype=torch.float64) + 0.1
    assert model(goals).dtype == torch.float32


def test_progress_off_a_terminal_is_whole_lines(tmp_path):
    code = (
        "import time\nfrom amorsyn import progress as p\np.MIN_INTERVAL = 0.01\n"
        "for _ in p.progress(range(100), desc='work', unit='step'): time.sleep(0.002)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    lines = run.stderr.splitlines()
    assert "\r" not in run.stderr and 9 <= len(lines) <= 11, run.stderr
    assert lines[-1].startswith("work: 100/100 step (100 %)")
    quick = subprocess.run([sys.executable, "-c", code.replace("0.01", "60")], capture_output=True, text=True)
    assert quick.stderr == ""  # a job shorter than the interval writes nothing
    quiet = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "TQDM_DISABLE": "1"}
    )
    assert quiet.stderr == ""


@pytest.mark.parametrize("command", ["synthesize", "simulate", "evaluate"])
def test_quiet_silences_every_command_that_reports(ballistic_run, tmp_path, capsys, command):
    _, data, model = ballistic_run
    np.save(tmp_path / "g.npy", np.array([[3.0], [5.0]]))
    np.save(tmp_path / "t.npy", np.array([[0.3], [0.5]]))
    argv = {
        "synthesize": ["--model", str(model), "--goals", str(tmp_path / "g.npy"), "--verify", "--budget-sims", "3"],
        "simulate": ["--designs", str(tmp_path / "t.npy")],
        "evaluate": ["--method", "nearest-neighbour", "--data", str(data)],
    }[command]
    out = tmp_path / ("r.json" if command == "evaluate" else "o.npy")
    main([command, "ballistic", *argv, "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert captured.err == ""
    if command == "synthesize":
        assert len(captured.out.strip().splitlines()) == 1  # the final line only, no ladder table

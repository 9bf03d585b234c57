"""Bringing an existing dataset (``amorsyn import`` / ``import_arrays``), and the split a dataset or
a trained run records being the one later commands use."""

import json

import numpy as np
import pytest

import amorsyn
import amorsyn.data as data
from amorsyn.cli.main import main
from amorsyn.data.splits import apply_split
from amorsyn.errors import ProblemError
from amorsyn.problems.ballistic import Ballistic
from api_toys import NoisyGoalBallistic


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _arrays(n=300, seed=0):
    problem = Ballistic()
    theta = problem.sample(n, np.random.default_rng(seed))
    return theta, problem.simulate(theta)


def test_imported_goals_are_the_generated_ones_and_the_directory_loads_like_a_generated_one(tmp_path):
    problem = NoisyGoalBallistic()
    data.generate(problem, 250, tmp_path / "gen", progress=False)
    generated = data.load(tmp_path / "gen")
    summary = amorsyn.import_arrays(problem, generated.theta, generated.u, tmp_path / "imp")
    imported = data.load(tmp_path / "imp")
    for a, b in [
        (generated.theta, imported.theta),
        (generated.u, imported.u),
        (generated.g, imported.g),
        (generated.index, imported.index),
    ]:
        np.testing.assert_array_equal(a, b)
    gen_manifest, imp_manifest = (data.read_manifest(tmp_path / d) for d in ("gen", "imp"))
    assert set(gen_manifest) <= set(imp_manifest)
    assert imp_manifest["source"] == "imported" and gen_manifest["source"] == "generated"
    assert imp_manifest["split"] is None and summary["n"] == 250
    # deterministic: the same arrays give the same directory contents
    amorsyn.import_arrays(problem, generated.theta, generated.u, tmp_path / "again")
    np.testing.assert_array_equal(data.load(tmp_path / "again").g, imported.g)
    assert not list(tmp_path.glob(".*"))  # no temporary directory left behind


def test_given_goals_are_stored_and_generate_refuses_an_imported_directory(tmp_path):
    theta, u = _arrays(40)
    goals = u + 0.5
    data.import_arrays(Ballistic(), theta, u, tmp_path / "d", goals=goals)
    np.testing.assert_array_equal(data.load(tmp_path / "d").g, goals)
    with pytest.raises(data.DataError, match="different dataset"):
        data.generate(Ballistic(), 40, tmp_path / "d", progress=False)


def test_split_file_and_shuffled_counts_are_recorded_and_applied(tmp_path):
    theta, u = _arrays(100)
    split = {"train": list(range(10, 80)), "val": [0, 1, 2, 3, 4], "test": list(range(90, 100))}
    (tmp_path / "s.json").write_text(json.dumps(split))
    data.import_arrays(Ballistic(), theta, u, tmp_path / "f", split_file=tmp_path / "s.json")
    recorded = data.read_manifest(tmp_path / "f")["split"]
    assert {k: recorded[k] for k in ("train", "val", "test")} == split
    train, val, test = apply_split(data.load(tmp_path / "f"), recorded)
    np.testing.assert_array_equal(train.theta, theta[10:80])
    np.testing.assert_array_equal(test.theta, theta[90:])

    data.import_arrays(Ballistic(), theta, u, tmp_path / "s", split=(60, 20, 20), shuffle_seed=3)
    shuffled = data.read_manifest(tmp_path / "s")["split"]
    rows = np.random.default_rng(3).permutation(100)
    assert shuffled["train"] == rows[:60].tolist() and shuffled["test"] == rows[80:].tolist()
    data.import_arrays(Ballistic(), theta, u, tmp_path / "p", split=(60, 20, 20))
    assert data.read_manifest(tmp_path / "p")["split"]["sizes"] == [60, 20, 20]


@pytest.mark.parametrize(
    "case, message",
    [
        ("nan", r"u\.npy: realizations contain NaN or infinite values in 1 rows \(first: row 7\)"),
        ("outside", r"d\.npy: 1 of 50 designs lie outside the design space of ballistic \(first: row 3\)"),
        ("shape", r"d\.npy: designs must have shape \(n, 1\)"),
        ("dtype", r"d\.npy: designs must be numeric"),
        ("rows", r"50 designs but 49 realizations"),
        ("overlap", r"s\.json: .*row 5 is in both train and val"),
        ("range", r"s\.json: .*row 50 is out of range \(50 rows\)"),
        ("keys", r"s\.json: .*train, val and test"),
        ("counts", r"asks for 60 rows, the data have 50"),
        ("exists", r"already exists"),
    ],
)
def test_bad_imports_give_one_line_errors(tmp_path, capsys, case, message):
    theta, u = _arrays(50)
    split = {"train": list(range(0, 30)), "val": list(range(30, 40)), "test": list(range(40, 50))}
    extra = []
    if case == "nan":
        u[7] = np.inf
    elif case == "outside":
        theta[3] = 2.0
    elif case == "shape":
        theta = np.zeros((50, 2))
    elif case == "dtype":
        theta = theta > 0.5
    elif case == "rows":
        u = u[:49]
    elif case == "overlap":
        split["val"].append(5)
    elif case == "range":
        split["test"].append(50)
    elif case == "keys":
        split = {"train": split["train"], "validation": split["val"], "test": split["test"]}
    elif case == "counts":
        extra = ["--split", "40,10,10"]
    elif case == "exists":
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "x").write_text("")
    np.save(tmp_path / "d.npy", theta)
    np.save(tmp_path / "u.npy", u)
    (tmp_path / "s.json").write_text(json.dumps(split))
    if case in ("overlap", "range", "keys"):
        extra = ["--split-file", tmp_path / "s.json"]
    code, out, err = run(
        capsys,
        "import",
        "ballistic",
        "--designs",
        tmp_path / "d.npy",
        "--realizations",
        tmp_path / "u.npy",
        "--out",
        tmp_path / "out",
        *extra,
    )
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert __import__("re").search(message, err), err
    assert case == "exists" or not (tmp_path / "out").exists()


def test_import_refuses_arrays_outside_the_bounds_from_python(tmp_path):
    theta, u = _arrays(10)
    theta[4] = -1.0
    with pytest.raises(ProblemError, match=r"designs: 1 of 10 designs lie outside .* \(first: row 4\)"):
        data.import_arrays(Ballistic(), theta, u, tmp_path / "d")


def test_train_and_evaluate_use_the_imported_split(tmp_path, capsys):
    theta, u = _arrays(400)
    np.save(tmp_path / "d.npy", theta)
    np.save(tmp_path / "u.npy", u)
    code, out, err = run(
        capsys,
        "import",
        "ballistic",
        "--designs",
        tmp_path / "d.npy",
        "--realizations",
        tmp_path / "u.npy",
        "--out",
        tmp_path / "data",
        "--split",
        "200,50,150",
        "--shuffle-seed",
        "1",
    )
    assert code == 0, err
    assert "400 samples" in out and "split 200/50/150 shuffled with seed 1" in out
    recorded = data.read_manifest(tmp_path / "data")["split"]
    code, _, err = run(
        capsys,
        "train",
        "ballistic",
        "--method",
        "direct-learning",
        "--data",
        tmp_path / "data",
        "--out",
        tmp_path / "dl",
        "--epochs",
        "2",
        "--quiet",
    )
    assert code == 0, err
    used = json.loads((tmp_path / "dl" / "run.json").read_text())["split"]
    assert used["from"] == "dataset" and used["test"] == recorded["test"]
    code, out, err = run(
        capsys,
        "evaluate",
        "ballistic",
        "--method",
        "nearest-lookup",
        "--data",
        tmp_path / "data",
        "--out",
        tmp_path / "nn.json",
    )
    assert code == 0, err
    assert json.loads((tmp_path / "nn.json").read_text())["n_goals"] == 150
    assert "split 200/50/150 recorded with the dataset" in err


def test_a_model_is_evaluated_on_the_test_rows_of_the_split_it_was_trained_with(tmp_path, capsys):
    assert main(["generate", "ballistic", "--n", "400", "--out", str(tmp_path / "data"), "--quiet"]) == 0
    code, _, err = run(
        capsys,
        "train",
        "ballistic",
        "--method",
        "direct-learning",
        "--data",
        tmp_path / "data",
        "--out",
        tmp_path / "dl",
        "--epochs",
        "2",
        "--split",
        "200,50,150",
        "--quiet",
    )
    assert code == 0, err
    assert json.loads((tmp_path / "dl" / "run.json").read_text())["split"] == {
        "from": "--split",
        "sizes": [200, 50, 150],
    }
    base = [
        "evaluate",
        "ballistic",
        "--method",
        "direct-learning",
        "--model",
        tmp_path / "dl",
        "--data",
        tmp_path / "data",
    ]
    code, out, err = run(capsys, *base, "--out", tmp_path / "by-model.json")
    assert code == 0, err
    assert "split 200/50/150 recorded with the model" in err
    assert json.loads(out)["n_goals"] == 150  # stdout stays the JSON summary
    code, _, err = run(capsys, *base, "--out", tmp_path / "explicit.json", "--split", "200,50,150")
    assert code == 0, err
    code, out, err = run(capsys, *base, "--out", tmp_path / "default.json", "--split", "360,20,20")
    assert code == 0, err
    by_model, explicit, default = (
        json.loads((tmp_path / f"{n}.json").read_text()) for n in ("by-model", "explicit", "default")
    )
    assert by_model["n_goals"] == 150 and default["n_goals"] == 20
    assert by_model["metrics"] == explicit["metrics"]
    assert by_model["split"]["from"] == "model" and explicit["split"]["from"] == "--split"

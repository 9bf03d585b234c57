"""The committed Beams2D held-out file and the shipped ``engibench-beams2d`` model: the file holds
what its page says, its conditions are the recorded draw, EngiBench's own ``simulate`` gives the
compliances the report lists, and the shipped model, run through the CLI, makes the file's
zero-simulation designs."""

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("engibench.problems.beams2d.v1")

from amorsyn.adapters.engibench.problem import Beams2D  # noqa: E402
from amorsyn.cli.main import main  # noqa: E402
from amorsyn.store.shipped import resolve_model  # noqa: E402

RESULTS = Path(__file__).resolve().parents[2] / "results" / "engibench-beams2d"


@pytest.fixture(scope="module")
def heldout():
    with np.load(RESULTS / "heldout.npz") as z:
        return {key: z[key] for key in z.files}


def test_the_file_holds_float32_designs_engibench_takes(heldout):
    n = len(heldout["conditions"])
    assert heldout["conditions"].shape == (n, 4) and n == 200
    for key in ("optimizer", "amortized", "surrogate_route"):
        assert heldout[key].shape == (n, 50, 100) and heldout[key].dtype == np.float32, key
        assert heldout[key].min() >= 0 and heldout[key].max() <= 1, key
    assert set(np.unique(heldout["conditions"][:, 3])) <= {0.0, 1.0}  # overhang_constraint as 0/1


def test_the_conditions_are_the_recorded_draw(heldout):
    draw = json.loads((RESULTS / "heldout.json").read_text())
    again = Beams2D().sample_conditions(draw["n"], np.random.default_rng(draw["seed"]))
    np.testing.assert_array_equal(heldout["conditions"], again.astype(np.float32))


def test_engibench_simulate_gives_the_reported_compliances(heldout):
    from engibench.problems.beams2d.v1 import Beams2D as Engine

    per_condition = json.loads((RESULTS / "results.json").read_text())["per_condition"]
    engine, names = Engine(seed=0), Beams2D().condition_names
    for i in (0, 57, 199):
        config = {k: float(v) for k, v in zip(names, heldout["conditions"][i].astype(np.float64), strict=True)}
        config["overhang_constraint"] = bool(config["overhang_constraint"])
        for key in ("optimizer", "amortized", "surrogate_route"):
            engine.reset(seed=0)
            c = float(engine.simulate(heldout[key][i].astype(np.float64), config=config)[0])
            expected = per_condition[key][i]
            # the surrogate route's beams can be near mechanisms (compliances up to 8e5 here): a
            # near-singular stiffness factorizes up to 1e-5 apart under another BLAS kernel; a
            # wrong design or condition is orders of magnitude off
            rel = 1e-3 if key == "surrogate_route" else 1e-9
            assert (expected is None and c <= 0) or c == pytest.approx(expected, rel=rel), (key, i)


def test_the_shipped_model_makes_the_files_amortized_designs(heldout, tmp_path):
    assert resolve_model("engibench-beams2d", "engibench:beams2d").stat().st_size <= 5 * 10**6
    goals = tmp_path / "G.npy"
    np.save(goals, heldout["conditions"][:6].astype(np.float64))
    out = tmp_path / "D.npy"
    code = main(
        ["synthesize", "engibench:beams2d", "--model", "engibench-beams2d", "--goals", str(goals), "--out", str(out)]
    )
    assert code in (0, None)
    designs = np.load(out)
    assert designs.shape == (6, 50, 100)
    np.testing.assert_allclose(designs, heldout["amortized"][:6], atol=1e-5)
    volfrac = heldout["conditions"][:6, 0]
    assert np.all(np.abs(designs.reshape(6, -1).mean(1) - volfrac) < 1e-4)  # the volume, exactly


def test_goals_outside_the_draw_get_a_warning_and_their_designs(tmp_path, capsys):
    goals, out = tmp_path / "G.npy", tmp_path / "D.npy"
    np.save(
        goals, np.array([[0.3, 2.0, 0.5, 1.0], [0.9, 2.0, 0.5, 0.0]])
    )  # overhang 1 is fine; volfrac 0.9 is not drawn
    code = main(
        ["synthesize", "engibench:beams2d", "--model", "engibench-beams2d", "--goals", str(goals), "--out", str(out)]
    )
    assert code in (0, None) and np.load(out).shape == (2, 50, 100)
    err = capsys.readouterr().err
    assert "warning: 1 of 2 goals lie outside the conditions engibench:beams2d draws (first: row 1: volfrac 0.9" in err

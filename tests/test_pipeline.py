"""The reproduce pipeline's bookkeeping across a weight grid."""

import json

import numpy as np
import pytest

from amorsyn.pipeline import Reproduction


def _part(out, reg, method):
    return json.loads((out / "parts" / "seed-0" / f"reg-{reg:g}" / f"{method}.json").read_text())


def test_optimization_that_ignores_the_weight_runs_once_for_the_grid(tmp_path):
    out = tmp_path / "grid"
    repro = Reproduction("toy_problems:FixedObjectiveBallistic", "grid", out, progress=False, log=lambda m: None)
    # run the last weight first: the shared designs still come from the grid's first weight
    repro.run(reg_weights=[0.03], aggregate=False)
    for method in ("direct-optimization", "direct-optimization-batched"):
        first, last = _part(out, 0.01, method), _part(out, 0.03, method)
        assert "designs_from_reg_weight" not in first and last["designs_from_reg_weight"] == 0.01
        theta = [np.load(out / "parts" / "seed-0" / f"reg-{r}" / f"{method}.theta.npy") for r in ("0.01", "0.03")]
        np.testing.assert_array_equal(theta[0], theta[1])
        assert last["metrics"] == first["metrics"] and last["seconds_per_design"] == first["seconds_per_design"]
        assert last["true_cost"] > first["true_cost"]  # judged by each weight's own cost
    # only the shared parts were made at the first weight, no network
    assert not (out / "parts" / "seed-0" / "reg-0.01" / "encoder.json").exists()
    assert not (out / "parts" / "seed-0" / "reg-0.02").exists()


def test_optimization_whose_objective_has_the_weight_runs_at_every_weight(tmp_path, monkeypatch):
    from amorsyn.problems.ballistic import Ballistic
    from toy_problems import FixedObjectiveBallistic

    monkeypatch.setitem(Ballistic.presets, "grid", FixedObjectiveBallistic.presets["grid"])
    out = tmp_path / "plain"
    Reproduction("ballistic", "grid", out, progress=False, log=lambda m: None).run(reg_weights=[0.03], aggregate=False)
    assert "designs_from_reg_weight" not in _part(out, 0.03, "direct-optimization")
    assert not (out / "parts" / "seed-0" / "reg-0.01").exists()


def test_shared_designs_missing_from_a_fresh_clone_are_remade(tmp_path):
    # git keeps a part's JSON but not its design array: a later weight's part must remake them, not fail
    out = tmp_path / "grid"
    repro = Reproduction("toy_problems:FixedObjectiveBallistic", "grid", out, progress=False, log=lambda m: None)
    repro.run(reg_weights=[0.02], aggregate=False)
    parts = out / "parts" / "seed-0"
    made = np.load(parts / "reg-0.01" / "direct-optimization.theta.npy")
    (parts / "reg-0.01" / "direct-optimization.theta.npy").unlink()
    Reproduction("toy_problems:FixedObjectiveBallistic", "grid", out, progress=False, log=lambda m: None).run(
        reg_weights=[0.03], aggregate=False
    )
    np.testing.assert_array_equal(np.load(parts / "reg-0.01" / "direct-optimization.theta.npy"), made)
    np.testing.assert_array_equal(np.load(parts / "reg-0.03" / "direct-optimization.theta.npy"), made)
    assert _part(out, 0.03, "direct-optimization")["metrics"] == _part(out, 0.01, "direct-optimization")["metrics"]
    # the rounding BFGS amplifies depends on the libraries: every part says which it ran on
    assert set(_part(out, 0.03, "direct-optimization")["versions"]) == {"python", "numpy", "scipy", "torch"}


def test_a_directory_made_before_a_config_gained_a_field_stays_valid(tmp_path):
    # parts made before TrainConfig (nested in the preset) gained a field with a default are still
    # the same settings; a changed value is not
    import pytest

    out = tmp_path / "grid"
    repro = Reproduction("toy_problems:FixedObjectiveBallistic", "grid", out, progress=False, log=lambda m: None)
    repro.check_preset()
    path = out / "preset.json"
    record = json.loads(path.read_text())
    for config in ("surrogate", "encoder"):
        del record[config]["flush_denormal"]
    del record["n_true_optimize"]
    path.write_text(json.dumps(record))
    repro.check_preset()
    record["encoder"]["lr"] *= 2
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"other settings \(encoder differ\)"):
        repro.check_preset()


def test_seeds_and_weights_outside_the_preset_are_refused_in_one_line(tmp_path, capsys):
    from amorsyn.cli.main import main

    code = main(
        ["reproduce", "ballistic", "--preset", "quick", "--out", str(tmp_path / "r"), "--seeds", "1", "--quiet"]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "seed 1 is not one of preset 'quick'" in err
    code = main(
        ["reproduce", "ballistic", "--preset", "quick", "--out", str(tmp_path / "r"), "--reg-weights", "0.5", "--quiet"]
    )
    err = capsys.readouterr().err
    assert code == 2 and "weight 0.5 is not one of preset 'quick'" in err
    assert not (tmp_path / "r").exists()  # refused before anything ran


PREDATES: dict[str, str] = {}
"""Committed reports made before their preset changed, and the setting that changed: they stay as
records of what was run, and check_preset refuses to add parts of the new preset to them."""


def test_every_committed_reproduce_directory_still_matches_its_preset(tmp_path):
    """Each results/*/preset.json loads as its preset and is accepted by check_preset (or, for a
    report that predates a change of its preset, is refused naming exactly that change)."""
    import shutil
    from pathlib import Path

    from amorsyn.config import preset_from_record
    from amorsyn.problem.registry import problem_class

    records = sorted((Path(__file__).parents[1] / "results").glob("*/preset.json"))
    assert records
    for path in records:
        record = json.loads(path.read_text())
        copy = tmp_path / path.parent.name
        copy.mkdir()
        shutil.copy(path, copy / "preset.json")
        repro = Reproduction(record["problem"], record["preset"], copy, progress=False)
        changed = PREDATES.get(path.parent.name)
        if changed is None:
            assert preset_from_record(record) == problem_class(record["problem"]).presets[record["preset"]], path
            repro.check_preset()  # raises if not
        else:
            with pytest.raises(ValueError, match=rf"other settings \({changed} differ\)"):
                repro.check_preset()


def test_a_reproduce_model_is_evaluated_on_its_presets_split(tmp_path, capsys):
    """The CLI's evaluate takes the split a pipeline-trained model records (the preset's), not 90/5/5."""
    from amorsyn.cli.main import main
    from amorsyn.store.rundir import RunDir

    out = tmp_path / "grid"
    Reproduction("toy_problems:FixedObjectiveBallistic", "grid", out, progress=False, log=lambda m: None).run(
        reg_weights=[0.01], aggregate=False
    )
    runs = RunDir(out)
    encoder = runs.model(0, "encoder", 0.01)
    assert json.loads((encoder / "run.json").read_text())["split"] == {"sizes": [200, 50, 50]}
    capsys.readouterr()
    assert (
        main(
            [
                "evaluate",
                "toy_problems:FixedObjectiveBallistic",
                "--method",
                "encoder",
                "--model",
                str(encoder),
                "--data",
                str(runs.data),
                "--out",
                str(tmp_path / "e.json"),
            ]
        )
        == 0
    )
    summary = json.loads((tmp_path / "e.json").read_text())
    assert summary["split"]["sizes"] == [200, 50, 50] and summary["n_goals"] == 50
    # the same test goals as the part the pipeline judged
    assert summary["metrics"] == runs.read_part(0, 0.01, "encoder")["metrics"]

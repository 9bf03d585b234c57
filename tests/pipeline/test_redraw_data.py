"""Presets whose seeds also redraw the data (``redraw_data``), and the records of every part."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from amorsyn.config import TrainConfig, load_presets, preset_from_record, preset_record
from amorsyn.pipeline import Reproduction
from amorsyn.problems.ballistic import Ballistic


def _preset(**changes):
    return dataclasses.replace(
        Ballistic.presets["quick"],
        n_samples=300,
        split=(200, 50, 50),
        seeds=(0, 1),
        n_optimize=3,
        surrogate=TrainConfig(epochs=2, batch_size=32),
        encoder=TrainConfig(epochs=1, batch_size=32),
        direct=TrainConfig(epochs=1, batch_size=32),
        **changes,
    )


def test_each_seed_trains_and_is_judged_on_its_own_data(tmp_path, monkeypatch):
    monkeypatch.setitem(Ballistic.presets, "shared", _preset())
    monkeypatch.setitem(Ballistic.presets, "redrawn", _preset(redraw_data=True))
    shared = Reproduction("ballistic", "shared", tmp_path / "s", progress=False, log=lambda m: None)
    redrawn = Reproduction("ballistic", "redrawn", tmp_path / "r", progress=False, log=lambda m: None)
    shared.run()
    results = redrawn.run()
    assert results["data_seeds"] == [0, 1] and "redraw the dataset" in results["error_bars"]
    assert sorted(p.name for p in (tmp_path / "r").glob("data*")) == ["data", "data-seed-1"]
    assert not (tmp_path / "s" / "data-seed-1").exists()
    # seed 0 keeps the shared dataset, so its parts are those of the preset without redraws
    for seed in (0, 1):
        same = np.array_equal(
            shared.runs.part_array(seed, shared.default_reg, "encoder"),
            redrawn.runs.part_array(seed, redrawn.default_reg, "encoder"),
        )
        assert same == (seed == 0), seed
    assert np.array_equal(shared.splits(0)[2].g, redrawn.splits(0)[2].g)
    assert not np.array_equal(redrawn.splits(0)[2].g, redrawn.splits(1)[2].g)
    # every part records where it was made
    part = json.loads(redrawn.runs.part(1, redrawn.default_reg, "encoder").read_text())
    assert part["environment"]["versions"] == part["versions"]
    run = json.loads((redrawn.runs.model(1, "surrogate") / "run.json").read_text())
    assert run["history"]["environment"]["cpu"]
    text = (tmp_path / "r" / "results.md").read_text()
    assert "data seeds 0, 1" in text and "Made in (seeds 0, 1" in text


def test_presets_without_redraws_keep_their_records():
    # a record leaves the field out at its default: committed preset.json files stay as written
    quick = Ballistic.presets["quick"]
    assert "redraw_data" not in preset_record(quick, problem="ballistic", preset="quick")
    assert quick.data_seeds() == (0,) and "one dataset" in quick.error_bars()
    redrawn = dataclasses.replace(quick, seeds=(0, 1, 2), redraw_data=True)
    record = preset_record(redrawn, problem="ballistic", preset="x")
    assert record["redraw_data"] is True and preset_from_record(record) == redrawn
    assert redrawn.data_seeds() == (0, 1, 2)


def test_redraws_and_ensembles_do_not_combine(tmp_path):
    with pytest.raises(ValueError, match="ensembles share one"):
        dataclasses.replace(Ballistic.presets["quick"], redraw_data=True, ensembles=True)
    (tmp_path / "p.toml").write_text("[x]\nn_samples = 10\nsplit = [8, 1, 1]\nredraw_data = true\nensembles = true\n")
    with pytest.raises(ValueError, match="preset 'x'.*ensembles share one"):
        load_presets(tmp_path / "p.toml")

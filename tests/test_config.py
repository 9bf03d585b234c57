"""Configuration as data: presets from TOML, records of any schema version, the device outside the recipe."""

import json

import pytest

from amorsyn.config import (
    Preset,
    RefinementConfig,
    TrainConfig,
    load_presets,
    migrate_record,
    preset_from_record,
    preset_record,
    without_runtime,
)


def test_a_toml_preset_builds_the_same_dataclasses_as_python(tmp_path):
    path = tmp_path / "presets.toml"
    path.write_text("""
[small]
n_samples = 100
split = [80, 10, 10]
seeds = [0, 1]
optimize = { gtol = 1e-5 }
refine_corrections = [2, 10]
surrogate = { epochs = 3, batch_size = 8, fused_adam = true }
ablations.linear = { reg_weight = 0.05, epochs = 2, architecture = { kind = "linear" } }

[small.refinement]
rounds = 2
encoder = { epochs = 1 }

[bigger]
base = "small"
n_samples = 1000
""")
    presets = load_presets(path)
    small = Preset(
        n_samples=100,
        split=(80, 10, 10),
        seeds=(0, 1),
        optimize={"gtol": 1e-5, "maxiter": None},
        refine_corrections=(2, 10),
        surrogate=TrainConfig(epochs=3, batch_size=8, fused_adam=True),
        ablations={"linear": (0.05, TrainConfig(epochs=2, architecture={"kind": "linear"}))},
        refinement=RefinementConfig(rounds=2, encoder=TrainConfig(epochs=1)),
    )
    assert presets["small"] == small
    assert presets["bigger"] == Preset(**{**small.__dict__, "n_samples": 1000})


@pytest.mark.parametrize(
    "text, message",
    [
        ("[p]\nn_samples = 1\nsplit = [1, 0, 0]\nepochs = 3\n", "unknown settings epochs"),
        ("[p]\nn_samples = 1\nsplit = [1, 0, 0]\nsurrogate = { epoch = 3 }\n", "unknown settings epoch"),
        ('[p]\nbase = "q"\n', "not defined before it"),
        ("[p\n", "cannot read presets"),
    ],
)
def test_a_bad_preset_file_is_one_line_naming_the_preset(tmp_path, text, message):
    path = tmp_path / "presets.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as e:
        load_presets(path)
    assert "\n" not in str(e.value)


def test_a_record_round_trips_and_an_old_record_migrates():
    preset = Preset(n_samples=10, split=(8, 1, 1), refinement=RefinementConfig(rounds=1))
    record = json.loads(json.dumps(preset_record(preset, problem="p", preset="q", overrides={})))
    assert preset_from_record(record) == preset
    # a record written before `schema`, `device` and `nearest_neighbour_lookup` existed
    old = {k: v for k, v in record.items() if k not in ("schema", "nearest_neighbour_lookup")}
    for key in ("surrogate", "encoder", "direct"):
        old[key] = {k: v for k, v in old[key].items() if k != "device"}
    assert migrate_record(old, preset) == record
    assert preset_from_record(old) == preset


def test_the_device_is_not_part_of_a_fits_recipe():
    cpu, gpu = TrainConfig(epochs=3), TrainConfig(epochs=3, device="cuda")
    assert "device" not in cpu.to_dict() and gpu.to_dict()["device"] == "cuda"
    assert cpu.recipe() == gpu.recipe()
    a = preset_record(Preset(n_samples=1, split=(1, 0, 0), encoder=cpu))
    b = preset_record(Preset(n_samples=1, split=(1, 0, 0), encoder=gpu))
    assert a != b and without_runtime(a) == without_runtime(b)


def test_the_shipped_presets_load():
    from amorsyn.problem.registry import problem_class

    for name in ("ballistic", "soft-robot", "extruder-path"):
        presets = problem_class(name).presets
        assert "quick" in presets and all(isinstance(p, Preset) for p in presets.values())

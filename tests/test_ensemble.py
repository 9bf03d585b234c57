"""Fits trained side by side as one ensemble: each as it would be alone, whoever shares it."""

import numpy as np
import pytest
import torch

import amorsyn.data as datamod
from amorsyn.fit.ensemble import Member, fit_ensemble
from amorsyn.fit.train import TrainConfig, fit_direct, fit_encoder, fit_surrogate, parameters_snapshot
from amorsyn.problem.registry import make_problem

CONFIG = TrainConfig(epochs=2, batch_size=8, lr=1e-3, lr_decay=0.98, fused_adam=True)


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    d = tmp_path_factory.mktemp("ensemble") / "data"
    datamod.generate(make_problem("soft-robot"), 96, d, seed=0, progress=False)
    return datamod.load(d).split((64, 16, 16))


@pytest.fixture(scope="module")
def surrogates(splits):
    train, val, _ = splits
    return [
        fit_surrogate(make_problem("soft-robot"), train, val, CONFIG.replace(seed=s), progress=False).model
        for s in (0, 1)
    ]


def members(role, surrogates, pairs):
    return [
        Member(
            make_problem("soft-robot", reg_weight=reg),
            CONFIG.replace(seed=seed),
            surrogates[seed] if role == "encoder" else None,
        )
        for seed, reg in pairs
    ]


def same(a, b, atol):
    sa, sb = parameters_snapshot(a), parameters_snapshot(b)
    assert sa.keys() == sb.keys()
    for k in sa:
        np.testing.assert_allclose(sa[k], sb[k], rtol=0, atol=atol, err_msg=k)


@pytest.mark.parametrize("role", ["surrogate", "encoder", "direct-learning"])
def test_a_member_does_not_depend_on_who_shares_its_ensemble(splits, surrogates, role):
    train, val, _ = splits
    alone = fit_ensemble(role, members(role, surrogates, [(0, 0.03)]), train, val, progress=False)[0]
    shared = fit_ensemble(role, members(role, surrogates, [(1, 0.09), (0, 0.03)]), train, val, progress=False)
    same(alone.model, shared[1].model, atol=1e-6)
    assert alone.history["val"] == pytest.approx(shared[1].history["val"], rel=1e-5)
    # and the other member really is another fit (other seed and weight)
    assert shared[0].history["train"] != pytest.approx(shared[1].history["train"], rel=1e-3)


@pytest.mark.parametrize("role", ["surrogate", "encoder", "direct-learning"])
def test_a_member_follows_the_lone_fit_recipe(splits, surrogates, role):
    """Same initialization, batch order, goal draws, cost and Adam: only the kernels' rounding differs."""
    train, val, _ = splits
    problem = make_problem("soft-robot", reg_weight=0.07)
    config = CONFIG.replace(seed=1)
    if role == "surrogate":
        lone = fit_surrogate(problem, train, val, config, progress=False)
    elif role == "encoder":
        lone = fit_encoder(problem, surrogates[1], train, val, config, progress=False)
    else:
        lone = fit_direct(problem, train, val, config, progress=False)
    member = fit_ensemble(
        role, [Member(problem, config, surrogates[1] if role == "encoder" else None)], train, val, progress=False
    )[0]
    assert member.history["train"] == pytest.approx(lone.history["train"], rel=1e-4)
    assert member.history["val"] == pytest.approx(lone.history["val"], rel=1e-4)
    assert member.best_epoch == lone.best_epoch
    same(member.model, lone.model, atol=1e-4)
    assert type(member.model) is type(lone.model) and not member.model.training


def test_a_killed_ensemble_continues_where_it_stopped(splits, surrogates, tmp_path, monkeypatch):
    train, val, _ = splits
    team = members("direct-learning", surrogates, [(0, 0.05), (1, 0.03)])
    whole = fit_ensemble("direct-learning", team, train, val, progress=False)
    state = tmp_path / "state.pt"

    import amorsyn.fit.train as loop  # the training loop every fit runs writes the resume file

    saves = []
    real_save = loop.atomic_torch_save

    def save_then_die(path, obj):
        real_save(path, obj)
        saves.append(obj["epoch"])
        if obj["epoch"] == 0:
            raise KeyboardInterrupt

    monkeypatch.setattr(loop, "atomic_torch_save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        fit_ensemble("direct-learning", team, train, val, progress=False, checkpoint=state)
    resumed = fit_ensemble("direct-learning", team, train, val, progress=False, checkpoint=state)
    assert saves == [0, 1]  # the second run started at epoch 1
    for a, b in zip(whole, resumed, strict=True):
        same(a.model, b.model, atol=0)
        assert a.history == b.history


def test_members_must_share_the_schedule_and_the_problem(splits, surrogates):
    train, val, _ = splits
    p = make_problem("soft-robot")
    with pytest.raises(ValueError, match="share batch_size"):
        fit_ensemble("surrogate", [Member(p, CONFIG), Member(p, CONFIG.replace(batch_size=16))], train, val)
    with pytest.raises(ValueError, match="reg_weight only"):
        fit_ensemble(
            "surrogate", [Member(p, CONFIG), Member(make_problem("soft-robot", barrier_weight=5.0), CONFIG)], train, val
        )
    with pytest.raises(ValueError, match="needs its surrogate"):
        fit_ensemble("encoder", [Member(p, CONFIG)], train, val)


def test_a_preset_with_ensembles_trains_each_method_once_and_evaluates_every_part(tmp_path, monkeypatch):
    import json

    from amorsyn.pipeline import Preset, Reproduction
    from amorsyn.problems.soft_robot.problem import SoftRobot

    short = TrainConfig(epochs=2, batch_size=16, lr=1e-3, lr_decay=0.98, fused_adam=True)
    preset = Preset(
        n_samples=96,
        split=(64, 16, 16),
        seeds=(0, 1),
        reg_weights=(0.03, 0.05),
        surrogate=short,
        encoder=short,
        direct=short,
        n_optimize=2,
        ablations={"encoder-linear": (0.05, short.replace(architecture={"kind": "linear"}))},
        ensembles=True,
    )
    monkeypatch.setitem(SoftRobot.presets, "ensemble-test", preset)
    repro = Reproduction("soft-robot", "ensemble-test", tmp_path, progress=False, log=lambda m: None)
    repro.check_preset()
    repro.generate()
    assert repro.ensemble_groups([0, 1]) == [
        ("direct-learning", [(0, 0.03), (0, 0.05), (1, 0.03), (1, 0.05)]),
        ("encoder", [(0, 0.03), (0, 0.05), (1, 0.03), (1, 0.05)]),
        ("encoder-linear", [(0, 0.05), (1, 0.05)]),
    ]
    # an ensemble in training shows in the status of each of its members
    name = "encoder-s0r0.03-s0r0.05-s1r0.03-s1r0.05"
    ensembles = tmp_path / "runs" / "ensembles"
    ensembles.mkdir(parents=True)
    (ensembles / f"{name}.json").write_text(
        json.dumps({"method": "encoder", "epochs": 2, "members": ["runs/seed-1/reg-0.05/encoder"]})
    )
    torch.save({"epoch": 0}, ensembles / f"{name}.pt")
    row = next(r for r in repro.status() if (r["seed"], r["reg_weight"], r["method"]) == (1, 0.05, "encoder"))
    assert row == {"seed": 1, "reg_weight": 0.05, "method": "encoder", "state": "training", "epoch": 0, "epochs": 2}
    for f in ensembles.iterdir():
        f.unlink()
    # the parts that need no trained network can run beside the ensembles
    from amorsyn.pipeline.jobs import EvaluatePart

    table = repro.method_table()
    for seed, reg, method in repro.part_keys([0]):
        if not table[method].needs_network:
            repro.run_job(EvaluatePart(seed, reg, method))
    done = {(r["reg_weight"], r["method"]) for r in repro.status() if r["seed"] == 0 and r["state"] == "done"}
    assert done == {(w, m) for w in (0.03, 0.05) for m in ("direct-optimization", "nearest-neighbour")}
    assert not (tmp_path / "runs/seed-0/reg-0.05/encoder").exists()

    repro.run(aggregate=False)
    assert repro.ensemble_groups([0, 1]) == []
    assert all(r["state"] == "done" for r in repro.status() if r["method"] != "surrogate")
    record = json.loads((tmp_path / "runs/seed-1/reg-0.05/encoder/run.json").read_text())
    assert record["history"]["ensemble"] == name and record["train_config"]["seed"] == 1
    assert record["problem_config"]["reg_weight"] == 0.05
    assert list(ensembles.iterdir()) == []  # resume files removed once the members are saved
    # a member is the model its ensemble fitted: retrain that member alone and compare
    train, val, _ = repro.splits()
    surrogate = repro.surrogate(1)
    alone = fit_ensemble(
        "encoder", [Member(repro.encoder_problem(0.05), short.replace(seed=1), surrogate)], train, val, progress=False
    )[0]
    from amorsyn.store.checkpoints import load_model

    same(alone.model, load_model(tmp_path / "runs/seed-1/reg-0.05/encoder", repro.problem(0.05))[0], atol=1e-6)


def test_a_finished_ensemble_is_evaluated_before_the_jobs_queued_behind_it(tmp_path, monkeypatch):
    from amorsyn.pipeline import Reproduction
    from amorsyn.pipeline.jobs import EvaluatePart, TrainEnsemble

    repro = Reproduction("soft-robot", "quick", tmp_path, progress=False, log=lambda m: None)
    ran = []
    monkeypatch.setattr(repro, "run_job", ran.append)
    repro.run_jobs(
        [
            TrainEnsemble("encoder", ((0, 0.03), (1, 0.03))),
            EvaluatePart(0, 0.03, "nearest-neighbour"),
            TrainEnsemble("direct-learning", ((0, 0.03),)),
        ]
    )
    assert ran == [
        TrainEnsemble("encoder", ((0, 0.03), (1, 0.03))),
        EvaluatePart(0, 0.03, "encoder"),
        EvaluatePart(1, 0.03, "encoder"),
        EvaluatePart(0, 0.03, "nearest-neighbour"),
        TrainEnsemble("direct-learning", ((0, 0.03),)),
        EvaluatePart(0, 0.03, "direct-learning"),
    ]


def test_fused_adam_is_recorded_only_when_on():
    # records made before the setting existed (checkpoints, preset.json, resume files) stay valid
    assert "fused_adam" not in TrainConfig().to_dict()
    on = TrainConfig(fused_adam=True)
    assert on.to_dict()["fused_adam"] is True and TrainConfig(**on.to_dict()) == on


def test_flushing_subnormals_is_recorded_and_scoped():
    from amorsyn.fit.train import denormals_flushed

    assert "flush_denormal" not in TrainConfig().to_dict()
    assert TrainConfig(flush_denormal=True).to_dict()["flush_denormal"] is True
    tiny = torch.tensor([1e-39], dtype=torch.float32)  # subnormal in float32
    with denormals_flushed(True):
        assert float(tiny * 1.0) == 0.0
    assert float(tiny * 1.0) > 0.0  # restored afterwards
    with denormals_flushed(False):
        assert float(tiny * 1.0) > 0.0


def test_worker_processes_give_the_same_models_and_parts(tmp_path):
    """`--workers 2` runs surrogates, ensembles and network-free parts in parallel processes."""
    import json

    from amorsyn.pipeline import Reproduction
    from amorsyn.store.checkpoints import read_checkpoint

    outs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        Reproduction(
            "toy_problems:EnsembleBallistic", "ensembles", out, workers=workers, progress=False, log=lambda m: None
        ).run(aggregate=False)
        outs[workers] = out
    for rel in ("runs/seed-1/surrogate", "runs/seed-1/reg-0/encoder", "runs/seed-0/reg-0/direct-learning"):
        assert read_checkpoint(outs[1] / rel)[0]["sha256"] == read_checkpoint(outs[2] / rel)[0]["sha256"], rel
    for part in ("encoder", "direct-optimization", "nearest-neighbour", "direct-optimization-batched"):
        a, b = (json.loads((o / f"parts/seed-1/reg-0/{part}.json").read_text()) for o in (outs[1], outs[2]))
        assert a["metrics"] == b["metrics"], part

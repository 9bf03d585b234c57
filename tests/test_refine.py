"""Surrogate refinement rounds, in the core and through a reproduce preset."""

import dataclasses
import json

import numpy as np
import pytest

import amorsyn.data as datamod
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
from amorsyn.judge.refine import RefinementConfig, refine_with_true_simulations
from amorsyn.pipeline import Preset, Reproduction
from amorsyn.problem.registry import make_problem
from amorsyn.problems.ballistic import Ballistic

SHORT = TrainConfig(epochs=8, batch_size=32, lr=3e-3, lr_decay=0.95)


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    d = tmp_path_factory.mktemp("refine") / "data"
    datamod.generate(make_problem("ballistic"), 800, d, seed=0, progress=False)
    return datamod.load(d).split((600, 100, 100))


def test_a_round_fits_the_surrogate_where_the_encoder_designs(splits):
    train, val, _ = splits
    problem = make_problem("ballistic")
    surrogate = fit_surrogate(problem, train, val, SHORT, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, SHORT, progress=False).model
    config = RefinementConfig(rounds=2, samples=300, repeat=3, surrogate=SHORT, encoder=SHORT)
    new_surrogate, new_encoder, reports = refine_with_true_simulations(
        problem, surrogate, encoder, train, val, config, seed=0, progress=False
    )
    assert [r.round for r in reports] == [1, 2]
    assert all(r.simulations == 300 and r.failed_simulations == 0 for r in reports)
    # every round's fine-tuned surrogate predicts the encoder's own (re-simulated) designs better
    for r in reports:
        assert r.surrogate_mse_at_new_designs_after < r.surrogate_mse_at_new_designs_before
    assert new_surrogate is not surrogate and new_encoder is not encoder  # inputs untouched


def test_a_pool_keeps_the_goals_where_the_encoder_does_worst(splits, monkeypatch):
    import amorsyn.judge.refine as refine
    from amorsyn.fit.optimize import clip_to_design_space
    from amorsyn.judge.evaluation import network_method, per_goal_cost

    train, val, _ = splits
    problem = make_problem("ballistic")
    quick = TrainConfig(epochs=2, batch_size=32, lr=3e-3)
    surrogate = fit_surrogate(problem, train, val, quick, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, quick, progress=False).model
    seen = []
    real_fit = refine.fit_surrogate
    monkeypatch.setattr(
        refine, "fit_surrogate", lambda problem, data, *a, **k: seen.append(data) or real_fit(problem, data, *a, **k)
    )
    config = RefinementConfig(rounds=1, samples=200, repeat=1, pool=600, surrogate=quick, encoder=quick)
    _, _, reports = refine_with_true_simulations(problem, surrogate, encoder, train, val, config, progress=False)
    assert reports[0].simulations == 600  # the whole pool is paid for
    # the encoder's true cost over the pool, as the round saw it: the rows added are its worst 200
    goals = refine.sample_training_goals(problem, train, 600, seed=0)
    theta = clip_to_design_space(problem, network_method(encoder)(goals))
    pool_cost = per_goal_cost(problem, theta, datamod.simulate(problem, theta), goals)
    added = seen[0].subset(np.arange(len(train), len(seen[0])))
    assert len(added) == 200 - int(0.1 * 200)
    added_cost = per_goal_cost(problem, added.theta, added.u, added.g)
    assert added_cost.min() >= np.sort(pool_cost)[-200] - 1e-12
    assert added_cost.mean() > 2 * pool_cost.mean()
    with pytest.raises(ValueError, match="pool"):
        refine_with_true_simulations(
            problem, surrogate, encoder, train, val, RefinementConfig(samples=200, pool=100), progress=False
        )


class _WithDeployment(Ballistic):
    """Ballistic with goals 'met in use' beyond any throw in the data, so they can be told apart."""

    deployment_families = ("far", "farther")

    def deployment_goals(self, n, rng, family="far"):
        return rng.uniform(1.5, 2.0, (n, 1)) * self.max_distance * (2.0 if family == "farther" else 1.0)


def test_deployment_goals_are_simulated_and_join_the_encoder_goals(splits, monkeypatch):
    import amorsyn.judge.refine as refine
    from amorsyn.errors import ProblemError

    train, val, _ = splits
    problem = _WithDeployment()
    quick = TrainConfig(epochs=1, batch_size=32, lr=3e-3)
    surrogate = fit_surrogate(problem, train, val, quick, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, quick, progress=False).model
    seen = []
    real_fit = refine.fit_encoder
    monkeypatch.setattr(
        refine,
        "fit_encoder",
        lambda problem, s, data, v, *a, **k: seen.append((data, v)) or real_fit(problem, s, data, v, *a, **k),
    )
    config = RefinementConfig(rounds=2, samples=100, deployment=50, repeat=1, surrogate=quick, encoder=quick)
    _, _, reports = refine_with_true_simulations(problem, surrogate, encoder, train, val, config, progress=False)
    assert [r.simulations for r in reports] == [150, 150]
    flagged = [int((d.g > 1.2 * problem.max_distance).sum()) for d, _ in seen]
    assert flagged == [45, 90]  # each round adds its 50 goals less the 10 % held out, and keeps them
    assert [len(v) for _, v in seen] == [len(val) + 5, len(val) + 10]
    with pytest.raises(ProblemError, match="deployment"):
        refine_with_true_simulations(make_problem("ballistic"), surrogate, encoder, train, val, config, progress=False)
    seen.clear()
    farther = dataclasses.replace(config, rounds=1, deployment_family="farther")
    refine_with_true_simulations(problem, surrogate, encoder, train, val, farther, progress=False)
    assert int((seen[0][0].g > 2.5 * problem.max_distance).sum()) == 45  # the family asked for
    with pytest.raises(ProblemError, match="no deployment family 'nearer' \\(it offers: far, farther\\)"):
        refine_with_true_simulations(
            problem,
            surrogate,
            encoder,
            train,
            val,
            dataclasses.replace(farther, deployment_family="nearer"),
            progress=False,
        )


def _preset(**settings) -> Preset:
    """A small ballistic preset with short schedules."""
    return Preset(n_samples=800, split=(600, 100, 100), surrogate=SHORT, encoder=SHORT, direct=SHORT, **settings)


def test_a_preset_with_refinement_adds_its_rows(splits, tmp_path, monkeypatch):
    preset = _preset(
        n_optimize=5,
        n_optimize_batched=20,
        batched_optimize=True,
        refine_steps=3,
        refine_corrections=(2, 3),
        refinement=RefinementConfig(rounds=1, samples=200, surrogate=SHORT, encoder=SHORT),
    )
    monkeypatch.setitem(Ballistic.presets, "refine-test", preset)
    results = Reproduction("ballistic", "refine-test", tmp_path, progress=False, log=lambda m: None).run()
    methods = results["methods"]
    for name in (
        "encoder-refined",
        "encoder-refined+bfgs3",
        "encoder-refined+corrected2x3",
        "direct-optimization-refined",
    ):
        assert np.isfinite(methods[name]["metrics"]["mean_abs_error"]), name
    # checked by the true simulator, the corrected designs are never worse than the encoder's
    assert (
        methods["encoder-refined+corrected2x3"]["metrics"]["mean_abs_error"]
        <= methods["encoder-refined"]["metrics"]["mean_abs_error"] + 1e-12
    )
    assert methods["direct-optimization"]["n_goals"] == 5
    assert methods["direct-optimization-batched"]["n_goals"] == 20
    assert methods["direct-optimization-refined"]["n_goals"] == 20
    rounds = json.loads((tmp_path / "runs/seed-0/reg-0/encoder-refined/run.json").read_text())["history"]["rounds"]
    assert len(rounds) == 1 and rounds[0]["simulations"] == 200
    # refined rows are judged by their own surrogate, so they get no amortization gap
    assert "amortization_gap" not in methods["encoder-refined"]


def test_a_preset_killed_between_rounds_resumes_after_the_last_one(splits, tmp_path, monkeypatch):
    import amorsyn.judge.refine as refine

    preset = _preset(n_optimize=2, refinement=RefinementConfig(rounds=2, samples=100, surrogate=SHORT, encoder=SHORT))
    monkeypatch.setitem(Ballistic.presets, "refine-kill", preset)
    rounds_dir = tmp_path / "runs/seed-0/reg-0/encoder-refined/rounds"
    real_fit, fits = refine.fit_surrogate, []

    def killed_in_round_2(*a, **k):
        fits.append(1)
        if len(fits) == 2:
            raise KeyboardInterrupt
        return real_fit(*a, **k)

    monkeypatch.setattr(refine, "fit_surrogate", killed_in_round_2)
    with pytest.raises(KeyboardInterrupt):
        Reproduction("ballistic", "refine-kill", tmp_path, progress=False, log=lambda m: None).run()
    assert sorted(p.name for p in rounds_dir.iterdir()) == ["round-001.pt"]
    said = []
    Reproduction("ballistic", "refine-kill", tmp_path, progress=False, log=said.append).run()
    assert len(fits) == 3  # round 1 was read back, not fitted again
    assert any("resuming after round 1" in line for line in said)
    rounds = json.loads((tmp_path / "runs/seed-0/reg-0/encoder-refined/run.json").read_text())["history"]["rounds"]
    assert [r["round"] for r in rounds] == [1, 2]
    assert not rounds_dir.exists()  # kept only while the rounds run


def test_an_interrupted_fit_resumes_to_the_same_model(splits, tmp_path, monkeypatch):
    """Training state is written after every epoch; a killed fit resumes where it stopped, bit for bit."""
    import torch

    import amorsyn.fit.train as train_module

    train, val, _ = splits
    problem = make_problem("ballistic")
    config = TrainConfig(epochs=4, batch_size=32, lr=3e-3, lr_decay=0.9, seed=3)
    surrogate = fit_surrogate(problem, train, val, SHORT, progress=False).model
    whole = fit_encoder(problem, surrogate, train, val, config, progress=False)

    real_save = train_module.atomic_torch_save

    def save_then_die(path, state):
        real_save(path, state)
        if state["epoch"] == 1:
            raise KeyboardInterrupt  # the session ends after epoch 2 of 4

    state_file = tmp_path / "training-state.pt"
    monkeypatch.setattr(train_module, "atomic_torch_save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        fit_encoder(problem, surrogate, train, val, config, progress=False, checkpoint=state_file)
    monkeypatch.setattr(train_module, "atomic_torch_save", real_save)
    resumed = fit_encoder(problem, surrogate, train, val, config, progress=False, checkpoint=state_file)
    assert resumed.history["val"][:2] == whole.history["val"][:2] and len(resumed.history["val"]) == 4
    assert resumed.history == whole.history and resumed.best_epoch == whole.best_epoch
    for name, value in whole.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[name]), name
    # a state file of another fit is not used
    other = fit_encoder(problem, surrogate, train, val, config.replace(seed=4), progress=False, checkpoint=state_file)
    assert other.history != whole.history


def _ballistic_distance(theta):
    """The closed-form landing distance of the default ballistic problem, in torch."""
    import torch

    return 10.0**2 * torch.sin(2 * theta) / 9.81


def test_corrections_remove_a_constant_surrogate_bias_exactly():
    # a surrogate that is the true simulator shifted by 0.5 m: BFGS through it lands 0.5 m short,
    # one correction (shift by the misfit at the current design) makes it exact
    from amorsyn.judge.refine import corrected_designs, refined_method

    problem = make_problem("ballistic")
    goals = np.array([[3.0], [6.0], [9.0]])
    start = np.full((3, 1), 0.3)
    biased = lambda theta: _ballistic_distance(theta) + 0.5  # noqa: E731
    plain = refined_method(problem, lambda g: start, biased, 50)(goals)
    assert np.allclose(problem.simulate(plain), goals - 0.5, atol=1e-4)
    corrected = corrected_designs(problem, biased, goals, start, steps=50, corrections=1)
    assert np.allclose(problem.simulate(corrected), goals, atol=1e-6)


def test_corrections_never_accept_a_design_the_true_simulator_rejects(splits):
    # an untrained surrogate misleads BFGS; the corrections keep each goal's start unless the
    # true simulator confirms the new design is better
    import torch

    from amorsyn.judge.refine import corrected_designs

    train, _, test = splits
    problem = make_problem("ballistic")
    torch.manual_seed(0)
    untrained = problem.make_surrogate(train)
    goals = test.g[:20]
    start = np.full((20, 1), 0.3)
    out = corrected_designs(problem, untrained, goals, start, steps=5, corrections=3)
    before = np.abs(problem.simulate(start) - goals)[:, 0]
    after = np.abs(problem.simulate(out) - goals)[:, 0]
    assert np.all(after <= before + 1e-12)
    assert np.all((after < before) | np.all(out == start, axis=1))  # changed only when better
    assert 0 < np.any(out != start, axis=1).sum() < len(goals)  # both branches are exercised


def test_a_rejected_correction_is_retried_with_half_the_step():
    # a surrogate with 0.4x the true slope: corrected at the current design it is exact there, but
    # BFGS through it overshoots 2.5x, which the true simulator rejects; half that step lands
    # within 0.25x of the start's error, so two rounds must cut the error by more than half
    from amorsyn.judge.refine import corrected_designs

    problem = make_problem("ballistic")
    goals = np.array([[5.0], [4.5]])
    start = np.full((2, 1), 0.3)
    flat = lambda theta: 0.4 * _ballistic_distance(theta)  # noqa: E731
    before = np.abs(problem.simulate(start) - goals)[:, 0]
    one = corrected_designs(problem, flat, goals, start, steps=50, corrections=1)
    assert np.array_equal(one, start)  # the full step overshoots: rejected
    two = corrected_designs(problem, flat, goals, start, steps=50, corrections=2)
    after = np.abs(problem.simulate(two) - goals)[:, 0]
    assert np.all(after < 0.5 * before)


def test_a_correction_that_gains_only_through_the_regularizer_is_rejected():
    # designs that land exactly on their goals, under a strong pull of the regularizer towards
    # theta = 0: steps lower the objective by shooting short, which must not count as a correction
    from amorsyn.judge.refine import corrected_designs
    from toy_problems import FixedObjectiveBallistic

    problem = FixedObjectiveBallistic(reg_weight=5.0)
    start = np.array([[0.3], [0.5]])
    goals = problem.simulate(start)
    out = corrected_designs(problem, _ballistic_distance, goals, start, steps=20, corrections=3)
    np.testing.assert_array_equal(out, start)
    # the same steps from a design that misses its goal are taken
    short = np.array([[0.25], [0.45]])
    out = corrected_designs(problem, _ballistic_distance, goals, short, steps=20, corrections=3)
    assert np.all(np.abs(problem.simulate(out) - goals) < np.abs(problem.simulate(short) - goals))


def test_tuning_through_the_true_gradients_lowers_the_true_cost(splits):
    import amorsyn.data as datamod2
    from amorsyn.errors import ProblemError
    from amorsyn.fit.optimize import clip_to_design_space
    from amorsyn.judge.evaluation import network_method, per_goal_cost
    from amorsyn.judge.refine import TrueRealization, tune_through_true_gradients

    train, val, test = splits
    problem = make_problem("ballistic")
    quick = TrainConfig(epochs=2, batch_size=32, lr=3e-3)
    surrogate = fit_surrogate(problem, train, val, quick, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, quick, progress=False).model
    tuned = tune_through_true_gradients(problem, encoder, train, val, SHORT, progress=False).model

    def true_cost(model):
        theta = clip_to_design_space(problem, network_method(model)(test.g))
        return per_goal_cost(problem, theta, datamod2.simulate(problem, theta), test.g).mean()

    assert true_cost(tuned) < 0.5 * true_cost(encoder)
    with pytest.raises(ProblemError, match="declares no true gradients"):
        TrueRealization(make_problem("ballistic", simulator="drag"))

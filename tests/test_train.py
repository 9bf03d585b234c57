"""The one training loop: resume, best states, the ensemble's costs and the training device."""

import math

import numpy as np
import pytest
import torch

import amorsyn.data as datamod
from amorsyn.fit.ensemble import Member, StackedModules, fit_ensemble
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate, parameters_snapshot, train_loop
from amorsyn.problems.ballistic import Ballistic

CONFIG = TrainConfig(epochs=4, batch_size=16, lr=1e-2, lr_decay=0.9)


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    d = tmp_path_factory.mktemp("train") / "data"
    datamod.generate(Ballistic(), 120, d, seed=0, progress=False)
    return datamod.load(d).split((80, 20, 20))


@pytest.fixture(scope="module")
def surrogate(splits):
    train, val, _ = splits
    return fit_surrogate(Ballistic(), train, val, CONFIG, progress=False).model


def identical(a, b):
    sa, sb = parameters_snapshot(a.model), parameters_snapshot(b.model)
    assert sa.keys() == sb.keys()
    assert all(np.array_equal(sa[k], sb[k]) for k in sa)
    assert a.history == b.history and a.best_epoch == b.best_epoch


class Interrupted(Exception):
    pass


class Stoppable(Ballistic):
    """Ballistic whose training-goal draws (one per training batch, one for the validation goals)
    raise at the ``stop_at``-th."""

    stop_at = None
    calls = 0

    def training_goals(self, theta, u, g, generator, *, supervised):
        Stoppable.calls += 1
        if Stoppable.calls == Stoppable.stop_at:
            raise Interrupted
        return g


def interrupt(fit, at):
    Stoppable.calls, Stoppable.stop_at = 0, at
    with pytest.raises(Interrupted):
        fit()
    Stoppable.stop_at = None


def test_a_fit_interrupted_mid_epoch_resumes_to_the_uninterrupted_bits(splits, surrogate, tmp_path):
    train, val, _ = splits
    problem = Stoppable()
    whole = fit_encoder(problem, surrogate, train, val, CONFIG, progress=False)
    state = tmp_path / "state.pt"
    # 1 draw for the validation goals, then 5 batches per epoch: stop in the third epoch
    interrupt(lambda: fit_encoder(problem, surrogate, train, val, CONFIG, progress=False, checkpoint=state), 13)
    assert torch.load(state, weights_only=True)["epoch"] == 1
    Stoppable.calls = 0
    resumed = fit_encoder(problem, surrogate, train, val, CONFIG, progress=False, checkpoint=state)
    assert Stoppable.calls == 1 + 2 * 5  # only the last two epochs were trained again
    identical(whole, resumed)
    # the device is not part of the fit: a resume file written on one device continues on another
    other = tmp_path / "other.pt"
    interrupt(lambda: fit_encoder(problem, surrogate, train, val, CONFIG, progress=False, checkpoint=other), 13)
    Stoppable.calls = 0
    identical(
        whole,
        fit_encoder(problem, surrogate, train, val, CONFIG.replace(device="cpu:0"), progress=False, checkpoint=other),
    )
    assert Stoppable.calls == 1 + 2 * 5


def test_a_resume_file_of_another_fit_is_ignored(splits, surrogate, tmp_path):
    train, val, _ = splits
    state = tmp_path / "state.pt"
    fit_encoder(Ballistic(), surrogate, train, val, CONFIG.replace(epochs=2), progress=False, checkpoint=state)
    longer = fit_encoder(Ballistic(), surrogate, train, val, CONFIG, progress=False, checkpoint=state)
    identical(fit_encoder(Ballistic(), surrogate, train, val, CONFIG, progress=False), longer)


def seeded_linear(seed):
    torch.manual_seed(seed)
    return torch.nn.Linear(1, 1)


def linear_fit(val_figures, seeds=None):
    """train_loop fitting y = 2x with scripted validation figures (one row per epoch): the model,
    the loop's result and, per epoch, each member's state when it was validated."""
    x = torch.linspace(-1, 1, 32)[:, None]
    nets = [seeded_linear(s) for s in seeds or [0]]
    model = nets[0] if seeds is None else StackedModules(nets)
    states, figures = [], iter(val_figures)

    def loss(rows, generators):  # the members' mean losses (M,)
        pred = model(x[rows[0]])[None] if seeds is None else model(x[rows])
        return (pred - 2 * x[rows]).pow(2).flatten(1).mean(1)

    def val_loss():
        members = [model.state_dict()] if seeds is None else [model.member_state(i) for i in range(len(seeds))]
        states.append([{k: v.clone() for k, v in m.items()} for m in members])
        return torch.tensor(next(figures))

    config = TrainConfig(epochs=len(val_figures), batch_size=8, lr=0.05)
    result = train_loop(model, loss, val_loss, len(x), config, desc="linear", seeds=seeds, progress=False)
    return model, result, states


def test_the_best_epoch_is_kept_and_nan_is_never_best():
    model, result, states = linear_fit([3.0, 1.0, math.nan, 2.0, math.nan])
    assert result.best_epochs == [1]
    assert result.histories[0]["val"][:2] == [3.0, 1.0] and math.isnan(result.histories[0]["val"][2])
    assert all(torch.equal(v, states[1][0][k]) for k, v in model.state_dict().items())
    assert not model.training and len(result.histories[0]["train"]) == 5


def test_each_stacked_member_keeps_its_own_best_epoch_and_state():
    nan = math.nan
    initial = seeded_linear(2).state_dict()
    model, result, states = linear_fit([[nan, 5.0, nan], [1.0, nan, nan], [2.0, 4.0, nan]], seeds=[0, 1, 2])
    assert result.best_epochs == [1, 2, -1]  # a member never validated finite keeps its initial state
    for i, epoch in enumerate(result.best_epochs[:2]):
        assert all(torch.equal(v, states[epoch][i][k]) for k, v in model.member_state(i).items())
    assert all(torch.equal(v, initial[k]) for k, v in model.member_state(2).items())
    assert result.histories[1]["val"][0::2] == [5.0, 4.0] and math.isnan(result.histories[1]["val"][1])


def test_a_diverged_fit_stops_and_keeps_its_best_state():
    x = torch.linspace(-1, 1, 32)[:, None]
    model = seeded_linear(0)
    initial = {k: v.clone() for k, v in model.state_dict().items()}

    def loss(rows, generators):  # finite, then inf: Adam turns the weights into NaN
        return (model(x[rows[0]]) * math.inf).pow(2).mean()[None]

    config = TrainConfig(epochs=50, batch_size=8, lr=0.05)
    result = train_loop(model, loss, lambda: torch.tensor(math.nan), len(x), config, desc="d", progress=False)
    assert len(result.histories[0]["train"]) == 1 and result.best_epochs == [-1]
    assert all(torch.equal(v, initial[k]) for k, v in model.state_dict().items())


class Counted(Ballistic):
    """Ballistic with a regularizer, counting the rows each cost part is evaluated on."""

    def __init__(self, reg_weight=None, **options):
        super().__init__(reg_weight, **options)
        self.rows = {"goal_cost": [], "regularizer": []}

    def goal_cost(self, theta, u, g):
        self.rows["goal_cost"].append(len(theta))
        return super().goal_cost(theta, u, g)

    def regularizer(self, theta):
        self.rows["regularizer"].append(len(theta))
        return theta.pow(2).sum(1)


def test_each_ensemble_member_is_trained_on_its_own_problems_cost(splits, surrogate):
    train, val, _ = splits
    config = CONFIG.replace(epochs=2)
    plain, weighted = Counted(0.0), Counted(0.5)
    fits = fit_ensemble(
        "encoder",
        [Member(plain, config, surrogate), Member(weighted, config.replace(seed=1), surrogate)],
        train,
        val,
        progress=False,
    )
    for p in (plain, weighted):  # its own rows only: 5 batches of <= 16 and the 20 validation goals per epoch
        assert sorted(set(p.rows["goal_cost"])) == [16, 20] and len(p.rows["goal_cost"]) == 2 * (5 + 1)
    assert plain.rows["regularizer"] == []  # problem.cost: a weight of 0 adds no regularizer
    assert weighted.rows["regularizer"] == weighted.rows["goal_cost"]
    # and the weighted member is the fit its problem's cost makes
    lone = fit_ensemble(
        "encoder", [Member(Counted(0.5), config.replace(seed=1), surrogate)], train, val, progress=False
    )[0]
    assert lone.history["val"] == pytest.approx(fits[1].history["val"], rel=1e-5)


@pytest.mark.parametrize("device", ["nonsense", "cuda:7", "meta"])
def test_a_device_torch_does_not_have_is_a_one_line_error_before_training(splits, surrogate, device):
    if device.startswith("cuda") and torch.cuda.device_count() > 7:
        pytest.skip("this machine has that device")
    train, val, _ = splits
    config = CONFIG.replace(device=device)
    problem = Stoppable()
    for fit in (
        lambda: fit_surrogate(problem, train, val, config, progress=False),
        lambda: fit_encoder(problem, surrogate, train, val, config, progress=False),
        lambda: fit_ensemble("direct-learning", [Member(problem, config)], train, val, progress=False),
    ):
        Stoppable.calls = 0
        with pytest.raises(ValueError, match=f"device '{device}'") as error:
            fit()
        assert "\n" not in str(error.value) and Stoppable.calls == 0


def test_the_train_command_takes_the_device(splits, tmp_path, capsys):
    from amorsyn.cli.main import main

    d = tmp_path / "data"
    datamod.generate(Ballistic(), 60, d, seed=0, progress=False)
    args = ["train", "ballistic", "--method", "surrogate", "--data", str(d), "--epochs", "1", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "bad"), "--device", "nonsense"]) == 2
    err = capsys.readouterr().err.strip()
    assert "'nonsense'" in err and "\n" not in err and not (tmp_path / "bad").exists()
    assert main([*args, "--out", str(tmp_path / "cpu"), "--device", "cpu"]) == 0


def test_the_cpu_named_explicitly_gives_the_default_bits(splits, surrogate):
    train, val, _ = splits
    default = fit_encoder(Ballistic(), surrogate, train, val, CONFIG, progress=False)
    for device in ("cpu", "cpu:0"):
        fit = fit_encoder(Ballistic(), surrogate, train, val, CONFIG.replace(device=device), progress=False)
        identical(default, fit)
        assert all(p.device.type == "cpu" for p in fit.model.parameters())
    assert TrainConfig(device="cpu").recipe() == TrainConfig(device="cuda").recipe() == TrainConfig().to_dict()


class Doubled(Ballistic):
    """Ballistic whose surrogate is fitted on twice the realization: every squared error is 4x."""

    def surrogate_space(self, u):
        return 2 * u


def test_the_surrogate_is_fitted_in_the_problems_surrogate_space(splits):
    train, val, _ = splits
    frozen_steps = CONFIG.replace(epochs=1, lr=0.0)  # no step moves the network: the same model is scored
    plain = fit_surrogate(Ballistic(), train, val, frozen_steps, progress=False)
    doubled = fit_surrogate(Doubled(), train, val, frozen_steps, progress=False)
    assert doubled.history["val"][0] == pytest.approx(4 * plain.history["val"][0], rel=1e-6)
    assert doubled.history["train"][0] == pytest.approx(4 * plain.history["train"][0], rel=1e-6)

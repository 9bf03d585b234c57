"""Goals that condition the simulator, end to end on a toy whose physics is known (u = F / k + p):
the contract, data generation, the surrogate (theta, c) -> u, the encoder through it, per-goal
optimization, corrections, verified synthesis and evaluation, all judged by the true simulator."""

import numpy as np
import pytest
import torch

import amorsyn.data as data
from amorsyn.errors import ProblemError
from amorsyn.fit.optimize import direct_optimize
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
from amorsyn.judge.evaluation import evaluate, network_method
from amorsyn.judge.refine import corrected_designs
from amorsyn.judge.verify import synthesize_verified
from amorsyn.problem.conditions import bound_to_goals, condition_args, goal_conditions, is_conditioned, realized
from amorsyn.problems.ballistic import Ballistic
from amorsyn.testing import ContractError, check_problem
from conditioned_toy import LoadedSpring, as_tensor, spring_goals

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def spring_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("spring")
    problem = LoadedSpring()
    data.generate(problem, 600, out, seed=3, progress=False)
    return data.load(out)


@pytest.fixture(scope="module")
def spring_models(spring_data):
    problem = LoadedSpring()
    train, val, _ = spring_data.split((480, 60, 60))
    surrogate = fit_surrogate(problem, train, val, TrainConfig(epochs=40, batch_size=32, lr=3e-3), progress=False)
    encoder = fit_encoder(
        problem, surrogate.model, train, val, TrainConfig(epochs=40, batch_size=32, lr=3e-3), progress=False
    )
    return surrogate.model, encoder.model


def test_the_contract_covers_conditions():
    check_problem(LoadedSpring())

    class Drifting(LoadedSpring):
        def sample_conditions(self, n, rng):
            return np.random.default_rng().uniform(0.5, 2.0, size=(n, 1))

    with pytest.raises(ContractError, match="sample_conditions is not deterministic"):
        check_problem(Drifting())

    class Forgetful(LoadedSpring):
        def goal(self, theta, u, rng, conditions=None):
            return np.concatenate([np.ones((len(u), 1)), u], axis=1)

    with pytest.raises(ContractError, match="must give back c"):
        check_problem(Forgetful())


def test_helpers_are_the_plain_calls_without_conditions():
    ballistic = Ballistic()
    assert not is_conditioned(ballistic) and is_conditioned(LoadedSpring())
    model = torch.nn.Linear(1, 1)
    theta, g = torch.randn(4, 1), torch.randn(4, 1)
    assert condition_args(ballistic, g) == ()
    assert bound_to_goals(ballistic, model, g) is model
    assert torch.equal(realized(ballistic, model, theta, g), model(theta))
    assert goal_conditions(ballistic, None) is None
    with pytest.raises(ProblemError, match="give the designs' goals"):
        data.simulate(LoadedSpring(), np.full((2, 2), 2.0))


def test_generated_data_record_the_conditions_simulated_under(spring_data):
    theta, u, g = spring_data.theta, spring_data.u, spring_data.g
    assert len(spring_data) == 600 and np.ptp(g[:, 0]) > 1.0  # loads vary over the data
    np.testing.assert_allclose(u[:, 0], g[:, 0] / theta[:, 0] + theta[:, 1], rtol=1e-12)
    np.testing.assert_allclose(g[:, 1], u[:, 0])
    again = data.simulate(LoadedSpring(), theta[:50], goals=g[:50], chunk=7)
    np.testing.assert_array_equal(again, u[:50])


def test_the_surrogate_learns_the_load_dependence(spring_models, spring_data):
    surrogate, _ = spring_models
    _, _, test = spring_data.split((480, 60, 60))
    with torch.no_grad():
        pred = realized(LoadedSpring(), surrogate.double(), as_tensor(test.theta), as_tensor(test.g)).numpy()
    surrogate.float()
    error = np.abs(pred - test.u)
    assert np.median(error) < 0.01 * np.ptp(test.u) and error.max() < 0.1 * np.ptp(test.u)
    # the same design under twice the load deflects further by F / k: the conditions are read
    design = np.array([[2.0, 0.3]])
    loads = np.array([[0.7, 0.0], [1.4, 0.0]])
    with torch.no_grad():
        two = realized(
            LoadedSpring(), surrogate, torch.tensor(design.repeat(2, 0)).float(), torch.tensor(loads).float()
        )
    assert float(two[1, 0] - two[0, 0]) == pytest.approx(0.35, abs=0.05)


def test_encoder_direct_optimization_corrections_and_verification(spring_models):
    problem = LoadedSpring()
    surrogate, encoder = spring_models
    goals = spring_goals(40)
    judged = evaluate(problem, network_method(encoder), goals, timing_repeats=1, surrogate=surrogate)
    assert judged.metrics["mean_abs_error"] < 0.05
    # judged by the true physics under each goal's own load
    np.testing.assert_allclose(judged.u[:, 0], goals[:, 0] / judged.theta[:, 0] + judged.theta[:, 1])
    optimized = direct_optimize(problem, surrogate, goals[:5], maxiter=50)
    true = problem.simulate(optimized.theta, goals[:5, :1])
    assert np.abs(true[:, 0] - goals[:5, 1]).max() < 0.05
    corrected = corrected_designs(problem, surrogate, goals[:5], optimized.theta, 20, 3)
    after = problem.simulate(corrected, goals[:5, :1])
    assert np.abs(after[:, 0] - goals[:5, 1]).max() <= np.abs(true[:, 0] - goals[:5, 1]).max() + 1e-12
    verified = synthesize_verified(problem, encoder, goals[:10], surrogate=surrogate, budget_sims=12)
    np.testing.assert_allclose(verified.u[:, 0], goals[:10, 0] / verified.theta[:, 0] + verified.theta[:, 1])
    assert verified.passed.mean() >= 0.8


def test_the_simulate_command_takes_the_goals_of_a_conditioned_problem(tmp_path, capsys):
    from amorsyn.cli.main import main

    theta = np.array([[2.0, 0.1], [4.0, 0.0]])
    goals = np.array([[1.0, 0.0], [2.0, 0.0]])  # loads 1 and 2; the targets play no part in simulate
    np.save(tmp_path / "d.npy", theta)
    np.save(tmp_path / "g.npy", goals)
    out = tmp_path / "u.npy"
    base = ["simulate", "conditioned_toy:LoadedSpring", "--designs", str(tmp_path / "d.npy"), "--out", str(out)]
    assert main([*base, "--goals", str(tmp_path / "g.npy")]) == 0
    np.testing.assert_allclose(np.load(out), [[1.0 / 2.0 + 0.1], [2.0 / 4.0]])
    capsys.readouterr()
    out.unlink()
    assert main(base) != 0 and not out.exists()  # no goals: no conditions to simulate under
    assert "give --goals" in capsys.readouterr().err
    np.save(tmp_path / "g3.npy", np.ones((3, 2)))
    assert main([*base, "--goals", str(tmp_path / "g3.npy")]) != 0
    assert "3 goals for 2 designs" in capsys.readouterr().err
    np.save(tmp_path / "b.npy", np.array([[0.7], [0.9]]))  # ballistic launch angles
    plain = ["simulate", "ballistic", "--designs", str(tmp_path / "b.npy"), "--out", str(out)]
    assert main([*plain, "--goals", str(tmp_path / "g.npy")]) != 0
    assert "takes no conditions" in capsys.readouterr().err

"""Verified synthesis and its ladder on the ball-throwing toy: verdicts by the success test,
escalation of the failing goals only, budgets, counted simulations, the command line."""

import json
import math

import numpy as np
import pytest
import torch
from torch import nn

from amorsyn.cli.main import main
from amorsyn.errors import ProblemError
from amorsyn.judge.evaluation import success_test
from amorsyn.judge.ladder import RungSettings
from amorsyn.judge.verify import synthesize_verified
from amorsyn.problems.ballistic import Ballistic
from amorsyn.testing import check_problem
from toy_problems import BandedBallistic, CountingBallistic, TrueGradientBallistic


class ClosedForm(nn.Module):
    """A surrogate of the drag-free landing distance, exact (``scale`` 1) or wrong by a factor."""

    def __init__(self, problem: Ballistic, scale: float = 1.0):
        super().__init__()
        self.scale = nn.Parameter(torch.tensor(scale * problem.speed**2 / problem.gravity), requires_grad=False)

    def forward(self, theta):
        return self.scale * torch.sin(2 * theta)


def low_angles(problem, error=0.0):
    """An encoder: the low analytic angle of each goal, off by a factor ``1 + error``."""
    return lambda g: problem.analytic_angles(g[:, 0])[0][:, None] * (1 + error)


GOALS = np.array([[3.0], [5.0], [7.0], [9.0]])


def test_designs_that_pass_are_verified_once_and_not_escalated():
    problem = CountingBallistic()
    result = synthesize_verified(problem, low_angles(problem), GOALS, surrogate=ClosedForm(problem))
    assert result.passed.all() and result.rung == ["encoder"] * 4
    assert (result.simulations == 1).all() and problem.simulated == 4
    # encoder, then refine, corrections, direct-optimization, true-optimization (the closed form's gradients)
    assert [r.rung for r in result.records][-1] == "true-optimization"
    assert [r.tried for r in result.records] == [4, 0, 0, 0, 0]
    assert result.tails["failure_rate"] == 0 and result.tails["max"] < 1e-9


def test_a_wrong_surrogate_cannot_pass_a_goal_but_its_corrections_can():
    # the surrogate overestimates distances by 2 %: BFGS through it lands 2 % short, outside the
    # 0.1 % test; the corrections shift it by its misfit at the design and pass every goal
    problem = CountingBallistic()
    result = synthesize_verified(
        problem, low_angles(problem, 0.05), GOALS, surrogate=ClosedForm(problem, 1.02), rungs=["refine", "corrections"]
    )
    records = {r.rung: r for r in result.records}
    assert records["encoder"].passed == 0 and records["refine"].tried == 4 and records["refine"].passed == 0
    assert records["corrections"].passed == 4 and result.rung == ["corrections"] * 4
    error = np.abs(problem.simulate(result.theta) - GOALS)[:, 0] / GOALS[:, 0]
    assert (error <= 1e-3).all()


def test_every_true_simulation_is_counted_and_within_the_budget():
    problem = CountingBallistic()
    result = synthesize_verified(
        problem,
        low_angles(problem, 0.05),
        GOALS,
        surrogate=ClosedForm(problem, 1.02),
        rungs=["refine", "corrections"],
        budget_sims=2,
    )
    assert (result.simulations <= 2).all()
    assert int(result.simulations.sum()) == problem.simulated == sum(r.simulations for r in result.records)
    failed = ~result.passed
    assert failed.any()  # the verification and the refinement spend both: no correction runs
    assert all(result.stopped[i] == "true-simulation budget" for i in np.flatnonzero(failed))


def test_a_goal_no_rung_can_pass_is_reported_failed_with_its_best_design():
    problem = Ballistic()
    unreachable = np.array([[1.2 * problem.max_distance], [5.0]])
    constant = lambda g: np.full((len(g), 1), 0.5)  # noqa: E731 - an encoder that ignores its goal
    result = synthesize_verified(problem, constant, unreachable, surrogate=ClosedForm(problem), budget_sims=12)
    assert not result.passed[0] and result.rung[0] == "failed" and result.passed[1]
    # the best any rung found: the longest throw, at 45 degrees
    assert result.theta[0, 0] == pytest.approx(math.pi / 4, abs=1e-2)
    assert result.simulations[0] <= 12 and result.stopped[0] in ("true-simulation budget", "every rung tried")
    rows = result.goal_rows()
    assert rows[0]["verdict"] == "failed" and rows[0]["simulations"] == result.simulations[0]
    assert "1/2 goals pass" in result.table()


def test_a_rung_that_lowers_the_cost_but_fails_the_success_test_does_not_pass_the_goal():
    # the low angle of 5 m lies in the band the success test refuses: refining lands on it (cost ~0)
    # and fails; multi-start direct-optimization finds the high angle, which passes
    problem = BandedBallistic()
    goal = np.array([[5.0]])
    low = problem.analytic_angles(goal[:, 0])[0][0]
    assert problem.band[0] < low < problem.band[1]
    encoder = low_angles(problem, 0.05)
    refined = synthesize_verified(problem, encoder, goal, surrogate=ClosedForm(problem), rungs=["refine"])
    assert not refined.passed[0] and refined.rung == ["failed"] and refined.stopped == ["every rung tried"]
    assert refined.true_cost[0] < 1e-6  # the cost fell to zero: not a pass
    escalated = synthesize_verified(
        problem,
        encoder,
        goal,
        surrogate=ClosedForm(problem),
        rungs=["refine", "direct-optimization"],
        settings=RungSettings(starts=6),
    )
    assert escalated.passed[0] and escalated.rung == ["direct-optimization"]
    assert escalated.theta[0, 0] == pytest.approx(math.pi / 2 - low, abs=1e-3)


def test_a_worse_proposal_never_replaces_a_better_verified_design():
    # the encoder misses by about 0.5 %; BFGS through a surrogate 3 % off lands about 3 % short
    problem = Ballistic()
    encoder = low_angles(problem, 0.005)
    result = synthesize_verified(problem, encoder, GOALS, surrogate=ClosedForm(problem, 1.03), rungs=["refine"])
    assert not result.passed.any()
    np.testing.assert_array_equal(result.theta, encoder(GOALS))


def test_true_optimization_passes_goals_without_a_surrogate_and_counts_each_evaluation():
    problem = TrueGradientBallistic()
    result = synthesize_verified(problem, low_angles(problem, 0.05), GOALS, budget_sims=15)
    assert [r.rung for r in result.records] == ["encoder", "true-optimization"]
    assert result.passed.all() and result.rung == ["true-optimization"] * 4
    assert int(result.simulations.sum()) == problem.simulated and (result.simulations <= 15).all()


def test_the_time_budget_stops_escalation():
    problem = Ballistic()
    result = synthesize_verified(
        problem, low_angles(problem, 0.05), GOALS, surrogate=ClosedForm(problem), budget_seconds=1e-12
    )
    assert not result.passed.any() and (result.simulations == 1).all()
    assert result.stopped == ["time budget"] * 4


def test_bad_ladders_are_refused_in_one_line():
    problem = Ballistic()
    encoder = low_angles(problem)
    with pytest.raises(ValueError, match="unknown rung 'polish'"):
        synthesize_verified(problem, encoder, GOALS, surrogate=ClosedForm(problem), rungs=["polish"])
    with pytest.raises(ValueError, match="needs a surrogate"):
        synthesize_verified(problem, encoder, GOALS, rungs=["refine"])
    with pytest.raises(ValueError, match="true gradients"):  # the drag simulator declares none
        dragged = Ballistic(simulator="drag")
        synthesize_verified(dragged, low_angles(dragged), GOALS, rungs=["true-optimization"])
    with pytest.raises(ValueError, match="at least 1"):
        synthesize_verified(problem, encoder, GOALS, budget_sims=0)


def test_the_default_success_test_needs_a_tolerance_on_the_goal_cost():
    class Untested(Ballistic):
        success_tolerance = None

        def succeeded(self, theta, u, g, *, tolerance=None):
            return super(Ballistic, self).succeeded(theta, u, g, tolerance=tolerance)

    problem = Untested()
    with pytest.raises(ProblemError, match="give a tolerance"):
        synthesize_verified(problem, low_angles(problem, 0.05), GOALS)
    # a goal cost (squared metres) of at most 1e-6: within 1 mm
    result = synthesize_verified(
        problem, low_angles(problem, 0.05), GOALS, surrogate=ClosedForm(problem), tolerance=1e-6
    )
    assert result.passed.all() and (np.abs(problem.simulate(result.theta) - GOALS) <= 1e-3).all()


def test_a_success_test_never_passes_a_failed_simulation_however_lenient():
    class Lenient(Ballistic):
        def succeeded(self, theta, u, g, *, tolerance=None):
            assert np.isfinite(u).all()  # it is only ever given simulated rows
            return np.ones(len(theta), dtype=bool)

    check_problem(Lenient())
    u = np.array([[1.0], [np.nan], [2.0]])
    passed = success_test(Lenient(), np.zeros((3, 1)), u, np.array([[1.0], [1.0], [2.0]]))
    assert passed is not None and passed.tolist() == [True, False, True]
    none = success_test(Lenient(), np.zeros((1, 1)), np.full((1, 1), np.nan), np.ones((1, 1)))
    assert none is not None and none.tolist() == [False]


@pytest.fixture(scope="module")
def ballistic_model(tmp_path_factory):
    """A small ballistic encoder and its surrogate, saved as a run directory."""
    from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
    from amorsyn.store.checkpoints import save_model
    from amorsyn.testing import sample_dataset

    problem = Ballistic()
    train, val = sample_dataset(problem, 600, seed=0).split((500, 100, 0))[:2]
    config = TrainConfig(epochs=8, batch_size=32, lr=3e-3)
    surrogate = fit_surrogate(problem, train, val, config, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, config, progress=False).model
    out = tmp_path_factory.mktemp("verify") / "enc"
    save_model(out, encoder, problem=problem, role="encoder", train_config=config.to_dict(), companion=surrogate)
    return out


def test_synthesize_verify_writes_designs_and_verdicts(ballistic_model, tmp_path, capsys):
    goals = np.array([[2.0], [4.0], [6.0], [8.0], [1.2 * Ballistic().max_distance]])
    np.save(tmp_path / "g.npy", goals)
    argv = ["synthesize", "ballistic", "--model", str(ballistic_model), "--goals", str(tmp_path / "g.npy")]
    # 12 true simulations per goal, shared by the rungs: the encoder's 1, then equal shares of the rest
    code = main([*argv, "--out", str(tmp_path / "t.npy"), "--verify", "--budget-sims", "12"])
    out = capsys.readouterr().out
    assert code == 3  # the unreachable goal fails
    verdicts = json.loads((tmp_path / "t.verdicts.json").read_text())
    assert verdicts["summary"]["goals"] == 5 and verdicts["summary"]["failed"] == 1
    assert [g["verdict"] for g in verdicts["goals"]] == ["passed"] * 4 + ["failed"]
    assert all(g["simulations"] <= 12 for g in verdicts["goals"])
    assert (tmp_path / "t.verdicts.csv").read_text().splitlines()[0].startswith("goal,verdict,rung")
    theta = np.load(tmp_path / "t.npy")
    assert theta.shape == (5, 1) and "4/5 goals pass" in out
    error = np.abs(Ballistic().simulate(theta[:4]) - goals[:4])[:, 0] / goals[:4, 0]
    assert (error <= 1e-3).all()
    # without --verify the command is what it was; the ladder's flags need --verify
    assert main([*argv, "--out", str(tmp_path / "plain.npy")]) == 0
    assert main([*argv, "--out", str(tmp_path / "plain.npy"), "--budget-sims", "3"]) == 2
    assert "applies with --verify only" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "x.npy"), "--verify", "--rungs", "refine,polish"]) == 2
    assert "unknown rung 'polish'" in capsys.readouterr().err

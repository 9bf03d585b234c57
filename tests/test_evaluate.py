"""Scoring counts failed simulations as failures; the two nearest-neighbour baselines."""

import json

import numpy as np
import pytest

from amorsyn import data
from amorsyn.cli import main
from amorsyn.evaluate import evaluate, nearest_neighbour_method, score
from amorsyn.problems.ballistic import Ballistic
from amorsyn.registry import make_problem
from api_toys import FailingBallistic


def _methods(problem):
    """A method that always lands (low angles) and one that picks the high angle, where the
    simulator fails, for every other goal."""

    def safe(g):
        return problem.analytic_angles(g[:, 0])[0][:, None]

    def half_failing(g):
        low, high = problem.analytic_angles(g[:, 0])
        return np.where(np.arange(len(g)) % 2 == 0, high, low)[:, None]

    return safe, half_failing


def test_a_method_that_fails_on_half_the_goals_does_not_score_like_one_that_never_fails():
    problem = FailingBallistic()
    goals = np.linspace(1.0, 5.0, 20)[:, None]  # high angles above 1.0 rad: simulations fail
    safe, half_failing = _methods(problem)
    good = evaluate(problem, safe, goals, timing_repeats=1).metrics
    bad = evaluate(problem, half_failing, goals, timing_repeats=1).metrics
    assert good["simulation_failures"] == 0 and good["failure_rate"] == 0
    assert bad["simulation_failures"] == 10 and bad["failure_rate"] == 0.5
    # every goal is scored: the problem sees the failed rows and counts them as misses
    assert good["n_goals"] == bad["n_goals"] == 20
    assert good["hits"] == 20 and bad["hits"] == 10
    # means of errors stay means over the goals that were simulated
    assert bad["mean_abs_error"] < 1e-9 and np.isfinite(bad["max_abs_error"])


def test_score_passes_every_row_to_metrics_with_failed_rows_as_nan():
    seen = {}

    class Spy(FailingBallistic):
        def metrics(self, theta, u, g):
            seen["u"] = u.copy()
            return super().metrics(theta, u, g)

    problem = Spy()
    theta = np.array([[0.3], [1.2], [0.5]])
    u = problem.simulate(theta)
    metrics = score(problem, theta, u, u.copy())
    assert seen["u"].shape == (3, 1) and np.isnan(seen["u"][1]).all()
    assert metrics["simulation_failures"] == 1 and metrics["failure_rate"] == pytest.approx(1 / 3)
    # keys of the problem come first, the core's two after them
    assert list(metrics)[-2:] == ["simulation_failures", "failure_rate"]


def _old_ballistic_metrics(problem, u, g):
    err = np.abs(u - g)[:, 0]
    return {
        "mean_abs_error": float(err.mean()),
        "max_abs_error": float(err.max()),
        "mean_abs_error_pct_of_range": float(100 * err.mean() / problem.max_distance),
    }


def test_ballistic_metrics_are_bitwise_unchanged_without_failures_and_skip_failed_rows():
    problem = Ballistic()
    rng = np.random.default_rng(0)
    theta = problem.sample(500, rng)
    u = problem.simulate(theta)
    g = u + rng.normal(0, 0.1, u.shape)
    assert problem.metrics(theta, u, g) == _old_ballistic_metrics(problem, u, g)
    failed = u.copy()
    failed[::7] = np.nan
    ok = np.isfinite(failed[:, 0])
    assert problem.metrics(theta, failed, g) == _old_ballistic_metrics(problem, u[ok], g[ok])
    all_failed = problem.metrics(theta, np.full_like(u, np.nan), g)
    assert set(all_failed) == set(_old_ballistic_metrics(problem, u, g))
    assert all(np.isnan(v) for v in all_failed.values())


def test_soft_robot_metrics_count_a_failed_row_as_no_success():
    problem = make_problem("soft-robot")
    from amorsyn.problems.soft_robot.mesh import make_mesh

    rest = make_mesh().vertices
    u = np.stack([rest, rest, rest])
    g = np.array([[0.0, 9.0, 30.0, 30.0]] * 3)  # an obstacle far away: every shape clears it
    theta = np.ones((3, 40))
    full = problem.metrics(theta, u, g)
    u[1] = np.nan
    some = problem.metrics(theta, u, g)
    assert full["successes"] == 3 and some["successes"] == 2 and some["n_goals"] == 3
    assert some["mean_distance_success"] == full["mean_distance_success"]
    assert some["mean_distance"] == full["mean_distance"]


def test_extruder_metrics_skip_failed_rows():
    problem = make_problem("extruder-path", n_points=16)
    theta = problem.sample(3, np.random.default_rng(0))
    u = problem.simulate(theta)
    g = problem.goal(theta, u, np.random.default_rng(0))
    failed = u.copy()
    failed[2] = np.nan
    some = problem.metrics(theta, failed, g)
    assert some == problem.metrics(theta[:2], u[:2], g[:2])


def test_nearest_lookup_is_the_stored_design_of_the_nearest_goal(tmp_path):
    problem = Ballistic()
    data.generate(problem, 200, tmp_path, progress=False)
    train = data.load(tmp_path)
    goals = np.array([[2.0], [7.5], [10.0]])
    lookup = nearest_neighbour_method(problem, train, rerank=False)(goals)
    nearest = np.abs(train.g[:, 0][None] - goals).argmin(1)
    np.testing.assert_array_equal(lookup, train.theta[nearest])
    # re-ranking by the cost on stored realizations never does worse on them
    reranked = nearest_neighbour_method(problem, train, k=16, rerank=True)(goals)

    def stored_error(theta):
        rows = [int(np.flatnonzero((train.theta == t).all(1))[0]) for t in theta]
        return np.abs(train.u[rows] - goals)[:, 0]

    assert (stored_error(reranked) <= stored_error(lookup) + 1e-12).all()


def test_nearest_lookup_through_the_cli(tmp_path, capsys):
    assert main(["generate", "ballistic", "--n", "300", "--out", str(tmp_path / "d"), "--quiet"]) == 0
    for method in ("nearest-lookup", "nearest-neighbour"):
        code = main(
            [
                "evaluate",
                "ballistic",
                "--method",
                method,
                "--data",
                str(tmp_path / "d"),
                "--out",
                str(tmp_path / f"{method}.json"),
            ]
        )
        assert code == 0, capsys.readouterr().err
        result = json.loads((tmp_path / f"{method}.json").read_text())
        assert result["method"] == method and result["metrics"]["failure_rate"] == 0

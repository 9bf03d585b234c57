"""Scoring counts failed simulations as failures; the two nearest-neighbour baselines; tails,
success tests and best-of-K."""

import json

import numpy as np
import pytest

import amorsyn.data as data
from amorsyn.cli.main import main
from amorsyn.fit.optimize import clip_to_design_space
from amorsyn.judge.evaluation import (
    best_of_k,
    evaluate,
    nearest_neighbour_method,
    score,
    success_test,
    tails,
    true_optimization_method,
)
from amorsyn.problem.registry import make_problem
from amorsyn.problems.ballistic import Ballistic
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
    # the core counts the failed goals; the problem's metrics are over the 10 simulated ones
    assert bad["simulation_failures"] == 10 and bad["failure_rate"] == 0.5
    assert good["n_goals"] == 20 and bad["n_goals"] == 10 and bad["hits"] == 10
    assert bad["mean_abs_error"] < 1e-9 and np.isfinite(bad["max_abs_error"])
    # and the success test, the core's verdict per goal, fails every failed goal
    theta = clip_to_design_space(problem, half_failing(goals))
    u = problem.simulate(theta)
    passed = success_test(problem, theta, u, goals, tolerance=1e-6)
    assert passed is not None and passed.sum() == 10 and not passed[~problem.simulated_rows(u)].any()


def test_score_passes_only_the_simulated_rows_to_metrics():
    seen = {}

    class Spy(FailingBallistic):
        def metrics(self, theta, u, g):
            seen["u"] = u.copy()
            return super().metrics(theta, u, g)

    problem = Spy()
    theta = np.array([[0.3], [1.2], [0.5]])
    u = problem.simulate(theta)
    metrics = score(problem, theta, u, u.copy())
    assert seen["u"].shape == (2, 1) and np.isfinite(seen["u"]).all()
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


def test_nearest_lookup_matches_goals_in_the_given_key_space(tmp_path):
    """A key folding the goal onto its distance from 6: a goal of 2 finds the stored goal nearest
    10 (as far from 6), not the one nearest 2."""
    problem = Ballistic()
    data.generate(problem, 200, tmp_path, progress=False)
    train = data.load(tmp_path)
    goals = np.array([[2.0]])

    def folded(g):
        return np.abs(g[:, :1] - 6.0)

    lookup = nearest_neighbour_method(problem, train, rerank=False, key=folded)(goals)
    nearest = int(np.abs(np.abs(train.g[:, 0] - 6.0) - 4.0).argmin())
    np.testing.assert_array_equal(lookup[0], train.theta[nearest])
    assert abs(float(train.g[nearest, 0]) - 10.0) < 0.1  # this draw's nearest in the folded space lies by 10
    plain = nearest_neighbour_method(problem, train, rerank=False)(goals)
    assert not np.array_equal(plain, lookup)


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


# ---- tails ---------------------------------------------------------------------------------------
def test_tails_give_the_quantiles_of_the_per_goal_error_and_the_failure_rate():
    problem = Ballistic()
    goals = np.linspace(1.0, 9.0, 100)[:, None]
    theta = problem.analytic_angles(goals[:, 0])[0][:, None]
    u = problem.simulate(theta)
    errors = np.linspace(0.0, 0.099, 100)  # goal i missed by i mm
    missed = u + errors[:, None]
    t = tails(problem, theta, missed, goals)
    assert t["p50"] == pytest.approx(np.percentile(errors, 50)) and t["max"] == pytest.approx(0.099)
    assert t["p90"] == pytest.approx(np.percentile(errors, 90)) and t["p99"] == pytest.approx(np.percentile(errors, 99))
    # the failure rate is the success test's: within 0.1 % of the distance
    assert t["failure_rate"] == pytest.approx(np.mean(errors > 1e-3 * goals[:, 0]))
    assert tails(problem, theta, missed, goals, tolerance=1.0)["failure_rate"] == 0
    # one goal carries the mean: the tails show it, the median moves by one rank (1 mm)
    one_bad = missed.copy()
    one_bad[0] += 5.0
    assert tails(problem, theta, one_bad, goals)["max"] == pytest.approx(5.0)
    assert tails(problem, theta, one_bad, goals)["p50"] == pytest.approx(t["p50"] + 0.001)
    # a failed simulation has no error and fails
    one_bad[1] = np.nan
    t = tails(problem, theta, one_bad, goals)
    assert t["goals_without_primary"] == 1 and t["failure_rate"] >= 0.01


def test_evaluate_reports_the_tails_beside_the_means():
    problem = Ballistic()
    goals = np.linspace(1.0, 9.0, 10)[:, None]
    result = evaluate(problem, lambda g: problem.analytic_angles(g[:, 0])[0][:, None], goals, timing_repeats=1)
    summary = result.summary()
    assert set(summary["tails"]) == {"p50", "p90", "p99", "max", "failure_rate", "goals_without_primary"}
    assert summary["tails"]["failure_rate"] == 0 and summary["tails"]["max"] < 1e-9


def test_soft_robot_success_needs_the_obstacle_cleared_and_the_tip_close():
    from amorsyn.problems.soft_robot.mesh import TOP_MIDPOINT, make_mesh

    problem = make_problem("soft-robot")
    rest = make_mesh().vertices
    tip = rest[TOP_MIDPOINT]
    u = np.stack([rest] * 4)
    far = [30.0, 30.0]
    nearest = rest[np.argmin(np.linalg.norm(rest - [5.0, 5.0], axis=1))]
    graze = nearest + (np.array([5.0, 5.0]) - nearest) / np.linalg.norm([5.0, 5.0] - nearest) * 0.85
    g = np.array([[*tip, *far], [tip[0] + 0.02, tip[1], *far], [*tip, *graze], [*tip, *far]])
    u[3] = np.nan
    np.testing.assert_array_equal(problem.succeeded(np.ones((4, 40)), u, g), [True, False, False, False])
    assert problem.succeeded(np.ones((4, 40)), u, g, tolerance=0.05)[1]


def test_extruder_success_is_a_chamfer_bound():
    problem = make_problem("extruder-path", n_points=16)
    s = np.linspace(0.0, 0.45, 16)
    theta = np.stack([np.stack([s, 0.0 * s], 1), np.stack([s, 0.1 * np.sin(8 * s)], 1)])  # a line, a wave
    u = problem.simulate(theta)
    g = theta.copy()
    chamfer = problem.chamfers(u, g)["chamfer"]
    assert chamfer[0] < chamfer[1]
    assert problem.succeeded(theta, u, g, tolerance=float(chamfer.max())).all()
    assert not problem.succeeded(theta, u, g, tolerance=float(chamfer.min()) * 0.999).any()
    u[0] = np.nan
    assert not problem.succeeded(theta, u, g, tolerance=1e9)[0]


def test_best_of_k_picks_the_true_best_candidate_and_counts_k_simulations():
    problem = Ballistic()
    goals = np.array([[3.0], [6.0], [9.0]])
    low, high = problem.analytic_angles(goals[:, 0])
    # the surrogate's first choice misses by 2 %, the second candidate is exact (the high angle)
    candidates = np.stack([low * 1.02, high, low * 0.9], axis=1)[:, :, None]
    out = best_of_k(problem, candidates, goals)
    assert out["k"] == 3 and out["simulations"] == 9
    assert out["best_of_k"]["max"] < 1e-9 and out["best_of_k"]["failure_rate"] == 0
    assert out["first"]["failure_rate"] == 1 and out["first"]["mean_abs_error"] > 0.01


def test_true_optimization_is_a_method_where_the_problem_declares_its_gradients():
    from toy_problems import TrueGradientBallistic

    problem = TrueGradientBallistic()
    goals = np.array([[3.0], [8.0]])
    theta = true_optimization_method(problem)(goals)
    np.testing.assert_allclose(problem.simulate(theta), goals, atol=1e-6)
    with pytest.raises(ValueError, match="declares no true gradients"):  # integrated numerically
        true_optimization_method(Ballistic(simulator="drag"))

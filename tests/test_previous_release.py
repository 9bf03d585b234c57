"""Problem files written for amorsyn 0.1.0 keep working: the contract, the Python API, the CLI.

The files under tests/fixtures/previous_release/ follow docs/adding-a-problem.md as the 0.1.0
release (2026-12-18) printed it: metrics are plain means over the rows they are given and success
rates ``np.mean(error < tol)``, and a failed simulation is a row of NaN. Counting failures is the
core's job: such a file must pass ``check_problem`` and score failed designs as failures without
being changed.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from amorsyn.cli import main
from amorsyn.data import generate, load
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
from amorsyn.judge.evaluation import evaluate, network_method
from amorsyn.testing import check_problem

FIXTURES = Path(__file__).parent / "fixtures" / "previous_release"
sys.path.insert(0, str(FIXTURES))  # as the 0.1.0 guide says: the problem's module on the path

# the files import amorsyn.nets, the path of their release: it still works, with a DeprecationWarning
with pytest.warns(DeprecationWarning, match="amorsyn.nets moved to amorsyn.nn.nets"):
    from ballistics import Ballistics  # noqa: E402
from robot_arm import RobotArm  # noqa: E402
from sine import SineFit  # noqa: E402

REFERENCES = {SineFit: "sine:SineFit", RobotArm: "robot_arm:RobotArm", Ballistics: "ballistics:Ballistics"}

# a design of each problem whose simulation fails, inside its design bounds
FAILING = {
    SineFit: [0.9, 0.0, 0.3],  # peak 1.2: the output stage saturates
    RobotArm: [0.0, math.pi, 0.0, 0.0],  # the first link points into the wall
    Ballistics: [0.0, -0.2, 0.5, 10.0],  # released below the ground
}

# check_problem simulates three sampled designs and refuses a NaN among them, at 0.1.0 as now;
# the arm's prior draws a pose behind the wall about once in a hundred, at seed 3 among the three
# (test_arm_seed_3_draws_a_pose_behind_the_wall): a failed sample the contract check leaves out
SEEDS = {SineFit: (0, 1, 2, 3, 4), RobotArm: (0, 1, 2, 3, 4, 5), Ballistics: (0, 1, 2, 3, 4)}
CASES = [(cls, seed) for cls, seeds in SEEDS.items() for seed in seeds]


@pytest.mark.parametrize(("cls", "seed"), CASES, ids=[f"{c.__name__}-seed{s}" for c, s in CASES])
def test_previous_release_file_passes_check_problem(cls, seed):
    check_problem(cls(), seed=seed)


def test_arm_seed_3_draws_a_pose_behind_the_wall():
    arm = RobotArm()
    u = arm.simulate(arm.sample(3, np.random.default_rng(3)))
    assert np.isnan(u).any(axis=1).sum() == 1


@pytest.mark.parametrize("cls", list(FAILING), ids=lambda c: c.__name__)
def test_the_failing_design_fails_and_the_sampler_avoids_it(cls):
    problem = cls()
    failing = np.array([FAILING[cls]])
    problem.check_designs(failing)  # inside the design space
    assert np.isnan(problem.simulate(failing)).all()
    ok = ~np.isnan(problem.simulate(problem.sample(2000, np.random.default_rng(0)))).any(axis=1)
    # the arm's prior puts about 1 % of its poses behind the wall; the others' never fail
    assert ok.mean() > (0.97 if cls is RobotArm else 0.9999)


def test_sine_samples_the_generators_output():
    u = SineFit().simulate(np.array([[0.5, 0.0, 0.1], [0.3, math.pi / 2, -0.2]]))
    np.testing.assert_allclose(u[:, [0, 4, 8, 12]], [[0.1, 0.6, 0.1, -0.4], [0.1, -0.2, -0.5, -0.2]], atol=1e-12)


def test_arm_reaches_known_poses():
    arm = RobotArm()
    # straight out: the hand at the links' total length; up, then straight out from the elbow
    u = arm.simulate(np.array([[0.0, 0.0, 0.0, 0.0], [0.3, math.pi / 2, math.pi / 2, math.pi]]))
    np.testing.assert_allclose(u, [[2.0, 0.0], [1.5, 0.8]], atol=1e-12)


def test_ballistics_lands_where_an_integrated_flight_does():
    ball = Ballistics()
    theta = ball.sample(5, np.random.default_rng(1))
    k, m, g = ball.drag, ball.mass, ball.gravity
    expected = []
    for x0, y0, angle, speed in theta:

        def ground(t, s):
            return s[1]

        ground.terminal, ground.direction = True, -1
        flight = solve_ivp(
            lambda t, s: [s[2], s[3], -k / m * s[2], -g - k / m * s[3]],
            (0, 50),
            [x0, y0, speed * math.cos(angle), speed * math.sin(angle)],
            events=ground,
            rtol=1e-11,
            atol=1e-12,
        )
        expected.append(flight.y_events[0][0][0])
    np.testing.assert_allclose(ball.simulate(theta)[:, 0], expected, atol=1e-7)


@pytest.mark.parametrize("cls", list(FAILING), ids=lambda c: c.__name__)
def test_python_api_end_to_end(cls, tmp_path):
    problem = cls()
    generate(problem, 400, tmp_path / "data", progress=False)
    train, val, test = load(tmp_path / "data").split((300, 50, 50))
    fast = TrainConfig(epochs=5, batch_size=32, lr=3e-3)
    surrogate = fit_surrogate(problem, train, val, fast, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, fast, progress=False).model
    metric = problem.primary_metric[0]
    result = evaluate(problem, network_method(encoder), test.g, timing_repeats=1)
    simulated = ~np.isnan(result.u).any(axis=1)
    assert result.metrics["simulation_failures"] == (~simulated).sum()
    assert np.isfinite(result.metrics[metric])

    # one goal's design fails: it is counted as a failure, the others are scored as they are
    def with_one_failure(goals):
        designs = test.theta[: len(goals)].copy()
        designs[0] = FAILING[cls]
        return designs

    goals = test.g[:10]
    scored = evaluate(problem, with_one_failure, goals, timing_repeats=1)
    assert scored.metrics["simulation_failures"] == 1
    expected = problem.metrics(test.theta[1:10], test.u[1:10], goals[1:])[metric]
    assert scored.metrics[metric] == pytest.approx(expected)


@pytest.mark.parametrize("cls", list(FAILING), ids=lambda c: c.__name__)
def test_cli_end_to_end(cls, tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", f"{FIXTURES}:{tmp_path}")
    ref, d = REFERENCES[cls], tmp_path
    fast = ["--epochs", "5", "--batch-size", "32", "--lr", "3e-3", "--quiet"]
    assert main(["generate", ref, "--n", "400", "--out", str(d / "data"), "--quiet"]) == 0
    assert main(["train", ref, "--method", "surrogate", "--data", str(d / "data"), "--out", str(d / "sur"), *fast]) == 0
    encoder = ["--out", str(d / "enc"), "--surrogate", str(d / "sur")]
    assert main(["train", ref, "--method", "encoder", "--data", str(d / "data"), *encoder, *fast]) == 0
    out = d / "enc.json"
    evaluated = ["--model", str(d / "enc"), "--data", str(d / "data"), "--out", str(out)]
    assert main(["evaluate", ref, "--method", "encoder", *evaluated]) == 0
    metrics = json.loads(out.read_text())["metrics"]
    primary = metrics[cls.primary_metric[0]]
    assert primary is not None and math.isfinite(primary)
    assert metrics["simulation_failures"] >= 0

"""amorsyn.testing: the problem contract (check_problem) and the helpers for a problem's own tests."""

import numpy as np
import pytest

from amorsyn.problem.registry import make_problem, problem_references
from amorsyn.testing import ContractError, check_problem, sample_dataset
from toy_problems import CalibratedBallistic, FlakyBallistic

# Small settings per problem keep the contract check fast; defaults otherwise.
SMALL = {"extruder-path": {"n_points": 64}}


@pytest.mark.parametrize("name", sorted(problem_references()))
def test_every_registered_problem_meets_the_contract(name):
    check_problem(make_problem(name, **SMALL.get(name, {})))


def test_ballistic_with_drag_meets_the_contract():
    check_problem(make_problem("ballistic", simulator="drag"))


def test_contract_catches_a_broken_problem():
    class Inconsistent(FlakyBallistic):
        def simulate(self, theta):
            return super().simulate(theta) + (len(theta) > 1)  # batch differs from singles

    with pytest.raises(ContractError, match="stacked single"):
        check_problem(Inconsistent())


def test_contract_checks_a_deployment_goal_sampler_where_there_is_one():
    import numpy as np

    class WrongShape(FlakyBallistic):
        def deployment_goals(self, n, rng):
            return rng.uniform(0.0, 1.0, (n, 2))

    with pytest.raises(ContractError, match="deployment_goals gave shape"):
        check_problem(WrongShape())

    class Unseeded(FlakyBallistic):
        def deployment_goals(self, n, rng):
            return np.random.default_rng().uniform(0.0, 1.0, (n, 1))

    with pytest.raises(ContractError, match="deployment_goals is not deterministic"):
        check_problem(Unseeded())

    class OneFamilyUnseeded(FlakyBallistic):
        deployment_families = ("seeded", "unseeded")

        def deployment_goals(self, n, rng, family="seeded"):
            gen = rng if family == "seeded" else np.random.default_rng()
            return gen.uniform(0.0, 1.0, (n, 1))

    with pytest.raises(ContractError, match=r"deployment_goals\(family='unseeded'\) is not deterministic"):
        check_problem(OneFamilyUnseeded())


def _two_link_arm():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "examples"))
    from two_link_arm import TwoLinkArm

    return TwoLinkArm


@pytest.mark.parametrize("seed", range(10))
def test_the_contract_verdict_does_not_depend_on_the_seed(seed):
    # the arm's hinge regularizer is flat inside its comfort box, where small samples may all fall
    check_problem(_two_link_arm()(), seed=seed)


@pytest.mark.parametrize("seed", range(3))
def test_contract_catches_a_regularizer_that_ignores_theta(seed):
    import torch

    arm = _two_link_arm()

    class Constant(arm):
        def regularizer(self, theta):
            return torch.ones(theta.shape[0], dtype=theta.dtype)

    class Detached(arm):
        def regularizer(self, theta):
            return theta.detach().pow(2).sum(1)

    class Flat(arm):
        def regularizer(self, theta):
            return 0.0 * theta.sum(1)

    for broken in (Constant, Detached, Flat):
        with pytest.raises(ContractError, match="regularizer"):
            check_problem(broken(), seed=seed)


def test_contract_checks_the_calibration_protocol_where_offered():
    from amorsyn.problem.protocols import Calibratable

    assert isinstance(CalibratedBallistic(), Calibratable)
    assert not isinstance(make_problem("ballistic"), Calibratable)
    assert not isinstance(make_problem("extruder-path"), Calibratable)  # the printing application calibrates it
    check_problem(CalibratedBallistic())

    class NoOut(FlakyBallistic):
        def calibrate(self, measurements):
            return {}

    with pytest.raises(ContractError, match=r"calibrate must take \(measurements, out\)"):
        check_problem(NoOut())

    class NotCallable(FlakyBallistic):
        calibrate = "sines"

    with pytest.raises(ContractError, match="calibrate must be callable"):
        check_problem(NotCallable())


def test_the_contract_checks_a_true_simulator_that_claims_gradients():
    from amorsyn.problem.protocols import TrueGradients, true_realization_model
    from amorsyn.problem.registry import make_problem
    from amorsyn.problems.ballistic import Ballistic

    class Off(Ballistic):
        def true_realization_model(self):  # the right shape, the wrong physics
            return lambda theta: 2.0 * theta

    assert isinstance(Off(), TrueGradients) and true_realization_model(make_problem("ballistic")) is not None
    assert true_realization_model(make_problem("ballistic", simulator="drag")) is None  # integrated numerically
    with pytest.raises(ContractError, match="true_realization_model differs from simulate"):
        check_problem(Off())
    check_problem(make_problem("soft-robot"))  # its FEM in torch agrees with its solver


def test_sample_dataset_is_the_problems_own_simulations_drawn_from_one_seed():
    p = make_problem("ballistic")
    data = sample_dataset(p, 5, seed=3)
    assert len(data) == 5 and data.index.tolist() == [0, 1, 2, 3, 4] and data.n_failed == 0
    rng = np.random.default_rng(3)
    theta = p.sample(5, rng)
    np.testing.assert_array_equal(data.theta, theta)
    np.testing.assert_array_equal(data.u, p.simulate(theta))
    np.testing.assert_array_equal(data.g, p.goal(theta, data.u, rng))
    again = sample_dataset(p, 5, seed=3)
    assert all(
        np.array_equal(x, y) for x, y in zip((data.theta, data.u, data.g), (again.theta, again.u, again.g), strict=True)
    )

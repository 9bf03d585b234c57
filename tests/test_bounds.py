"""design_bounds() are hard bounds, checked the same way everywhere; soft_design_box() is a box
the prior may leave: never clipped, never refused, only penalised where a problem asks."""

import numpy as np
import pytest
import torch

import amorsyn.data as data
from amorsyn.errors import ProblemError
from amorsyn.judge.evaluation import evaluate
from amorsyn.problem.protocols import soft_design_box
from amorsyn.problem.registry import make_problem
from amorsyn.testing import ContractError, check_problem
from api_toys import Plane, WideSamplerBallistic


def test_generate_refuses_a_sampler_that_draws_outside_the_bounds_before_simulating(tmp_path, monkeypatch):
    problem = WideSamplerBallistic()
    simulated = []
    monkeypatch.setattr(
        WideSamplerBallistic, "simulate", lambda self, theta: simulated.append(len(theta)) or np.zeros((len(theta), 1))
    )
    with pytest.raises(ProblemError, match=r"drew \d+ of 400 designs outside") as info:
        data.generate(problem, 400, tmp_path / "d", shard_size=50, progress=False)
    assert len(str(info.value).splitlines()) == 1
    assert simulated == [] and not (tmp_path / "d").exists()


def test_check_problem_catches_a_sampler_wider_than_the_bounds_at_its_defaults():
    with pytest.raises(ContractError, match="outside"):
        check_problem(WideSamplerBallistic())


@pytest.mark.parametrize("name", ["ballistic", "soft-robot"])
def test_shipped_samplers_draw_inside_their_bounds(name):
    problem = make_problem(name)
    theta = problem.sample(20000, np.random.default_rng(1))
    assert not problem.outside_design_bounds(theta).any()
    low, high = problem.design_bounds()
    assert (theta >= low).all() and (theta <= high).all()  # without the float32 tolerance as well


def test_extruder_path_is_unbounded():
    problem = make_problem("extruder-path", n_points=16)
    assert problem.design_bounds() is None and soft_design_box(problem) is None


def test_the_soft_box_is_neither_clipped_nor_refused_and_is_penalised():
    problem = Plane()
    check_problem(problem)
    inside_bounds = np.array([[0.9, -0.9], [0.25, 0.25]])  # the first row is outside the soft box
    np.testing.assert_array_equal(problem.check_designs(inside_bounds), inside_bounds)
    with pytest.raises(ProblemError, match="1 of 2 designs lie outside the design space"):
        problem.check_designs(np.array([[1.5, 0.0], [0.0, 0.0]]))
    penalty = problem.soft_box_penalty(torch.as_tensor(inside_bounds, dtype=torch.float64))
    np.testing.assert_allclose(penalty.numpy(), [0.4**2 + 0.9**2, 0.0])
    # the default start of per-goal optimization is the soft box's centre, not the bounds'
    np.testing.assert_array_equal(problem.initial_design(torch.zeros(3, 2)).numpy(), np.full((3, 2), 0.25))
    # evaluation clips to the hard bounds only
    designs = np.array([[0.9, -0.9], [1.5, -3.0]])
    result = evaluate(problem, lambda g: designs[: len(g)], np.zeros((2, 2)), timing_repeats=1)
    np.testing.assert_array_equal(result.theta, [[0.9, -0.9], [1.0, -1.0]])


def test_without_a_soft_box_the_penalty_is_zero_and_the_start_is_the_bounds_centre():
    class Bounded(Plane):
        def soft_design_box(self):
            return None

    problem = Bounded()
    theta = torch.tensor([[5.0, -5.0]], requires_grad=True)
    assert float(problem.soft_box_penalty(theta)) == 0.0
    np.testing.assert_array_equal(problem.initial_design(torch.zeros(1, 2)).numpy(), [[0.0, 0.0]])

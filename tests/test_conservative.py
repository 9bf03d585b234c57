"""The conservative surrogate (COMs' kind): the descent finds designs off the data and stays in the
bounds, and on the wall toy an encoder trained through a surrogate fitted with the conservative
term exploits it less and stays nearer the data than through the least-squares fit."""

import numpy as np
import pytest
import torch

from amorsyn.fit.conservative import descended_designs, fit_conservative_surrogate
from amorsyn.fit.train import TrainConfig, fit_encoder
from amorsyn.judge.evaluation import network_method
from amorsyn.judge.exploitation import exploitation
from surrogate_toys import Wall, toy_data

torch.set_num_threads(1)
CONFIG = TrainConfig(epochs=30, batch_size=32, lr=3e-3, seed=0)


def test_the_descent_follows_the_surrogates_cost_inside_the_bounds():
    problem = Wall(half_width=1.2)

    def linear(theta):  # u = theta_0 + theta_1: the cost u + 2 |theta - g|^2 falls towards g - 0.25
        return theta.sum(1, keepdim=True)

    theta = torch.zeros((3, 2), dtype=torch.float64)
    g = torch.tensor([[0.0, 0.0], [-1.0, -1.0], [1.0, 1.0]], dtype=torch.float64)
    found = descended_designs(problem, linear, theta, g, steps=4, step_size=0.1)  # 0.24 of the box a step
    assert found[0].tolist() == pytest.approx([-0.48, -0.48])  # about -0.25, one step each way
    assert found[1].tolist() == pytest.approx([-0.96, -0.96])  # four steps of 0.24 towards -1.25
    assert found[2].tolist() == pytest.approx([0.96, 0.96]) and not found.requires_grad
    further = descended_designs(problem, linear, theta, g, steps=8, step_size=0.1)
    assert further[1].tolist() == [-1.2, -1.2]  # the bound, not -1.25
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        data = toy_data(problem, n=20)
        fit_conservative_surrogate(problem, data[0], data[1], CONFIG, -1.0, progress=False)


def test_a_conservative_surrogate_is_exploited_less():
    problem = Wall(half_width=2.0)
    train, val, test = toy_data(problem)
    found = {}
    for alpha in (0.0, 0.1):
        surrogate = fit_conservative_surrogate(problem, train, val, CONFIG, alpha, progress=False).model
        encoder = fit_encoder(problem, surrogate, train, val, CONFIG, progress=False).model
        theta = network_method(encoder)(test.g)
        u = problem.simulate(theta)
        cost = problem.cost(*(torch.as_tensor(x) for x in (theta, u, test.g))).mean().item()
        into_wall = np.maximum(np.abs(theta) - 1.0, 0.0).sum(1).mean()
        found[alpha] = (exploitation(problem, surrogate, theta, u, test.g, test), into_wall, cost)
    (plain, wall0, cost0), (conservative, wall1, cost1) = found[0.0], found[0.1]
    assert plain.flagged and conservative.ratio < 0.5 * plain.ratio
    assert conservative.design_error < plain.design_error  # less wrong where the encoder went, not only relatively
    assert wall1 < 0.9 * wall0 and cost1 < cost0  # nearer the data, and truly better for it

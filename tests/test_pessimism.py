"""The pessimistic surrogate: the encoder's cost through an ensemble's mean plus k times its spread,
exact on hand-made members, and on the wall toy an encoder that stays nearer the data with k > 0
than with k = 0 (a smaller exploitation ratio, fewer steps into the wall, a lower true cost)."""

import numpy as np
import pytest
import torch
from torch import nn

from amorsyn.fit.pessimism import MeanSurrogate, fit_pessimistic_encoder, fit_surrogates, pessimistic_cost
from amorsyn.fit.train import TrainConfig
from amorsyn.judge.evaluation import network_method
from amorsyn.judge.exploitation import exploitation
from amorsyn.nn.nets import predict
from surrogate_toys import Wall, toy_data

torch.set_num_threads(1)


class Shifted(nn.Module):
    """u = theta_0 + shift: a member that is off by a known amount."""

    def __init__(self, shift: float):
        super().__init__()
        self.shift = nn.Parameter(torch.tensor(float(shift)))

    def forward(self, theta):
        return theta[:, :1] + self.shift


def test_the_cost_is_the_members_mean_plus_k_times_their_spread():
    problem = Wall()
    members = [Shifted(s) for s in (0.0, 1.0, 2.0)]
    theta, g = torch.zeros((4, 2), dtype=torch.float64), torch.zeros((4, 2), dtype=torch.float64)
    for k, expected in ((0.0, 1.0), (2.0, 1.0 + 2.0 * 1.0)):  # shifts 0, 1, 2: mean 1, sample std 1
        np.testing.assert_allclose(pessimistic_cost(problem, members, theta, g, k).detach().numpy(), expected)
    assert torch.equal(pessimistic_cost(problem, members[:1], theta, g, 3.0), problem.cost(theta, theta[:, :1], g))
    assert MeanSurrogate(members)(theta)[0, 0].item() == pytest.approx(1.0)
    data = toy_data(problem, n=20)
    with pytest.raises(ValueError, match="k must be >= 0"):
        fit_pessimistic_encoder(problem, members, data[0], data[1], TrainConfig(epochs=1), -1.0, progress=False)


def test_pessimism_keeps_the_encoder_nearer_the_data():
    problem = Wall(half_width=2.0)
    train, val, test = toy_data(problem)
    config = TrainConfig(epochs=30, batch_size=32, lr=3e-3, seed=0)
    surrogates = fit_surrogates(problem, train, val, config, 4, progress=False)
    off_data = np.array([[-1.8, -1.8]])
    assert len({float(predict(s, off_data)[0, 0]) for s in surrogates}) == 4  # four seeds, four fits
    judge = MeanSurrogate(surrogates)
    found = {}
    for k in (0.0, 3.0):
        encoder = fit_pessimistic_encoder(problem, surrogates, train, val, config, k, progress=False).model
        theta = network_method(encoder)(test.g)
        u = problem.simulate(theta)
        into_wall = np.maximum(np.abs(theta) - 1.0, 0.0).sum(1).mean()
        found[k] = (exploitation(problem, judge, theta, u, test.g, test).ratio, into_wall, u.mean())
    (ratio0, wall0, u0), (ratio3, wall3, u3) = found[0.0], found[3.0]
    assert ratio0 > 2 and ratio3 < 0.7 * ratio0  # the plain ensemble mean is exploited; k = 3 much less
    assert wall3 < 0.85 * wall0 and u3 < u0  # nearer the data, and truly better for it

"""Several solutions per goal: the K-head encoder and its ranking."""

import numpy as np
import torch

from amorsyn.data.dataset import Dataset
from amorsyn.fit.candidates import candidate_costs, fit_candidates, ranked_candidates, spread_penalty
from amorsyn.fit.train import TrainConfig, fit_surrogate
from amorsyn.problems.ballistic import Ballistic


def test_spread_penalty_is_zero_for_distant_heads_and_positive_for_close_ones():
    p = Ballistic()
    far = torch.tensor([[[0.2], [1.3]]])
    near = torch.tensor([[[0.70], [0.72]]])
    assert spread_penalty(p, far, 0.1).item() == 0
    assert spread_penalty(p, near, 0.1).item() > 0


def test_ranking_puts_the_lowest_surrogate_cost_first():
    p = Ballistic()
    exact = lambda th: p.speed**2 * torch.sin(2 * th) / p.gravity  # noqa: E731

    class Fixed(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def forward(self, g):
            return torch.tensor([[[0.9], [0.3], [0.5]]]).expand(len(g), 3, 1) + 0 * self.w

    g = np.array([[p.simulate(np.array([[0.3]]))[0, 0]]])
    theta, cost = ranked_candidates(p, Fixed(), exact, g)
    assert theta[0, 0, 0] == np.float32(0.3) and (np.diff(cost[0]) >= 0).all()
    costs = candidate_costs(p, exact, torch.as_tensor(g), torch.as_tensor(theta))
    assert costs.shape == (1, 3)


def test_two_heads_find_the_two_launch_angles():
    p = Ballistic()
    rng = np.random.default_rng(0)
    theta = p.sample(1500, rng)
    u = p.simulate(theta)
    train = Dataset(theta, u, u.copy(), np.arange(1500))
    val = train.subset(slice(0, 200))
    cfg = TrainConfig(epochs=25, batch_size=32, lr=3e-3, lr_decay=0.95)
    surrogate = fit_surrogate(p, train, val, cfg, progress=False).model
    model = fit_candidates(p, surrogate, train, val, cfg, k=2, progress=False).model
    g = np.linspace(0.2, 0.8, 50)[:, None] * p.max_distance
    designs, _ = ranked_candidates(p, model, surrogate, g)
    low, high = p.analytic_angles(g[:, 0])
    on_low = np.abs(designs[:, :, 0] - low[:, None]) < np.abs(designs[:, :, 0] - high[:, None])
    assert (on_low[:, 0] != on_low[:, 1]).mean() > 0.9  # one head per branch
    landing = p.simulate(designs.reshape(-1, 1)).reshape(50, 2)
    assert np.median(np.abs(landing - g) / g) < 0.02

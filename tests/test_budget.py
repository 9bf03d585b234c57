"""amorsyn.nn.budget: the cone filter against its definition, the filtered mean as a weighted sum,
the bisected shift that meets a budget with its implicit gradient, and the budgeted decoder."""

import math

import numpy as np
import pytest
import torch

from amorsyn.nn.budget import BudgetedDecoder, budget_shift, cone_filter, filtered_mean_weights
from amorsyn.nn.convnets import ConvDecoder

torch.set_num_threads(1)


def _cone_filter_by_definition(x: np.ndarray, r: float) -> np.ndarray:
    """y_i = sum_j w_ij x_j / sum_j w_ij, w_ij = max(0, r - |i - j|) over the pixels j inside."""
    h, w = x.shape
    y = np.zeros_like(x)
    for i in range(h):
        for j in range(w):
            num = den = 0.0
            for k in range(h):
                for m in range(w):
                    weight = max(0.0, r - math.hypot(i - k, j - m))
                    num, den = num + weight * x[k, m], den + weight
            y[i, j] = num / den
    return y


def test_cone_filter_is_its_definition_per_image_radius():
    x = torch.rand(2, 6, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    radii = torch.tensor([1.5, 2.7], dtype=torch.float64)
    y = cone_filter(x, radii)
    for i, r in enumerate(radii.tolist()):
        np.testing.assert_allclose(y[i].numpy(), _cone_filter_by_definition(x[i].numpy(), r), rtol=0, atol=1e-14)
    np.testing.assert_allclose(cone_filter(torch.ones(1, 5, 5), 3.0).numpy(), 1.0, atol=1e-6)  # keeps constants


def test_the_filtered_mean_is_a_weighted_sum():
    x = torch.rand(3, 8, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    radii = torch.tensor([1.2, 2.0, 3.5], dtype=torch.float64)
    weights = filtered_mean_weights((8, 9), radii, n=3)
    torch.testing.assert_close(weights.flatten(1).sum(1), torch.ones(3, dtype=torch.float64))
    torch.testing.assert_close((weights * x).flatten(1).sum(1), cone_filter(x, radii).flatten(1).mean(1))


def test_budget_shift_meets_the_budget_with_the_implicit_gradient():
    z = torch.randn(3, 8, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(2), requires_grad=True)
    budget = torch.tensor([0.15, 0.4, 0.7], dtype=torch.float64, requires_grad=True)
    weights = filtered_mean_weights((8, 9), 2.0, n=3)

    def design(z, budget):
        mu = budget_shift(z, budget, weights)
        return cone_filter(torch.sigmoid(z + mu[:, None, None]), 2.0)

    torch.testing.assert_close(design(z, budget).flatten(1).mean(1), budget, rtol=0, atol=1e-12)
    assert torch.autograd.gradcheck(lambda z, b: design(z, b)[:, 3:5, 2], (z, budget), eps=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        budget_shift(z, torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64), weights)


@pytest.mark.parametrize("radius", [{"radius_index": 1}, {"radius": 2.0}, {}], ids=["per-goal", "fixed", "none"])
def test_budgeted_decoder_spends_exactly_its_budget(radius):
    torch.manual_seed(3)
    g = torch.tensor([[0.2, 1.6], [0.45, 3.1], [0.6, 2.2]])
    decoder = BudgetedDecoder(ConvDecoder(2, (12, 20), 0.0, 1.0, channels=(8, 4)), 0, **radius)
    designs, raw = decoder(g), decoder.raw(g)
    torch.testing.assert_close(designs.flatten(1).mean(1), g[:, 0], rtol=0, atol=1e-5)
    assert raw.min() > 0 and raw.max() < 1
    if radius:
        r = g[:, 1] if "radius_index" in radius else 2.0
        torch.testing.assert_close(designs, cone_filter(raw, r))
    else:
        torch.testing.assert_close(designs, raw)
    designs.sum().backward()  # trains: gradients reach the decoder's weights
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in decoder.parameters())

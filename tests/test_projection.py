"""The density filter and Heaviside projection with continuation as an encoder's output: designs
nearly binary as beta grows, nothing finer than the filter's radius, finite gradients, and the
training loop sharpening beta epoch by epoch."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from amorsyn.fit.train import TrainConfig, fit_model
from amorsyn.nn.projection import FilteredProjection, heaviside_projection

torch.set_num_threads(1)


class Fixed(nn.Module):
    """An 'encoder' whose designs are a trainable image, the same for every goal."""

    def __init__(self, image: np.ndarray):
        super().__init__()
        self.image = nn.Parameter(torch.as_tensor(image, dtype=torch.float64))

    def forward(self, g):
        return self.image.expand(len(g), *self.image.shape)


def gray(x: torch.Tensor) -> float:
    """How far from binary: the mean distance to the nearer of 0 and 1."""
    return float(torch.minimum(x, 1 - x).mean())


def test_designs_become_binary_as_beta_grows_and_the_ends_stay_put():
    x = torch.rand((4, 20, 30), generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    grays = [gray(heaviside_projection(x, beta)) for beta in (1, 4, 16, 64, 256)]
    assert all(a > b for a, b in zip(grays, grays[1:], strict=False))  # binary-ish, more so as beta grows
    assert grays[0] == pytest.approx(gray(x), rel=0.05) and grays[-1] < 0.01  # about the identity, then a step
    ends = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    for beta in (1, 64):
        np.testing.assert_allclose(heaviside_projection(ends, beta).numpy(), [0.0, 0.5, 1.0], atol=1e-12)
    assert heaviside_projection(torch.tensor([0.6]), 64.0, eta=0.7).item() < 0.5  # the threshold is eta


def test_no_feature_is_finer_than_the_filter_radius():
    image = np.zeros((15, 15))
    image[7, 7] = 1.0  # one solid pixel
    for radius in (1.5, 2.0, 3.2):
        net = FilteredProjection(Fixed(image), 0.0, 1.0, radius=radius, beta_start=8.0, beta_end=8.0)
        design = net(torch.zeros((1, 2)))[0].detach().numpy()
        rows, cols = np.nonzero(design > 0)
        distance = np.hypot(rows - 7, cols - 7)
        assert distance.max() < radius and design.min() >= 0 and design.max() <= 1
        reach = math.ceil(radius) - 1  # every pixel the cone reaches is touched
        assert len(rows) == sum(
            1 for i in range(-reach, reach + 1) for j in range(-reach, reach + 1) if math.hypot(i, j) < radius
        )


def test_gradients_are_finite_and_right_even_when_sharp():
    image = np.random.default_rng(1).random((10, 12))
    image[0, :4] = [0.0, 0.5, 1.0, 1e-12]  # where tanh saturates or the step is steepest
    net = FilteredProjection(Fixed(image), 0.0, 1.0, radius=2.0, beta_start=1.0, beta_end=512.0)
    for epoch in (0, 9):
        net.start_epoch(epoch, 10)
        (grad,) = torch.autograd.grad(net(torch.zeros((2, 1))).pow(2).sum(), net.encoder.image)
        assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    net.start_epoch(3, 10)
    torch.autograd.gradcheck(
        lambda im: heaviside_projection(im, net.beta), (net.encoder.image.detach().clone().requires_grad_(),)
    )


def test_continuation_moves_beta_geometrically_over_the_fit():
    box = FilteredProjection(Fixed(np.full((6, 6), 0.4)), -1.0, 1.0, beta_start=2.0, beta_end=32.0)
    box.start_epoch(0, 5)
    assert box.beta.item() == pytest.approx(2.0)
    box.start_epoch(2, 5)
    assert box.beta.item() == pytest.approx(8.0)  # halfway, geometrically
    box.start_epoch(4, 5)
    assert box.beta.item() == pytest.approx(32.0)
    seen = []
    net = FilteredProjection(Fixed(np.full((6, 6), 0.6)), 0.0, 1.0, beta_start=1.0, beta_end=16.0)
    record = net.start_epoch

    def start_epoch(epoch, epochs):
        record(epoch, epochs)
        seen.append(net.beta.item())

    net.start_epoch = start_epoch
    goals = torch.zeros((8, 1))

    def loss(rows, generator):  # pull every density towards 0.55: gray is what the projection forbids
        return (net(goals[rows]) - 0.55).pow(2).mean()

    fit_model(
        net,
        loss,
        lambda: float(loss(torch.arange(8), None)),
        8,
        TrainConfig(epochs=5, batch_size=4),
        desc="t",
        progress=False,
    )
    np.testing.assert_allclose(seen, [1.0, 2.0, 4.0, 8.0, 16.0])
    with pytest.raises(ValueError, match="one low and one higher high"):
        FilteredProjection(Fixed(np.zeros((2, 2))), np.array([0.0, 0.1]), 1.0)

"""The convolutional networks for image-shaped designs: shapes, the box, positive outputs, the
conditions read, gradients reaching the design, and a fit that learns a known image functional."""

import numpy as np
import pytest
import torch

from amorsyn.nn.convnets import ConditionMaps, ConvDecoder, ConvSurrogate, GoalFeatures

torch.set_num_threads(1)
SHAPE = (10, 20)


def test_surrogate_shapes_log_output_and_gradients():
    rng = np.random.default_rng(0)
    theta, c = rng.random((6, *SHAPE)), rng.random((6, 3))
    u = np.exp(rng.normal(size=(6, 1)) * 3)
    net = ConvSurrogate(SHAPE, 3, (1,), channels=(4, 8), hidden=(16,), log_output=True, theta=theta, conditions=c, u=u)
    x = torch.as_tensor(theta, dtype=torch.float32).requires_grad_(True)
    out = net(x, torch.as_tensor(c, dtype=torch.float32))
    assert out.shape == (6, 1) and bool((out > 0).all())
    (grad,) = torch.autograd.grad(out.sum(), x)
    assert grad.shape == x.shape and bool(grad.abs().sum() > 0)
    other = net(x.detach(), torch.as_tensor(c[::-1].copy(), dtype=torch.float32))
    assert not torch.allclose(out, other)  # the conditions are read
    plain = ConvSurrogate(SHAPE, 0, (2,), channels=(4,), hidden=(8,))
    assert plain(torch.zeros(3, *SHAPE)).shape == (3, 2)


def test_decoder_stays_in_the_box_and_starts_at_the_given_design():
    low, high = np.zeros(SHAPE), np.ones(SHAPE)
    net = ConvDecoder(
        4, SHAPE, low, high, channels=(8, 4), hidden=(16,), goals=np.random.rand(5, 4), initial_design=0.3
    )
    with torch.no_grad():
        designs = net(torch.randn(7, 4) * 10)
    assert designs.shape == (7, *SHAPE)
    assert bool((designs >= 0).all() and (designs <= 1).all())
    with torch.no_grad():
        start = net(torch.zeros(3, 4))
    assert float(start.mean()) == pytest.approx(0.3, abs=0.1)


class _Doubled(GoalFeatures):
    """A known function of the goals: each beside its square (a problem's own features, say)."""

    out_dim = 8

    def forward(self, g: torch.Tensor) -> torch.Tensor:
        return torch.cat([g, g**2], dim=1)


def test_decoder_reads_goals_through_the_given_features():
    goals = np.random.default_rng(0).normal(size=(50, 4))
    torch.manual_seed(0)
    net = ConvDecoder(4, SHAPE, 0.0, 1.0, channels=(8, 4), hidden=(16,), goals=goals, features=_Doubled())
    assert net.head[0][0].in_features == 8  # the head reads the features, not the goals
    featured = _Doubled()(torch.as_tensor(goals, dtype=torch.float32))
    np.testing.assert_allclose(net.goal_in.mean.numpy(), featured.mean(0).numpy(), rtol=1e-5, atol=1e-6)
    g = torch.tensor([[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])
    with torch.no_grad():
        assert net(g).shape == (2, *SHAPE)
        assert not torch.allclose(net(g[:1]), net(g[1:]))


def test_surrogate_fits_a_known_functional_of_the_image():
    """u = c * mean(theta on the left half): learned to a few percent from 400 samples."""
    rng = np.random.default_rng(1)
    theta = rng.random((400, *SHAPE)) * rng.random((400, 1, 1))
    c = rng.uniform(0.5, 2.0, (400, 1))
    u = c * theta[:, :, : SHAPE[1] // 2].mean((1, 2))[:, None]
    torch.manual_seed(0)
    net = ConvSurrogate(SHAPE, 1, (1,), channels=(8, 16), hidden=(32,), theta=theta, conditions=c, u=u)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    x, cc, y = (torch.as_tensor(a, dtype=torch.float32) for a in (theta, c, u))
    for _ in range(300):
        rows = torch.randint(0, 300, (32,))
        loss = (net(x[rows], cc[rows]) - y[rows]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        error = (net(x[300:], cc[300:]) - y[300:]).abs().mean() / y[300:].abs().mean()
    assert float(error) < 0.1


class _Window(ConditionMaps):
    """A known image of the condition: 1 on the 4 x 4 window whose left column the condition names."""

    out_channels = 1

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        column = (c[:, 0] * (SHAPE[1] - 4)).floor().long()
        cols = torch.arange(SHAPE[1])
        inside = (cols >= column[:, None]) & (cols < column[:, None] + 4)
        rows = (torch.arange(SHAPE[0]) >= 3) & (torch.arange(SHAPE[0]) < 7)
        return (rows[None, :, None] & inside[:, None, :]).to(c.dtype)[:, None]


def _window_fit(maps: torch.nn.Module | None) -> float:
    """Relative error on held-out samples of u = mean of theta on the window the condition names."""
    rng = np.random.default_rng(2)
    theta, c = rng.random((2000, *SHAPE)), rng.random((2000, 1))
    window = _Window()(torch.as_tensor(c))[:, 0].numpy()
    u = (theta * window).sum((1, 2))[:, None] / 16
    torch.manual_seed(0)
    net = ConvSurrogate(
        SHAPE, 1, (1,), channels=(8, 16), hidden=(32,), theta=theta, conditions=c, u=u, condition_maps=maps
    )
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    x, cc, y = (torch.as_tensor(a, dtype=torch.float32) for a in (theta, c, u))
    for _ in range(800):
        rows = torch.randint(0, 1800, (32,))
        loss = (net(x[rows], cc[rows]) - y[rows]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((net(x[1800:], cc[1800:]) - y[1800:]).abs().mean() / (y[1800:] - y[1800:].mean()).abs().mean())


def test_surrogate_reads_a_local_condition_through_its_map():
    """Where the condition acts in the image: drawn as a channel it is learned, as a scalar barely."""
    with_map, scalar = _window_fit(_Window()), _window_fit(None)
    assert with_map < 0.35 and with_map < 0.5 * scalar


def test_surrogate_options_default_to_the_plain_network_and_read_features():
    rng = np.random.default_rng(3)
    theta, c, u = rng.random((8, *SHAPE)), rng.normal(size=(8, 4)), rng.random((8, 1))
    torch.manual_seed(0)
    plain = ConvSurrogate(SHAPE, 4, (1,), channels=(4, 8), hidden=(16,), theta=theta, conditions=c, u=u)
    torch.manual_seed(0)
    mapped = ConvSurrogate(
        SHAPE, 4, (1,), channels=(4, 8), hidden=(16,), theta=theta, conditions=c, u=u,
        condition_maps=_Window(), condition_features=_Doubled(),
    )  # fmt: skip
    keys = ["design_in.mean", "design_in.std", "condition_in.mean", "condition_in.std", "out.mean", "out.std"]
    keys += ["features.0.weight", "features.0.bias", "features.2.weight", "features.2.bias"]
    keys += ["head.0.weight", "head.0.bias", "head.2.weight", "head.2.bias"]
    assert sorted(plain.state_dict()) == sorted(mapped.state_dict()) == sorted(keys)  # the maps store nothing
    assert plain.features[0].in_channels == 1 and mapped.features[0].in_channels == 2
    assert mapped.head[0].in_features == plain.head[0].in_features + 4  # 8 features in place of 4 conditions
    featured = _Doubled()(torch.as_tensor(c, dtype=torch.float32))
    np.testing.assert_allclose(mapped.condition_in.mean.numpy(), featured.mean(0).numpy(), rtol=1e-5, atol=1e-6)
    x, cc = torch.as_tensor(theta, dtype=torch.float32), torch.as_tensor(c, dtype=torch.float32)
    with torch.no_grad():
        assert mapped(x, cc).shape == (8, 1)
        moved = cc.clone()
        moved[:, 0] = 1.0 - moved[:, 0]  # only the window moves: the features see a new first condition too
        assert not torch.allclose(mapped(x, cc), mapped(x, moved))
    with pytest.raises(ValueError, match="need conditions"):
        ConvSurrogate(SHAPE, 0, (1,), condition_maps=_Window())


def test_the_density_filter_keeps_the_box_and_constants_and_smooths_a_checkerboard():
    from amorsyn.nn.convnets import density_filter_kernel, density_filtered

    cone = density_filter_kernel(2.0)
    assert cone.shape == (1, 1, 3, 3) and float(cone[0, 0, 1, 1]) == 2.0  # r - distance: 2 at the centre
    assert float(cone[0, 0, 0, 0]) == pytest.approx(2 - 2**0.5) and float(cone[0, 0, 0, 1]) == 1.0
    constant = torch.full((1, *SHAPE), 0.3)
    torch.testing.assert_close(density_filtered(constant, cone), constant)  # edges too: H x / H 1
    checker = torch.as_tensor((np.indices(SHAPE).sum(0) % 2).astype(np.float32))[None]
    smooth = density_filtered(checker, cone)
    assert float(smooth[0, 2:-2, 2:-2].std()) < 0.2 * float(checker.std())
    assert float(smooth.min()) >= 0.0 and float(smooth.max()) <= 1.0
    net = ConvDecoder(2, SHAPE, 0.0, 1.0, channels=(8, 4), hidden=(8,), filter_radius=2.0)
    with torch.no_grad():
        out = net(torch.randn(5, 2))
    assert out.shape == (5, *SHAPE) and float(out.min()) >= 0 and float(out.max()) <= 1
    plain = ConvDecoder(2, SHAPE, 0.0, 1.0, channels=(8, 4), hidden=(8,))
    assert "cone" not in plain.state_dict() and "cone" in net.state_dict()  # old checkpoints load as before

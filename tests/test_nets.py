"""The generic network blocks: standardization, box-bounded outputs, MLPs, prediction, float64 copies."""

import numpy as np
import torch
from torch import nn

from amorsyn.nn.nets import (
    BoxOutput,
    Reshape,
    Standardize,
    as_float64,
    flat_size,
    frozen,
    mlp,
    predict,
    standardized_mlp,
)


def test_standardize_and_its_inverse_round_trip_and_fit_the_statistics(rng):
    x = rng.normal([3.0, -2.0, 0.5], [10.0, 0.1, 1.0], size=(500, 3))
    forward = Standardize((3,)).fit(x)
    inverse = Standardize((3,), inverse=True).fit(x)
    z = forward(torch.as_tensor(x, dtype=torch.float32))
    np.testing.assert_allclose(z.mean(0).numpy(), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0).numpy(), 1.0, atol=1e-5)
    np.testing.assert_allclose(inverse(z).numpy(), x, rtol=1e-5, atol=1e-5)


def test_standardize_keeps_a_constant_feature_finite():
    x = np.stack([np.arange(10.0), np.full(10, 4.0)], axis=1)
    z = Standardize((2,)).fit(x)(torch.as_tensor(x, dtype=torch.float32))
    assert torch.isfinite(z).all() and (z[:, 1] == 0).all()


def test_the_statistics_travel_with_the_state_dict(rng):
    fitted = Standardize((2,)).fit(rng.normal(5.0, 3.0, size=(50, 2)))
    fresh = Standardize((2,))
    fresh.load_state_dict(fitted.state_dict())
    x = torch.randn(4, 2)
    torch.testing.assert_close(fresh(x), fitted(x))


def test_box_output_stays_inside_its_box_for_any_feature():
    low, high = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.5, 2.001])
    box = BoxOutput(low, high)
    x = torch.cat([torch.randn(100, 3) * 10, torch.full((1, 3), -1e4), torch.full((1, 3), 1e4)])
    y = box(x).numpy()
    assert (y >= low.astype(np.float32)).all() and (y <= high.astype(np.float32)).all()
    np.testing.assert_allclose(box(torch.zeros(1, 3)).numpy()[0], (low + high) / 2, rtol=1e-6)


def test_mlp_has_the_layers_and_shapes_asked_for():
    net = mlp(5, 2, (8, 16), activation=nn.Tanh)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(5, 8), (8, 16), (16, 2)]
    assert sum(isinstance(m, nn.Tanh) for m in net) == 2  # between layers, none after the last
    assert net(torch.randn(7, 5)).shape == (7, 2)
    assert len(mlp(3, 1, ())) == 1  # no hidden layer: one linear map


def test_a_standardized_mlp_maps_its_shapes_and_a_box_output_bounds_it(rng):
    x, y = rng.normal(size=(20, 2, 3)), rng.normal(100.0, 5.0, size=(20, 4))
    net = standardized_mlp((2, 3), (4,), (8,), x=x, y=y)
    with torch.no_grad():
        out = net(torch.as_tensor(x, dtype=torch.float32))
    assert out.shape == (20, 4) and flat_size((2, 3)) == 6
    assert abs(float(out.mean()) - 100.0) < 20.0  # de-standardized with y's statistics
    bounded = standardized_mlp((3,), (2, 2), (8,), output=BoxOutput(-0.5, 0.5))
    z = bounded(torch.randn(5, 3) * 100)
    assert z.shape == (5, 2, 2) and z.abs().max() <= 0.5
    assert Reshape((2, 2))(torch.zeros(3, 4)).shape == (3, 2, 2)


def test_predict_gives_float64_arrays_without_gradients():
    net = mlp(2, 3, (4,))
    x = np.ones((5, 2))
    out = predict(net, x)
    assert isinstance(out, np.ndarray) and out.dtype == np.float64 and out.shape == (5, 3)
    expected = net(torch.ones(5, 2)).detach().double().numpy()
    np.testing.assert_array_equal(out, expected)
    assert predict(as_float64(net), x).dtype == np.float64


def test_as_float64_copies_and_leaves_the_original_alone():
    net = mlp(2, 1, (4,))
    wide = as_float64(net)
    assert all(p.dtype == torch.float64 for p in wide.parameters())
    assert all(p.dtype == torch.float32 for p in net.parameters())
    x = torch.randn(3, 2)
    torch.testing.assert_close(wide(x.double()).float(), net(x))
    with torch.no_grad():
        next(wide.parameters()).add_(1.0)
    assert not torch.equal(next(wide.parameters()).float(), next(net.parameters()))


def test_frozen_puts_a_module_in_eval_mode_without_gradients():
    net = nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5))
    assert frozen(net) is net
    assert not net.training and not any(p.requires_grad for p in net.parameters())

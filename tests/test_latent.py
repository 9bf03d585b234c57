"""The learned low-dimensional design space (amorsyn.nn.latent): PCA's known answers, the
encode/decode round trip, gradients through the decoder, checkpoints, and on a toy whose data lie
on a plane of a 30-entry design, an encoder and per-goal optimization that stay on it where the
full-dimensional ones leave it for what the surrogate cannot judge."""

import numpy as np
import pytest
import torch

from amorsyn.fit.optimize import direct_optimize, direct_optimize_batched
from amorsyn.fit.train import TrainConfig, fit_encoder, fit_surrogate
from amorsyn.nn.budget import BudgetedDecoder
from amorsyn.nn.latent import LatentDecoder, LatentOutput, PCADesignSpace
from amorsyn.nn.nets import predict
from amorsyn.store.checkpoints import load_model, save_model
from latent_toys import MEAN, LatentSheet, Sheet, plane_coordinates
from surrogate_toys import toy_data

torch.set_num_threads(1)


def on_subspace(n, shape, k, seed=0):
    """(designs (n, *shape) on a random k-dimensional affine subspace, its mean, its basis (k, D))."""
    rng = np.random.default_rng(seed)
    size = int(np.prod(shape))
    basis = np.linalg.qr(rng.normal(size=(size, k)))[0].T
    offset = rng.normal(size=size)
    coordinates = rng.normal(size=(n, k)) * np.arange(k, 0, -1)  # distinct spreads
    return (offset + coordinates @ basis).reshape(n, *shape), offset, basis


def test_designs_on_a_k_dimensional_subspace_are_reconstructed_by_k_directions():
    designs, _, basis = on_subspace(50, (4, 6), 3)
    space = PCADesignSpace.fit(designs, k=3, dtype=torch.float64)
    theta = torch.as_tensor(designs)
    assert space.k == 3 and space.explained_variance_ratio == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(space.decode(space.encode(theta)).numpy(), designs, atol=1e-10)
    # the directions span the subspace: projecting its basis onto them loses nothing
    projected = basis @ space.components.numpy().T @ space.components.numpy()
    np.testing.assert_allclose(projected, basis, atol=1e-10)
    assert np.all(np.diff(space.explained_variance.numpy()) < 0)  # largest first
    # fewer directions lose exactly the variance left out
    two = PCADesignSpace.fit(designs, k=2, dtype=torch.float64)
    assert 0.5 < two.explained_variance_ratio < 1.0
    error = ((two.decode(two.encode(theta)) - theta) ** 2).sum() / (len(designs) - 1)
    assert float(error) == pytest.approx(float(space.explained_variance[2]), rel=1e-9)


def test_k_by_explained_variance_is_the_fewest_directions_reaching_it():
    designs, _, _ = on_subspace(80, (20,), 3)
    ratios = np.cumsum(PCADesignSpace.fit(designs, k=3, dtype=torch.float64).explained_variance.numpy())
    ratios /= ratios[-1]
    assert PCADesignSpace.fit(designs, variance=1.0).k == 3
    assert PCADesignSpace.fit(designs, variance=float(ratios[0]) + 1e-6).k == 2
    assert PCADesignSpace.fit(designs, variance=float(ratios[0]) / 2).k == 1


def test_the_fit_is_deterministic_and_signs_are_fixed():
    designs, _, _ = on_subspace(40, (10,), 2)
    a = PCADesignSpace.fit(designs, k=2)
    b = PCADesignSpace.fit(designs[::-1].copy(), k=2)  # the same designs in another order
    np.testing.assert_allclose(a.components.numpy(), b.components.numpy(), atol=1e-6)
    top = a.components.numpy()[np.arange(2), np.abs(a.components.numpy()).argmax(1)]
    assert np.all(top > 0)


def test_encode_of_decode_is_the_identity():
    designs, _, _ = on_subspace(30, (5, 5), 4)
    space = PCADesignSpace.fit(designs, k=4, dtype=torch.float64)
    z = torch.randn((7, 4), dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    assert space.decode(z).shape == (7, 5, 5)
    np.testing.assert_allclose(space.encode(space.decode(z)).numpy(), z.numpy(), atol=1e-12)


def test_gradients_flow_through_decode_and_the_output_layer():
    designs, _, _ = on_subspace(30, (3, 4), 3)
    space = PCADesignSpace.fit(designs, k=3, dtype=torch.float64)
    z = torch.randn((2, 3), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(space.decode, (z,))
    assert torch.autograd.gradcheck(LatentOutput(space), (z,))
    theta = torch.as_tensor(designs[:2]).requires_grad_(True)
    assert torch.autograd.gradcheck(space.encode, (theta,))


def test_bad_input_is_refused_in_one_line():
    designs, _, _ = on_subspace(10, (6,), 2)
    for kwargs, match in (
        ({}, "exactly one"),
        ({"k": 2, "variance": 0.9}, "exactly one"),
        ({"k": 11}, "not 11"),
        ({"variance": 1.5}, r"\(0, 1\]"),
    ):
        with pytest.raises(ValueError, match=match):
            PCADesignSpace.fit(designs, **kwargs)
    with pytest.raises(ValueError, match="finite"):
        PCADesignSpace.fit(np.full((4, 3), np.nan), k=1)
    with pytest.raises(ValueError, match="at least 2"):
        PCADesignSpace.fit(designs[:1], k=1)
    with pytest.raises(ValueError, match="shape"):
        PCADesignSpace.for_designs((3, 2), designs.reshape(10, 2, 3), 2)


@pytest.fixture(scope="module")
def sheet_models():
    """(problem, train, val, test, surrogate) of the plane toy."""
    problem = Sheet()
    train, val, test = toy_data(problem, n=500, seed=0)
    surrogate = fit_surrogate(problem, train, val, TrainConfig(epochs=20, batch_size=32), progress=False).model
    return problem, train, val, test, surrogate


def test_an_encoder_with_a_latent_output_round_trips_through_a_checkpoint(sheet_models, tmp_path):
    problem, train, val, test, surrogate = sheet_models
    config = TrainConfig(epochs=2, batch_size=32, architecture={"latent": 2})
    encoder = fit_encoder(problem, surrogate, train, val, config, progress=False).model
    space = encoder[-1].space
    assert isinstance(encoder[-1], LatentOutput) and space.explained_variance_ratio == pytest.approx(1.0, abs=1e-6)
    assert {"3.space.mean", "3.space.components", "3.space.explained_variance"} <= set(encoder.state_dict())
    record = {"train_config": config.to_dict(), "architecture": config.architecture}
    save_model(tmp_path / "enc", encoder, problem=problem, role="encoder", **record)
    loaded, _, meta = load_model(tmp_path / "enc", problem)
    assert meta["architecture"] == {"latent": 2}
    np.testing.assert_array_equal(predict(loaded, test.g), predict(encoder, test.g))
    assert loaded[-1].space.explained_variance_ratio == space.explained_variance_ratio


def test_a_latent_encoder_stays_on_the_data_where_a_full_one_exploits_the_surrogate(sheet_models):
    problem, train, val, test, surrogate = sheet_models
    true, judged, off = {}, {}, {}
    for name, architecture in (("full", {}), ("latent", {"latent": 2})):
        config = TrainConfig(epochs=30, batch_size=32, architecture=architecture)
        encoder = fit_encoder(problem, surrogate, train, val, config, progress=False).model
        theta = predict(encoder, test.g)
        true[name] = float(((problem.simulate(theta) - test.g) ** 2).sum(1).mean())
        judged[name] = float(((predict(surrogate, theta) - test.g) ** 2).sum(1).mean())
        off[name] = float(plane_coordinates(theta)[1].max())
    print(f"true cost {true}, surrogate cost {judged}, largest squared distance off the plane {off}")
    assert off["latent"] < 1e-8  # the decoder cannot leave the data's plane
    # the full encoder is judged as well by the surrogate but leaves the plane and misses by far
    assert judged["full"] < 2 * judged["latent"] and off["full"] > 0.1
    assert true["latent"] < true["full"] / 100


@pytest.mark.parametrize("optimize", [direct_optimize, direct_optimize_batched])
def test_per_goal_optimization_runs_in_the_latent_space_through_reparameterized(sheet_models, optimize):
    problem, _, _, test, surrogate = sheet_models
    latent = LatentSheet()
    goals = test.g[:6]
    results = {name: optimize(p, surrogate, goals, maxiter=40) for name, p in (("sheet", problem), ("latent", latent))}
    full, inside = results["sheet"], results["latent"]
    assert inside.theta.shape == full.theta.shape == (6, *MEAN.shape)
    assert plane_coordinates(inside.theta)[1].max() < 1e-12
    assert plane_coordinates(full.theta)[1].max() > 1e-3
    cost = {name: ((problem.simulate(r.theta) - goals) ** 2).sum(1) for name, r in results.items()}
    print(f"true cost per goal {cost}")
    assert np.all(cost["latent"] < cost["sheet"])


def _decoder(trust=2.0, sharpness=5.0, seed=0):
    designs, _, _ = on_subspace(40, (4, 6), 3, seed=seed)
    torch.manual_seed(seed)
    space = PCADesignSpace.fit(designs, k=3, dtype=torch.float64)
    goals = np.random.default_rng(seed).uniform(size=(40, 2))
    return LatentDecoder(2, space, (16,), goals=goals, trust=trust, sharpness=sharpness).double(), space


def test_latent_decoder_stays_within_its_trust_of_the_data_and_scales_its_logits():
    decoder, space = _decoder(trust=2.0, sharpness=5.0)
    g = torch.as_tensor(np.random.default_rng(1).normal(scale=1e3, size=(64, 2)))  # far outside the goals
    with torch.no_grad():
        z = decoder.latent(g)
        logits = decoder.logits(g)
    spread = space.explained_variance.sqrt()
    assert bool((z.abs() <= 2.0 * spread * (1 + 1e-12)).all())
    assert float(z.abs().max() / (2.0 * spread.max())) > 0.9  # the bound is reached, not merely obeyed
    torch.testing.assert_close(logits, 5.0 * (space.decode(z) - 0.5))
    torch.testing.assert_close(decoder(g), torch.sigmoid(logits))
    with pytest.raises(ValueError, match="trust and sharpness must be positive"):
        LatentDecoder(2, space, (16,), trust=0.0)


def test_latent_decoder_gradient_and_budget():
    decoder, _ = _decoder()
    g = torch.as_tensor(np.random.default_rng(2).uniform(size=(3, 2)))
    params = dict(decoder.named_parameters())
    name = next(iter(params))  # the first layer's weights: the gradient crosses every layer after it

    def logits(w):
        return torch.func.functional_call(decoder, {**params, name: w}, (g,))

    assert torch.autograd.gradcheck(logits, (params[name].detach().clone().requires_grad_(),))
    budget = torch.tensor([0.2, 0.5, 0.7], dtype=torch.float64)
    designs = BudgetedDecoder(decoder, 0)(torch.cat([budget[:, None], g[:, 1:]], dim=1))
    torch.testing.assert_close(designs.flatten(1).mean(1), budget)

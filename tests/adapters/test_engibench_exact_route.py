"""Beams2D's exact-gradient route, checked against EngiBench itself: the kept-pattern solver's
compliance, the cone filter against EngiBench's filter matrix, the optimizer's update continued
from raw densities against ``optimize``, and the budgeted encoder (its exact volume, its
checkpoint, and in a latent design space; the budget's own tests are in tests/test_budget.py)."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

pytest.importorskip("engibench.problems.beams2d.v1")

from amorsyn.adapters.engibench import beams2d_fem, beams2d_oc  # noqa: E402
from amorsyn.adapters.engibench.beams2d_solver import solver  # noqa: E402
from amorsyn.adapters.engibench.problem import Beams2D  # noqa: E402
from amorsyn.errors import ProblemError  # noqa: E402
from amorsyn.nn.budget import BudgetedDecoder, cone_filter  # noqa: E402
from amorsyn.nn.latent import LatentDecoder  # noqa: E402
from amorsyn.store.checkpoints import load_model, save_model  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def beams():
    return Beams2D(max_iter=3, history_stride=1)


def _flat(image: np.ndarray) -> np.ndarray:
    from engibench.problems.beams2d.backend import image_to_design

    return image_to_design(image)  # EngiBench's element order: column-major


def test_kept_pattern_solver_gives_engibench_compliance_and_gradient(beams):
    rng = np.random.default_rng(0)
    config = beams.engine.simulate_config
    for forcedist in (0.0, 0.37, 1.0):
        design = rng.uniform(0.1, 1.0, (50, 100))  # the matrix is ill-conditioned near Emin = 1e-9
        c_ref, dc_ref = beams2d_fem.compliance_and_gradient(design, forcedist, config)
        c, dc = beams2d_fem.fast_compliance_and_gradient(design, forcedist, config)
        assert c == pytest.approx(c_ref, rel=1e-10)
        np.testing.assert_allclose(dc, dc_ref, rtol=1e-8, atol=1e-12 * np.abs(dc_ref).max())


def test_kept_pattern_gradient_converges_at_second_order():
    fem = solver(100, 50)
    x = np.random.default_rng(1).uniform(0.2, 0.9, 5000)
    direction = np.random.default_rng(2).standard_normal(5000)
    c, dc = fem.compliance_and_gradient(x, 0.5)
    slope = dc @ direction
    errors = []
    for h in (1e-3, 5e-4):
        central = (fem.solve(x + h * direction, 0.5)[0] - fem.solve(x - h * direction, 0.5)[0]) / (2 * h)
        errors.append(abs(central - slope))
    assert errors[1] < errors[0] / 3  # second order: halving h quarters the error
    assert errors[1] < 1e-5 * abs(slope)


def test_cone_filter_is_engibench_filter_matrix():
    x = torch.rand(2, 50, 100, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    radii = torch.tensor([1.5, 3.2], dtype=torch.float64)
    y = cone_filter(x, radii)
    for i, r in enumerate(radii.tolist()):
        expected = beams2d_oc.filtered(_flat(x[i].numpy()), 100, 50, r).reshape(100, 50).T
        np.testing.assert_allclose(y[i].numpy(), expected, rtol=0, atol=1e-14)


def test_the_update_from_its_own_start_is_engibench_optimize(beams):
    condition = np.array([0.35, 2.5, 0.3, 0.0])
    start = np.full(5000, 0.35)
    for iterations in (1, 4):
        design, history = beams.optimize_one(condition, max_iter=iterations)
        _, x_phys, compliances = beams2d_oc.iterate(
            start, start, {"volfrac": 0.35, "rmin": 2.5, "forcedist": 0.3}, iterations
        )
        assert len(compliances) == len(history) == iterations
        np.testing.assert_allclose(x_phys.reshape(100, 50).T, design, rtol=0, atol=1e-9)
        np.testing.assert_allclose(compliances, [s.obj_values[0] for s in history], rtol=1e-10)
    # optimize with max_iter K returns the design its history records at step K of a longer run
    _, long_history = beams.optimize_one(condition, max_iter=5)
    design4, _ = beams.optimize_one(condition, max_iter=4)
    np.testing.assert_array_equal(beams.history_design(long_history[4]), design4)


def test_budgeted_encoder_holds_the_volume_and_survives_its_checkpoint(beams, tmp_path):
    g = np.array([[0.2, 1.6, 0.1, 0.0], [0.45, 3.9, 0.9, 0.0]])
    arch = {"budget": "volfrac", "filter_by": "rmin"}
    encoder = beams.make_encoder(None, **arch)
    assert isinstance(encoder, BudgetedDecoder)
    with torch.no_grad():
        designs = encoder(torch.as_tensor(g, dtype=torch.float32)).double().numpy()
        raw = encoder.raw(torch.as_tensor(g, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(designs.reshape(2, -1).mean(1), g[:, 0], atol=1e-5)
    assert not beams.violations(designs, g).any()
    for i in range(2):  # the design is EngiBench's filter of the raw densities, at the goal's rmin
        expected = beams2d_oc.filtered(_flat(raw[i]), 100, 50, g[i, 1]).reshape(100, 50).T
        np.testing.assert_allclose(designs[i], expected, atol=1e-6)
    save_model(tmp_path, encoder, problem=beams, role="encoder", train_config={}, architecture=arch)
    loaded, _, _ = load_model(tmp_path / "model.pt", beams)
    with torch.no_grad():
        np.testing.assert_array_equal(
            loaded(torch.as_tensor(g, dtype=torch.float32)).numpy(), designs.astype(np.float32)
        )
    with pytest.raises(ProblemError, match="budget must name a condition"):
        beams.make_encoder(None, budget="mass")


def test_latent_budgeted_encoder_decodes_the_data_space_and_survives_its_checkpoint(beams, tmp_path):
    rng = np.random.default_rng(0)
    g = np.column_stack([rng.uniform(0.15, 0.5, 12), rng.uniform(1.5, 4, 12), rng.uniform(0, 1, 12), np.zeros(12)])
    data = SimpleNamespace(theta=rng.uniform(size=(12, 50, 100)), g=g)
    arch = {"budget": "volfrac", "filter_by": "rmin", "latent": 5, "features": "load"}
    torch.manual_seed(0)
    encoder = beams.make_encoder(data, **arch)
    decoder = encoder.decoder
    assert isinstance(decoder, LatentDecoder) and decoder.space.k == 5
    x = torch.as_tensor(g, dtype=torch.float32)
    with torch.no_grad():
        designs = encoder(x).numpy()
        centred = decoder.space.decode(decoder.latent(x)).reshape(12, -1) - decoder.space.mean
    np.testing.assert_allclose(designs.reshape(12, -1).mean(1), g[:, 0], atol=1e-5)
    # what the decoder thresholds lies in the span of the data's first five directions
    basis = decoder.space.components
    torch.testing.assert_close(centred @ basis.T @ basis, centred, atol=1e-5, rtol=0)
    save_model(tmp_path, encoder, problem=beams, role="encoder", train_config={}, architecture=arch)
    loaded, _, _ = load_model(tmp_path / "model.pt", beams)
    with torch.no_grad():
        np.testing.assert_array_equal(loaded(x).numpy(), designs)
    with pytest.raises(ProblemError, match="latent design space needs a budget"):
        beams.make_encoder(data, latent=5)
    with pytest.raises(ProblemError, match="whole number of directions"):
        beams.make_encoder(data, budget="volfrac", latent=2.5)

"""The EngiBench adapter on Beams2D: the contract, the true simulator against EngiBench's own, the
optimizer's history as data, the volume constraint in the cost against check_constraints, the
registry, and the smoke preset end to end."""

import json
import pickle

import numpy as np
import pytest
import torch

pytest.importorskip("engibench.problems.beams2d.v0")

from amorsyn.adapters.engibench import ADAPTED  # noqa: E402
from amorsyn.adapters.engibench.problem import Beams2D  # noqa: E402
from amorsyn.cli import main  # noqa: E402
from amorsyn.registry import make_problem, problem_reference, problem_references  # noqa: E402
from amorsyn.testing import check_problem  # noqa: E402

torch.set_num_threads(1)
CONDITIONS = np.array([[0.3, 2.0, 0.4, 0.0]])


@pytest.fixture(scope="module")
def beams():
    return Beams2D(max_iter=3, history_stride=1)


def test_contract(beams):
    check_problem(beams, n=2)
    assert beams.design_shape == (50, 100) and beams.goal_shape == (4,) and beams.condition_dim == 4
    assert beams.condition_names == ("volfrac", "rmin", "forcedist", "overhang_constraint")


def test_history_samples_are_true_samples_and_match_engibench(beams):
    from engibench.problems.beams2d.v0 import Beams2D as Engine

    theta, u, c = beams.simulated_samples(3, np.random.default_rng(3))  # one run of 3 iterations
    assert theta.shape == (3, 50, 100) and u.shape == (3, 1) and c.shape == (3, 4)
    assert np.all(c == c[0]) and 0.15 <= c[0, 0] <= 0.5  # one run: one condition, in the range
    assert np.all(np.diff(u[:, 0]) < 0)  # the optimizer lowers the compliance step by step
    np.testing.assert_allclose(beams.simulate(theta, c), u, rtol=1e-9)
    engine = Engine(seed=0)
    config = beams.engine_config(c[0])
    assert config["overhang_constraint"] is False and isinstance(config["volfrac"], float)
    np.testing.assert_allclose(engine.simulate(theta[-1], config=config), u[-1], rtol=1e-9)


def test_volume_penalty_and_violations_agree_with_check_constraints(beams):
    g = torch.as_tensor(np.repeat(CONDITIONS, 3, axis=0))
    theta = torch.stack([torch.full((50, 100), v, dtype=torch.float64) for v in (0.3, 0.304, 0.33)])
    penalty = beams.constraint_penalty(theta, g).numpy()
    assert penalty[0] == 0 and penalty[1] == 0 and penalty[2] == pytest.approx((0.03 - 0.005) ** 2)
    np.testing.assert_array_equal(beams.violations(theta.numpy(), g.numpy()), [False, False, True])
    assert beams.succeeded(theta.numpy(), np.ones((3, 1)), g.numpy()).tolist() == [True, True, False]


def test_registry_lists_it_and_it_travels_to_workers(beams, capsys):
    assert problem_references()["engibench:beams2d"] == "amorsyn.adapters.engibench.problem:Beams2D"
    assert problem_reference(beams) == "engibench:beams2d"
    assert make_problem("engibench:beams2d", **beams.options).config() == beams.config()
    copy = pickle.loads(pickle.dumps(beams))  # the engine stays behind: rebuilt where it is used
    assert copy.config() == beams.config() and copy._engine is None
    assert main(["problems"]) == 0
    assert "engibench:beams2d" in capsys.readouterr().out
    card = ADAPTED["engibench:beams2d"]  # what `amorsyn problems` shows without importing it
    assert card["summary"] == (Beams2D.__doc__ or "").strip().splitlines()[0]
    assert tuple(card["presets"]) == tuple(Beams2D.presets) and tuple(card["simulators"]) == Beams2D.simulators


def test_smoke_preset_reproduces(tmp_path):
    out = tmp_path / "run"
    assert main(["reproduce", "engibench:beams2d", "--preset", "smoke", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    text = json.dumps(results)
    for method in ("encoder", "direct-learning", "nearest-neighbour"):
        assert f'"{method}"' in text
    assert "violation_rate" in text and (out / "results.md").is_file()


def test_simulate_is_engibench_simulate_to_the_last_bit(beams):
    from engibench.problems.beams2d.v0 import Beams2D as Engine

    rng = np.random.default_rng(5)
    c = beams.sample_conditions(6, rng)
    c[0, 2], c[1, 2] = 0.0, 1.0  # the load at either end of the top edge
    theta = rng.random((6, 50, 100))
    theta[2] = 0.0  # void: compliance 1/E_min scale, as EngiBench gives it
    mine = beams.simulate(theta, c)
    for d, ci, u in zip(theta, c, mine, strict=True):
        engine = Engine(seed=0)
        assert engine.simulate(d, config=beams.engine_config(ci))[0] == u[0]


def test_true_gradient_is_the_adjoint_and_converges_as_central_differences_do(beams):
    realize = beams.true_realization_model()
    rng = np.random.default_rng(6)
    theta = torch.tensor(0.2 + 0.6 * rng.random((1, 50, 100)), requires_grad=True)
    c = torch.as_tensor(CONDITIONS)
    u = realize(theta, c)
    assert u.item() == beams.simulate(theta.detach().numpy(), CONDITIONS)[0, 0]
    (grad,) = torch.autograd.grad(u.sum(), theta)
    direction = torch.as_tensor(rng.standard_normal((1, 50, 100)))
    exact = float((grad * direction).sum())
    errors = []
    for h in (1e-2, 1e-3):
        with torch.no_grad():
            fd = (realize(theta + h * direction, c) - realize(theta - h * direction, c)).item() / (2 * h)
        errors.append(abs(fd - exact) / abs(exact))
    assert errors[1] < 1e-4 and errors[1] < errors[0] / 50  # second order: 100x per decade of h
    # outside [0, 1] the design is clipped, as evaluation clips it, and the clipped pixels get no gradient
    outside = theta.detach().clone()
    outside[0, 0, 0] = 1.5
    outside.requires_grad_(True)
    (g2,) = torch.autograd.grad(realize(outside, c).sum(), outside)
    assert (
        g2[0, 0, 0] == 0
        and realize(outside, c).item() == beams.simulate(outside.detach().clamp(0, 1).numpy(), CONDITIONS)[0, 0]
    )


def test_the_surrogate_is_fitted_on_log_compliance(beams):
    u = torch.tensor([[10.0], [1e6]])
    np.testing.assert_allclose(beams.surrogate_space(u).numpy(), np.log([[10.0], [1e6]]))


def test_the_encoders_density_filter_is_engibenchs():
    from engibench.problems.beams2d.backend import design_to_image, h_mat, image_to_design

    from amorsyn.convnets import density_filter_kernel, density_filtered

    for radius in (1.5, 2.0, 3.2):
        H = h_mat(100, 50, radius)
        x = np.random.default_rng(1).random((50, 100))
        reference = design_to_image((H @ image_to_design(x)) / np.asarray(H.sum(1)).ravel(), 100, 50)
        ours = density_filtered(torch.as_tensor(x[None]), density_filter_kernel(radius).double())[0].numpy()
        np.testing.assert_allclose(ours, reference, atol=1e-6)


def test_warm_started_optimizer_counts_its_solves_and_keeps_the_volume(beams, monkeypatch):
    import engibench.problems.beams2d.v0 as v0

    solves = [0]
    solve = v0.calc_sensitivity

    def counted(*args, **kwargs):
        solves[0] += 1
        return solve(*args, **kwargs)

    monkeypatch.setattr(v0, "calc_sensitivity", counted)
    goals = np.array([[0.3, 2.0, 0.4, 0.0], [0.25, 3.0, 0.9, 0.0]])
    start = np.clip(np.random.default_rng(0).normal(0.3, 0.2, (2, 50, 100)), 0, 1)
    designs, used = beams.warm_optimized(start, goals, simulations=4)
    assert solves[0] == used.sum() and np.all(used <= 4) and np.all(used >= 2)
    assert designs.shape == start.shape and not beams.violations(designs, goals).any()
    u_start, u_end = beams.simulate(start, goals)[:, 0], beams.simulate(designs, goals)[:, 0]
    assert np.all(u_end < u_start)  # three optimality-criteria steps stiffen a noisy start
    with pytest.raises(Exception, match="at least 2 simulations"):
        beams.warm_optimized(start, goals, simulations=1)

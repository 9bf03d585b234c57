"""The EngiBench adapter on Beams2D: the contract, the true simulator against EngiBench's own, the
optimizer's history as data, the volume constraint in the cost against check_constraints, the
registry, the smoke preset end to end, and what EngiBench's v1 changes over v0 (warm starts)."""

import json
import pickle

import numpy as np
import pytest
import torch

pytest.importorskip("engibench.problems.beams2d.v1")

from amorsyn.adapters.engibench import ADAPTED  # noqa: E402
from amorsyn.adapters.engibench.problem import Beams2D, Beams2DV0  # noqa: E402
from amorsyn.cli.main import main  # noqa: E402
from amorsyn.problem.protocols import surrogate_space
from amorsyn.problem.registry import make_problem, problem_reference, problem_references  # noqa: E402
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
    from engibench.problems.beams2d.v1 import Beams2D as Engine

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
    for version in (Beams2D, Beams2DV0):  # what `amorsyn problems` shows without importing them
        card = ADAPTED[version.name]
        assert card["reference"] == f"{version.__module__}:{version.__qualname__}"
        assert card["summary"] == (version.__doc__ or "").strip().splitlines()[0]
        assert tuple(card["presets"]) == tuple(version.presets) and tuple(card["simulators"]) == version.simulators
        assert card["module_file"] == f"problems/beams2d/v{version().engine.version}.py"


def test_the_default_is_v1_and_v0_is_selectable():
    from engibench.problems.beams2d import Beams2D as EngiBenchDefault

    assert make_problem("engibench:beams2d").engine.version == 1 == EngiBenchDefault.version
    v0 = make_problem("engibench:beams2d-v0", max_iter=3)
    assert v0.engine.version == 0 and type(v0) is Beams2DV0 and problem_reference(v0) == "engibench:beams2d-v0"
    assert "engibench:beams2d-v0" in problem_references()


def test_smoke_preset_reproduces(tmp_path):
    out = tmp_path / "run"
    assert main(["reproduce", "engibench:beams2d", "--preset", "smoke", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    text = json.dumps(results)
    for method in ("encoder", "direct-learning", "nearest-neighbour"):
        assert f'"{method}"' in text
    assert "violation_rate" in text and (out / "results.md").is_file()
    methods = results["methods"]  # the exploitation ratio beside the rows made through the surrogate
    assert "exploitation" in methods["encoder"] and "exploitation" in methods["direct-optimization"]
    assert "exploitation" not in methods["direct-learning"] and "exploitation" not in methods["nearest-neighbour"]
    assert "| exploitation ratio |" in (out / "results.md").read_text()


def test_simulate_is_engibench_simulate_to_the_last_bit(beams):
    from engibench.problems.beams2d.v1 import Beams2D as Engine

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
    # the gradients' compliance is the kept-pattern solver's: EngiBench's matrix, its own rounding
    assert u.item() == pytest.approx(beams.simulate(theta.detach().numpy(), CONDITIONS)[0, 0], rel=1e-10)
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
    assert g2[0, 0, 0] == 0 and realize(outside, c).item() == pytest.approx(
        beams.simulate(outside.detach().clamp(0, 1).numpy(), CONDITIONS)[0, 0], rel=1e-10
    )


def test_the_surrogate_is_fitted_on_log_compliance(beams):
    u = torch.tensor([[10.0], [1e6]])
    np.testing.assert_allclose(surrogate_space(beams)(u).numpy(), np.log([[10.0], [1e6]]))


def test_the_encoders_density_filter_is_engibenchs():
    from engibench.problems.beams2d.backend import design_to_image, h_mat, image_to_design

    from amorsyn.nn.convnets import density_filter_kernel, density_filtered

    for radius in (1.5, 2.0, 3.2):
        H = h_mat(100, 50, radius)
        x = np.random.default_rng(1).random((50, 100))
        reference = design_to_image((H @ image_to_design(x)) / np.asarray(H.sum(1)).ravel(), 100, 50)
        ours = density_filtered(torch.as_tensor(x[None]), density_filter_kernel(radius).double())[0].numpy()
        np.testing.assert_allclose(ours, reference, atol=1e-6)


@pytest.mark.parametrize("version", [Beams2D, Beams2DV0], ids=["v1", "v0"])
def test_warm_started_optimizer_counts_its_solves_and_keeps_the_volume(version, monkeypatch):
    import importlib

    beams = version(max_iter=3, history_stride=1)
    engine_module = importlib.import_module(beams.engine_reference.partition(":")[0])
    solves = [0]
    solve = engine_module.calc_sensitivity

    def counted(*args, **kwargs):
        solves[0] += 1
        return solve(*args, **kwargs)

    monkeypatch.setattr(engine_module, "calc_sensitivity", counted)
    goals = np.array([[0.3, 2.0, 0.4, 0.0], [0.25, 3.0, 0.9, 0.0]])
    start = np.clip(np.random.default_rng(0).normal(0.3, 0.2, (2, 50, 100)), 0, 1)
    designs, used = beams.warm_optimized(start, goals, simulations=4)
    assert solves[0] == used.sum() and np.all(used <= 4) and np.all(used >= 2)
    assert designs.shape == start.shape and not beams.violations(designs, goals).any()
    u_start, u_end = beams.simulate(start, goals)[:, 0], beams.simulate(designs, goals)[:, 0]
    assert np.all(u_end < u_start)  # optimality-criteria steps stiffen a noisy start
    least = beams.warm_start_solves + 1
    with pytest.raises(Exception, match=f"at least {least} simulation"):
        beams.warm_optimized(start, goals, simulations=least - 1)


def test_v1_regrows_a_void_under_the_load_that_v0_keeps_at_zero():
    """The one thing v1 changes: its warm start mixes 1e-4 of the volume fraction into the start, so
    the optimality-criteria update (multiplicative: x times a factor) can regrow a density at 0.
    A start with a void under the load (compliance about 5e9) stays there under v0's update."""
    goals = np.array([[0.3, 2.0, 0.0, 0.0]])  # the load at the top-left corner
    start = np.full((1, 50, 100), 0.3)
    start[0, :8, :8] = 0.0
    start[0, start[0] > 0] = 0.3 * 5000 / (5000 - 64)  # the volume fraction kept
    u_start = Beams2D().simulate(start, goals)[0, 0]
    result = {}
    for version in (Beams2D, Beams2DV0):
        beams = version()
        designs, used = beams.warm_optimized(start, goals, simulations=4)
        assert used[0] == 4
        result[version.name] = (designs[0, :5, :5], beams.simulate(designs, goals)[0, 0])
    void_v0, u_v0 = result["engibench:beams2d-v0"]
    void_v1, u_v1 = result["engibench:beams2d"]
    # farther than the filter radius from the void's edge, v0's filtered densities stay exactly 0
    assert np.all(void_v0 == 0) and u_v0 > 0.9 * u_start > 1e9
    assert void_v1.max() > 0.5 and u_v1 < 1e-5 * u_start  # v1 fills the void: the beam carries the load
    # from its own uniform start the two are the same optimizer: the data do not change
    v0, v1 = Beams2DV0(max_iter=3), Beams2D(max_iter=3)
    np.testing.assert_array_equal(v0.optimize_one(goals[0])[0], v1.optimize_one(goals[0])[0])


def test_the_encoder_can_filter_and_project_its_designs_and_comes_back_from_its_file(beams, tmp_path):
    from amorsyn.nn.projection import FilteredProjection
    from amorsyn.store.checkpoints import load_model, save_model

    architecture = {"filter_radius": 2.0, "projection_beta": [1.0, 64.0]}
    encoder = beams.make_encoder(None, **architecture)
    assert isinstance(encoder, FilteredProjection) and encoder.radius == 2.0
    encoder.start_epoch(9, 10)  # trained to the end of its continuation
    goals = torch.as_tensor(np.repeat(CONDITIONS, 2, axis=0), dtype=torch.float32)
    with torch.no_grad():
        designs = encoder(goals)
    assert designs.shape == (2, 50, 100) and designs.min() >= 0 and designs.max() <= 1
    save_model(tmp_path / "e", encoder, problem=beams, role="encoder", train_config={}, architecture=architecture)
    again = load_model(tmp_path / "e" / "model.pt", beams)[0]
    assert again.beta.item() == 64.0
    with torch.no_grad():
        assert torch.equal(again(goals), designs)

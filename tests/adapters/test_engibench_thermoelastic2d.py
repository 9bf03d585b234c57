"""The EngiBench adapter on ThermoElastic2D: the contract, the true simulator against EngiBench's
own, the optimizer's runs as data, the volume penalty and the judge's constraints, condition
errors on every way in, the registry, and the smoke preset end to end."""

import json
import pickle

import numpy as np
import pytest
import torch

pytest.importorskip("engibench.problems.thermoelastic2d.v0")

from amorsyn.adapters.engibench import ADAPTED  # noqa: E402
from amorsyn.adapters.engibench.thermoelastic2d import ThermoElastic2D  # noqa: E402
from amorsyn.cli.main import main  # noqa: E402
from amorsyn.errors import ProblemError  # noqa: E402
from amorsyn.problem.registry import make_problem, problem_reference, problem_references  # noqa: E402
from amorsyn.testing import check_problem  # noqa: E402

torch.set_num_threads(1)
CONDITION = np.array([0.3, 1.1, 0.6])  # volfrac, rmin, weight


@pytest.fixture(scope="module")
def plate():
    return ThermoElastic2D(max_iter=3, history_stride=1)


@pytest.fixture(scope="module")
def engine():
    from engibench.problems.thermoelastic2d.v0 import ThermoElastic2D as Engine

    return Engine(seed=0)


def test_contract(plate):
    check_problem(plate, n=2)
    assert plate.design_shape == (64, 64) and plate.goal_shape == (3,) and plate.realization_shape == (2,)
    assert plate.condition_names == ("volfrac", "rmin", "weight")  # the load and support maps are no goal
    low, high = plate.design_bounds()
    assert np.all(low == 1e-3) and np.all(high == 1.0)
    drawn = plate.sample_conditions(200, np.random.default_rng(0))
    assert drawn[:, 0].min() >= 0.2 and drawn[:, 0].max() <= 0.4 and np.all(drawn[:, 1] == 1.1)
    assert drawn[:, 2].min() < 0.05 and drawn[:, 2].max() > 0.95


def test_simulate_is_engibench_simulate(plate, engine):
    rng = np.random.default_rng(1)
    theta = np.stack([rng.uniform(1e-3, 1.0, (64, 64)), np.full((64, 64), 0.3), rng.uniform(0.2, 0.5, (64, 64))])
    goals = np.array([CONDITION, [0.25, 1.1, 0.0], [0.35, 1.1, 1.0]])
    u = plate.simulate(theta, goals)
    for design, g, row in zip(theta, goals, u, strict=True):
        own = engine.simulate(design, config=plate.engine_config(g))
        np.testing.assert_array_equal(row, own[:2])
        assert plate.volume_error(design[None], g[None])[0] == own[2]
    assert u[1, 0] != u[2, 0] and np.all(u > 0)
    # the weight changes the structural load (the thermal strain enters it), not the thermal compliance
    at = plate.simulate(np.repeat(theta[:1], 2, axis=0), np.array([[0.3, 1.1, 0.0], [0.3, 1.1, 1.0]]))
    assert at[0, 1] == at[1, 1] and at[0, 0] != at[1, 0]


def test_optimizer_runs_are_true_samples(plate, engine):
    theta, u, c = plate.simulated_samples(3, np.random.default_rng(3))  # one run of exactly 3 iterations
    assert theta.shape == (3, 64, 64) and u.shape == (3, 2) and np.all(c == c[0])
    np.testing.assert_allclose(theta[0], c[0, 0])  # it starts from the volume fraction everywhere
    assert np.all(np.diff(plate.objective(u, c)) < 0)  # the optimizer lowers its objective step by step
    np.testing.assert_array_equal(plate.simulate(theta, c), u)  # each step's objectives are its design's
    np.testing.assert_array_equal(engine.simulate(theta[-1], config=plate.engine_config(c[0]))[:2], u[-1])


def test_the_warm_started_optimizer_starts_at_the_design_and_counts_its_solves(plate):
    start = np.full((1, 64, 64), 0.3)
    start[0, :, :10] = 0.9
    design, history = plate.optimize_one(CONDITION, start=start[0], max_iter=4)
    assert len(history) == 4 and np.array_equal(history[0].design, start[0])
    assert not np.array_equal(design, start[0])
    theta, used = plate.warm_optimized(start, CONDITION[None], 2)
    assert used.tolist() == [2.0] and theta.shape == (1, 64, 64)
    with pytest.raises(ProblemError, match="at least 1 iteration"):
        plate.optimize_one(CONDITION, max_iter=0)


def test_volume_penalty_and_violations(plate):
    g = np.repeat(CONDITION[None], 4, axis=0)
    theta = np.stack([np.full((64, 64), v) for v in (0.3, 0.304, 0.33, 0.3)])
    theta[3, 0, 0] = 1.5  # outside EngiBench's design space
    penalty = plate.constraint_penalty(torch.as_tensor(theta[:3]), torch.as_tensor(g[:3])).numpy()
    assert penalty[0] == 0 and penalty[1] == 0 and penalty[2] == pytest.approx((0.03 - 0.005) ** 2)
    np.testing.assert_array_equal(plate.violations(theta, g), [False, False, True, True])
    assert plate.check_constraints(theta[3], CONDITION) == ["design ∉ design_space"]
    assert plate.check_constraints(theta[0], CONDITION) == []
    # rmin past the plate: EngiBench's Config's rmin_bound (its check_constraints' TypeError in 0.2.0)
    # and its Conditions' warning
    too_wide = plate.check_constraints(theta[0], np.array([0.3, 70.0, 0.5]))
    assert too_wide == ["Conditions.rmin: 70.0 ∉ [0.0, 3.0]", "Params.rmin: 70.0 ∉ (0, max(nelx, nely)]"]
    u = plate.simulate(theta[:3], g[:3])
    assert plate.succeeded(theta[:3], u, g[:3]).tolist() == [True, True, False]


def test_the_cost_is_the_log_of_the_optimizers_weighted_objective(plate):
    u = torch.tensor([[100.0, 10.0], [100.0, 10.0]], dtype=torch.float64)
    g = torch.tensor([[0.3, 1.1, 0.0], [0.3, 1.1, 0.25]], dtype=torch.float64)
    theta = torch.full((2, 64, 64), 0.3, dtype=torch.float64)
    cost = plate.goal_cost(theta, u, g).numpy()
    np.testing.assert_allclose(cost, np.log([10.0, 0.25 * 100 + 0.75 * 10]))
    assert plate.initial_design(g).shape == (2, 64, 64) and torch.all(plate.initial_design(g) == 0.3)


def test_conditions_outside_engibench_bounds_are_one_line_errors(plate, tmp_path, capsys):
    bad = np.array([CONDITION, [1.5, 1.1, 0.5]])
    assert plate.condition_errors(bad) == ["", "Conditions.volfrac: 1.5 ∉ [0.0, 1.0]"]
    with pytest.raises(ProblemError, match=r"1 of 2 goals have conditions outside .*volfrac: 1.5"):
        plate.check_goals(bad)
    np.save(tmp_path / "g.npy", bad)
    np.save(tmp_path / "t.npy", np.full((2, 64, 64), 0.3))
    argv = ["simulate", "engibench:thermoelastic2d", "--designs", str(tmp_path / "t.npy")]
    assert main([*argv, "--goals", str(tmp_path / "g.npy"), "--out", str(tmp_path / "u.npy")]) == 2
    err = capsys.readouterr().err.strip()
    assert "volfrac: 1.5" in err and len(err.splitlines()) == 1 and not (tmp_path / "u.npy").exists()
    with pytest.raises(ProblemError, match="has no conditions"):
        ThermoElastic2D(condition_ranges={"forcedist": (0, 1)})


def test_registry_lists_it_and_it_travels_to_workers(plate, capsys):
    assert problem_references()["engibench:thermoelastic2d"] == (
        "amorsyn.adapters.engibench.thermoelastic2d:ThermoElastic2D"
    )
    assert problem_reference(plate) == "engibench:thermoelastic2d"
    assert make_problem("engibench:thermoelastic2d", **plate.options).config() == plate.config()
    copy = pickle.loads(pickle.dumps(plate))
    assert copy.config() == plate.config() and copy._engine is None
    assert main(["problems"]) == 0
    assert "engibench:thermoelastic2d" in capsys.readouterr().out
    card = ADAPTED[ThermoElastic2D.name]
    assert card["reference"] == f"{ThermoElastic2D.__module__}:{ThermoElastic2D.__qualname__}"
    assert card["summary"] == (ThermoElastic2D.__doc__ or "").strip().splitlines()[0]
    assert tuple(card["presets"]) == tuple(ThermoElastic2D.presets) and card["simulators"] == ()
    assert card["module_file"] == f"problems/thermoelastic2d/v{plate.engine.version}.py"


def test_smoke_preset_reproduces(tmp_path):
    out = tmp_path / "run"
    assert main(["reproduce", "engibench:thermoelastic2d", "--preset", "smoke", "--out", str(out)]) == 0
    methods = json.loads((out / "results.json").read_text())["methods"]
    for method in ("encoder", "direct-learning", "nearest-neighbour", "direct-optimization"):
        assert method in methods and "violation_rate" in json.dumps(methods[method])
    assert "exploitation" in methods["encoder"] and "exploitation" not in methods["nearest-neighbour"]
    assert (out / "results.md").is_file()

"""One invariant behind every verdict: it is computed from the true simulation of exactly the design
returned. Each rung of the verified ladder (alone and all together), each evaluation route and each
shipped problem is run, and every returned design is simulated again by a fresh problem: the
realization must be the one reported, bit for bit, and the verdict the one the success test gives.

Problems: a planar 3-link arm whose obstacle is a goal condition (tests/arm_problem.py, written as
a new user writes one, with true gradients and joint angles bounded at -pi/pi), a ramp whose
optimum sits on its upper bound, and the shipped soft robot and extruder path with their models.
"""

import numpy as np
import pytest
from torch import Tensor, nn

import amorsyn.data as data
from amorsyn.judge.evaluation import (
    candidates_method,
    evaluate,
    nearest_neighbour_method,
    network_method,
    optimization_method,
    per_goal_primary,
    score,
    true_optimization_method,
)
from amorsyn.judge.ladder import RUNGS, RungSettings
from amorsyn.judge.verify import synthesize_verified
from amorsyn.problem.base import AbstractProblem
from amorsyn.problem.protocols import evaluation_goals
from arm_problem import QUICK_RUNGS, ThreeLinkArm, reachable_goals, trained_models

N_GOALS = 200
RUNG_SETS = [(r,) for r in RUNGS] + [RUNGS]


def contradictions(problem: AbstractProblem, result, goals: np.ndarray, tolerance=None) -> dict[str, int]:
    """Re-simulate every returned design with a fresh problem: goals whose verdict or realization
    disagrees with what was reported."""
    fresh = type(problem)(**problem.config())
    u = data.simulate(fresh, result.theta.copy(), goals=goals)
    passed = fresh.succeeded(result.theta, u, goals, tolerance=tolerance)
    same_u = np.array([np.array_equal(a, b, equal_nan=True) for a, b in zip(u, result.u, strict=True)])
    return {
        "goals": len(goals),
        "passed": int(result.passed.sum()),
        "contradicted": int((passed != result.passed).sum()),
        "realization differs": int((~same_u).sum()),
    }


@pytest.fixture(scope="module")
def arm_models():
    return trained_models()


@pytest.mark.parametrize("rungs", RUNG_SETS, ids=["+".join(r) if len(r) < 5 else "every-rung" for r in RUNG_SETS])
def test_no_verdict_of_the_ladder_is_contradicted_on_the_arm(arm_models, rungs):
    problem, surrogate, heads, _, _ = arm_models
    goals = reachable_goals(N_GOALS)
    result = synthesize_verified(
        problem, heads, goals, surrogate=surrogate, rungs=rungs, budget_sims=6, settings=QUICK_RUNGS
    )
    table = contradictions(problem, result, goals)
    assert table["contradicted"] == 0 and table["realization differs"] == 0, table
    assert ((result.theta >= -np.pi) & (result.theta <= np.pi)).all()
    print(f"three-link-arm {'+'.join(rungs)}: {table}")
    if "true-optimization" in rungs:  # the test sees goals pass, not only goals fail
        assert table["passed"] > result.records[0].passed


class Ramp(AbstractProblem):
    """u = theta on [0, 1]; goals past 1 put the optimum on the upper bound, where BFGS steps out."""

    name = "ramp"
    design_shape = realization_shape = goal_shape = (1,)
    primary_metric = ("mean_abs_error", "min")
    success_tolerance = 0.05**2

    def sample(self, n, rng):
        return rng.uniform(0.0, 1.0, (n, 1))

    def simulate(self, theta):
        return np.asarray(theta, dtype=np.float64).copy()

    def goal(self, theta, u, rng):
        return np.asarray(u)

    def design_bounds(self):
        return np.zeros(1), np.ones(1)

    def true_realization_model(self):
        return lambda theta: theta

    def goal_cost(self, theta: Tensor, u: Tensor, g: Tensor) -> Tensor:
        return ((u - g) ** 2).sum(1)

    def metrics(self, theta, u, g):
        ok = self.simulated_rows(u)
        return {"mean_abs_error": float(np.abs(u[ok] - g[ok]).mean()) if ok.any() else float("nan")}

    def make_surrogate(self, data=None, **architecture) -> nn.Module:
        return nn.Identity()

    def make_encoder(self, data=None, **architecture) -> nn.Module:
        return nn.Identity()


@pytest.mark.parametrize("rungs", [("refine",), ("corrections",), ("direct-optimization",), ("true-optimization",)])
def test_an_optimum_on_a_bound_is_judged_where_it_is_clipped(rungs):
    # goals in [0.905, 1.295]: only those within 0.05 of the bound pass, at the bound itself
    problem, goals = Ramp(), np.linspace(0.905, 1.295, 40)[:, None]
    result = synthesize_verified(
        problem, lambda g: np.full_like(g, 0.5), goals, surrogate=nn.Identity(), rungs=rungs, budget_sims=8
    )
    table = contradictions(problem, result, goals)
    print(f"ramp {'+'.join(rungs)}: {table}")
    assert table["contradicted"] == 0 and table["realization differs"] == 0, table
    assert (result.theta <= 1.0).all() and result.passed.tolist() == (goals[:, 0] < 1.05).tolist()


def test_every_evaluation_route_scores_the_designs_it_returns(arm_models):
    problem, surrogate, heads, encoder, train = arm_models
    goals = reachable_goals(60, seed=11)
    routes = {
        "encoder": network_method(encoder),
        "candidates": candidates_method(problem, heads, surrogate),
        "direct-optimization": optimization_method(problem, surrogate, maxiter=20),
        "direct-optimization-batched": optimization_method(problem, surrogate, batched=True, maxiter=20),
        "true-optimization": true_optimization_method(problem, maxiter=20),
        "nearest-neighbour": nearest_neighbour_method(problem, train),
    }
    for name, method in routes.items():
        result = evaluate(problem, method, goals, timing_repeats=1)
        u = data.simulate(ThreeLinkArm(), result.theta.copy(), goals=goals)
        assert np.array_equal(u, result.u, equal_nan=True), name
        assert score(problem, result.theta, u, goals) == result.metrics, name
        assert np.array_equal(per_goal_primary(problem, result.theta, u, goals), result.primary, equal_nan=True)


@pytest.mark.parametrize(
    "model", ["soft-robot", "soft-robot-paper", "extruder-path-carbon-fiber", "extruder-path-kevlar"]
)
def test_no_verdict_is_contradicted_on_the_shipped_problems(model):
    from amorsyn.store.checkpoints import load_companion_surrogate, load_model
    from amorsyn.store.shipped import resolve_model
    from amorsyn.testing import sample_dataset

    path = resolve_model(model, model.split("-paper")[0])
    encoder, problem, _ = load_model(path)
    surrogate = load_companion_surrogate(path.parent, problem)
    goals = evaluation_goals(problem, sample_dataset(problem, 6, seed=3))[:6]
    settings = RungSettings(refine_steps=5, correction_steps=3, starts=2, optimize_steps=10, true_steps=5)
    result = synthesize_verified(problem, encoder, goals, surrogate=surrogate, budget_sims=4, settings=settings)
    table = contradictions(problem, result, goals)
    print(f"{model} every rung: {table}")
    assert table["contradicted"] == 0 and table["realization differs"] == 0, table


def test_the_designs_synthesize_verify_writes_pass_as_its_verdicts_say(arm_models, tmp_path, capsys):
    """The new user's command: ``synthesize --verify --rungs true-optimization`` on 200 arm goals;
    the written designs, simulated again, pass exactly where verdicts.json says they pass."""
    import json

    from amorsyn.cli.main import main
    from amorsyn.store.checkpoints import save_model

    problem, surrogate, _, encoder, _ = arm_models
    save_model(tmp_path / "enc", encoder, problem=problem, role="encoder", train_config={}, companion=surrogate)
    goals = reachable_goals(N_GOALS, seed=3)
    np.save(tmp_path / "g.npy", goals)
    argv = [
        "synthesize",
        "arm_problem:ThreeLinkArm",
        "--model",
        str(tmp_path / "enc"),
        "--goals",
        str(tmp_path / "g.npy"),
    ]
    main([*argv, "--out", str(tmp_path / "t.npy"), "--verify", "--rungs", "true-optimization", "--quiet"])
    capsys.readouterr()
    theta = np.load(tmp_path / "t.npy")
    verdicts = json.loads((tmp_path / "t.verdicts.json").read_text())
    claimed = np.array([g["verdict"] == "passed" for g in verdicts["goals"]])
    passed = ThreeLinkArm().succeeded(theta, ThreeLinkArm().simulate(theta, goals[:, 2:]), goals)
    assert claimed.sum() > 0 and (passed == claimed).all()

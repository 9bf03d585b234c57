"""Verified synthesis with the shipped models: how many goals pass at each rung, and what it costs.

    python benchmarks/verified_synthesis.py --problem soft-robot [--rungs LIST] [--budget-sims N]
    python benchmarks/verified_synthesis.py --problem ballistic
    python benchmarks/verified_synthesis.py --problem extruder-path [--budget-sims 50]

Every design is simulated by the true simulator and judged by the problem's success test; the
goals that fail climb the ladder (``amorsyn.judge.verify.synthesize_verified``). Prints the ladder's
summary table (goals passed at each rung, true simulations, cumulative seconds) and the figures
each problem is held to:

* soft-robot, the shipped model on the 1,000 test goals (the last 1,000 of `amorsyn generate
  soft-robot --n 40000 --seed 0`, with the paper's seed-0 obstacles): every goal passes (no vertex
  within 0.9 of the obstacle, the tip within 0.01 of the target), at most 5 true simulations and
  0.3 s per goal on average. Without ``--data`` the goals are rebuilt by simulating only the
  designs of the test rows (the dataset's shards are seeded by (seed, shard), so they are the same
  rows), and cached under ``--cache``;
* ballistic, an encoder and surrogate trained here with the quick preset (no model ships for the
  toy) on its 200 test goals: every reachable goal within 0.1 % of its distance, at most 3 true
  simulations per goal on average;
* extruder-path, the shipped carbon-fiber model on 12 turns of the square, star and H: the verified
  designs never worse than the encoder's (each goal's encoder design is laid once more for the
  comparison, outside the ladder's count), the H at most 0.0100 on average with at most 50 true
  simulations per path.

``--json FILE`` also writes the verdicts (``VerifiedSynthesis.to_dict``) there; ``--rungs`` with
``--n-goals N`` prices one rung on its own on the first N goals (the targets are then not the
point).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from amorsyn.judge.evaluation import network_method, per_goal_primary
from amorsyn.judge.verify import VerifiedSynthesis, synthesize_verified
from amorsyn.problem.protocols import evaluation_goals
from amorsyn.problem.registry import make_problem
from amorsyn.store.checkpoints import load_companion_surrogate, load_model
from amorsyn.store.shipped import resolve_model


def soft_robot_test_goals(problem, data: Path | None, cache: Path) -> np.ndarray:
    """The 1,000 test goals of the soft robot's 40,000-sample seed-0 dataset."""
    import amorsyn.data as datamod

    if data is not None:
        return evaluation_goals(problem, datamod.load(data).split((36000, 3000, 1000))[2])
    path = cache / "soft-robot-test-goals.npy"
    if path.is_file():
        return np.load(path)
    n, seed, first = 40000, 0, 39000
    size = datamod.default_shard_size(n)
    rows = []
    for k, count in enumerate(datamod.shard_sizes(n, size)):
        start = k * size
        if start + count > first:
            rows.append(problem.sample(count, datamod.shard_rng(seed, k, 0))[max(first - start, 0) :])
    theta = np.concatenate(rows)
    u = datamod.simulate(problem, theta)
    if not problem.simulated_rows(u).all():
        raise SystemExit("a test design failed to simulate: pass --data with the generated dataset instead")
    goals = evaluation_goals(problem, datamod.Dataset(theta, u, np.zeros((len(u), 4)), np.arange(first, n)))
    cache.mkdir(parents=True, exist_ok=True)
    datamod.atomic_save_npy(path, goals)
    return goals


def ballistic_networks(problem):
    """The quick preset's surrogate and encoder, trained on its seeded data; and its test goals."""
    from amorsyn.fit.train import fit_encoder, fit_surrogate
    from amorsyn.testing import sample_dataset

    preset = problem.presets["quick"]
    train, val, test = sample_dataset(problem, preset.n_samples, seed=0).split(preset.split)
    surrogate = fit_surrogate(problem, train, val, preset.surrogate, progress=False).model
    encoder = fit_encoder(problem, surrogate, train, val, preset.encoder, progress=False).model
    return encoder, surrogate, test.g


def report(name: str, result: VerifiedSynthesis, checks: list[tuple[str, bool]], wall: float) -> None:
    print(f"\n{name}: {len(result.passed)} goals, budget {result.budget_sims} true simulations per goal")
    print(result.table())
    print(f"wall time {wall:.1f} s; tails of the verified designs: {result.summary()['tails']}")
    for text, ok in checks:
        print(f"  {text}: {'yes' if ok else 'NO'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--problem", required=True, choices=("soft-robot", "ballistic", "extruder-path"))
    parser.add_argument("--rungs", help="escalation rungs, comma-separated (default: the problem's)")
    parser.add_argument("--budget-sims", type=int, help="true simulations per goal (default 20; extruder 50)")
    parser.add_argument("--data", type=Path, help="soft-robot: the generated 40,000-sample seed-0 dataset")
    parser.add_argument(
        "--cache",
        type=Path,
        default=Path.home() / ".cache" / "amorsyn-benchmarks",
        help="where rebuilt goals are kept (default ~/.cache/amorsyn-benchmarks)",
    )
    parser.add_argument("--json", type=Path, help="also write the verdicts to this file")
    parser.add_argument("--n-goals", type=int, help="only the first N goals (to price one rung on its own)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rungs = args.rungs.split(",") if args.rungs else None
    if args.problem == "ballistic":
        problem = make_problem("ballistic")
        encoder, surrogate, goals = ballistic_networks(problem)
        model = "the quick preset's networks, trained here"
    else:
        shipped = "soft-robot" if args.problem == "soft-robot" else "extruder-path-carbon-fiber"
        path = resolve_model(shipped, args.problem)
        problem = make_problem(args.problem)
        # the soft robot judged with the paper's cost (its encoder trained with a stronger barrier),
        # the extruder at its model's settings
        encoder, problem, _ = load_model(path, problem if args.problem == "soft-robot" else None)
        surrogate = load_companion_surrogate(path, problem)
        model = str(path)
        if args.problem == "soft-robot":
            goals = soft_robot_test_goals(problem, args.data, args.cache)
        else:
            from amorsyn.problems.extruder_path.polylines import shape_goals

            goals = shape_goals(problem.n_points, 12)
    goals = goals[: args.n_goals]
    budget = args.budget_sims or (50 if args.problem == "extruder-path" else 20)
    print(f"{args.problem}: model {model}")
    t0 = time.perf_counter()
    result = synthesize_verified(problem, encoder, goals, surrogate=surrogate, rungs=rungs, budget_sims=budget)
    wall = time.perf_counter() - t0
    s = result.summary()
    if args.problem == "soft-robot":
        checks = [
            (f"every goal passes ({s['passed']}/{s['goals']})", s["failed"] == 0),
            (f"mean true simulations per goal {s['mean_simulations']:.2f} <= 5", s["mean_simulations"] <= 5),
            (f"mean seconds per goal {s['mean_seconds']:.3f} <= 0.3", s["mean_seconds"] <= 0.3),
        ]
    elif args.problem == "ballistic":
        reachable = goals[:, 0] <= problem.max_distance
        checks = [
            (
                f"every reachable goal within 0.1 % ({int(result.passed[reachable].sum())}/{int(reachable.sum())})",
                bool(result.passed[reachable].all()),
            ),
            (f"mean true simulations per goal {s['mean_simulations']:.2f} <= 3", s["mean_simulations"] <= 3),
        ]
    elif args.n_goals:
        checks = []  # a subset of the shapes' turns: the table only
    else:
        from amorsyn.problems.extruder_path.shapes import SHAPES

        theta0 = network_method(encoder)(goals)
        before = per_goal_primary(problem, theta0, problem.simulate(theta0), goals)
        after = result.primary
        by_shape = lambda x: np.asarray(x).reshape(len(SHAPES), -1).mean(1)  # noqa: E731
        print("Chamfer distance per shape, mean over 12 turns:")
        for shape, b, a, sims in zip(
            SHAPES, by_shape(before), by_shape(after), by_shape(result.simulations), strict=True
        ):
            print(
                f"  {shape:<8} encoder {b:.5f}  verified {a:.5f}  ({a / b:.2f}x, {sims:.1f} true simulations per path)"
            )
        h = by_shape(after)[list(SHAPES).index("H")]
        checks = [
            (f"verified never worse than the encoder on any of the {len(goals)} paths", bool((after <= before).all())),
            (f"H {h:.5f} <= 0.0100", h <= 0.0100),
            (f"at most 50 true simulations per path (max {s['max_simulations']})", s["max_simulations"] <= 50),
        ]
    report(args.problem, result, checks, wall)
    if args.json:
        args.json.write_text(json.dumps(result.to_dict(), indent=2))


if __name__ == "__main__":
    main()

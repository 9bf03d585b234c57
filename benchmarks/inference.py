"""Inference speed of a problem's encoder: seconds per design at batch 1 and designs/s batched.

With --surrogate, also times direct-optimization (per-goal BFGS through that surrogate, SciPy's
and amorsyn's batched one, each goal alone) on a few goals in the same run and prints the speed
ratios, the paper's running-time comparison.

    python benchmarks/inference.py soft-robot [--encoder RUN_DIR] [--surrogate RUN_DIR]
    python benchmarks/inference.py soft-robot --encoder src/amorsyn/store/shipped/soft-robot-paper/encoder \
        --surrogate src/amorsyn/store/shipped/soft-robot-paper/encoder/surrogate --optimize-goals 50

Without --encoder it times the shipped model if there is one, else an untrained network of the same
architecture (speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from amorsyn.judge.evaluation import network_method, optimization_method, time_per_design
from amorsyn.problem.registry import make_problem
from amorsyn.store.checkpoints import CheckpointError, load_model
from amorsyn.store.shipped import shipped_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("problem")
    parser.add_argument("--encoder")
    parser.add_argument("--surrogate")
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--optimize-goals", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    problem = make_problem(args.problem)
    source = "untrained network of the same architecture"
    try:
        path = args.encoder or shipped_model(args.problem)
        encoder, problem, _ = load_model(path, problem)
        source = str(path)
    except CheckpointError:
        if args.encoder:
            raise
        encoder = problem.make_encoder(None).eval()
    rng = np.random.default_rng(0)
    theta = problem.sample(args.batch, rng)
    goals = problem.goal(theta, problem.simulate(theta), rng)
    synthesize = network_method(encoder)
    latency = time_per_design(synthesize, goals, args.repeats)
    synthesize(goals)
    t0 = time.perf_counter()
    synthesize(goals)
    throughput = len(goals) / (time.perf_counter() - t0)
    print(f"{args.problem} encoder ({source})")
    print(f"  seconds per design, batch 1 (median of {args.repeats}): {latency:.3e}")
    print(f"  designs per second, batch {args.batch}: {throughput:,.0f}")
    if args.surrogate:
        surrogate, _, _ = load_model(args.surrogate, problem, role="surrogate")
        per_goal = _seconds_per_goal(optimization_method(problem, surrogate), goals[: args.optimize_goals])
        print(f"  direct-optimization (BFGS, gtol 1e-7) seconds per goal: {per_goal:.3e}")
        print(f"  ratio direct-optimization / encoder latency: {per_goal / latency:,.0f}x")
        # amorsyn's batched BFGS (the same per-goal algorithm in torch), one goal at a time
        alone = _seconds_per_goal(optimization_method(problem, surrogate, batched=True), goals[: args.optimize_goals])
        print(
            f"  direct-optimization-batched, one goal at a time, seconds per goal: {alone:.3e} "
            f"({alone / per_goal:.2f}x SciPy's)"
        )


def _seconds_per_goal(method, goals: np.ndarray) -> float:
    """Mean seconds of ``method`` on each goal alone, after one warm-up call (whole BFGS runs, so
    the mean rather than time_per_design's median of many short calls)."""
    method(goals[:1])
    t0 = time.perf_counter()
    for i in range(len(goals)):
        method(goals[i : i + 1])
    return (time.perf_counter() - t0) / len(goals)


if __name__ == "__main__":
    main()

"""Direct-optimization's stopping tolerance against its quality and time, on the paper preset's surrogate.

    python experiments/soft_robot_direct_optimization.py [--run results/soft-robot-paper] [--seed 0]
                                                         [--gtol 1e-7,1e-6,1e-5] [--goals 1000]

SciPy BFGS per goal through the `paper` preset's surrogate of ``--seed`` at lambda2 = 0.05, for each
``--gtol`` (1e-7 is the preset's, the baseline, measured in the same run), judged by the true FEM
on the test goals: successes, mean distance over the successes and seconds per goal (the
evaluation's batch-1 timing), against the target (>= 997 of 1,000, <= 0.025, < 0.2 s).

Answer (docs/notes/soft-robot.md, seed 0, ``--gtol 1e-7,1e-5``): the preset's tolerance is far tighter
than the result
needs. gtol 1e-5 gives 1000/1000 at 0.0220 in 0.019 s per goal, against 1000/1000 at 0.0218 in
0.232 s at 1e-7 (same run, beside one other job on the two cores): the target, 10x inside the time.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from amorsyn.judge.evaluation import evaluate, optimization_method
from amorsyn.pipeline import Reproduction
from amorsyn.problem.protocols import evaluation_goals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", default="results/soft-robot-paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gtol", default="1e-7,1e-6,1e-5")
    parser.add_argument("--goals", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    repro = Reproduction("soft-robot", "paper", Path(args.run), progress=False, log=lambda m: None)
    surrogate_dir = repro._run_dir(args.seed, None, "surrogate")
    if not (surrogate_dir / "model.pt").is_file() or not (repro.out / "data").is_dir():
        raise SystemExit(
            f"{args.run} lacks the seed-{args.seed} surrogate or the data: run "
            f"`amorsyn reproduce soft-robot --preset paper --out {args.run} --seeds {args.seed}`"
        )
    problem = repro.problem(0.05)
    surrogate = repro.surrogate(args.seed)  # trained: checked above
    goals = evaluation_goals(problem, repro.splits()[2])[: args.goals]
    print(f"direct-optimization through {surrogate_dir}, lambda2 0.05, {len(goals)} test goals, true FEM")
    base = None
    for gtol in (float(g) for g in args.gtol.split(",")):
        result = evaluate(
            problem,
            optimization_method(problem, surrogate, gtol=gtol),
            goals,
            batched=False,
            workers=args.workers,
            timing_repeats=20,
        )
        m, seconds = result.metrics, result.seconds_per_design
        base = base or seconds
        met = m["successes"] >= 0.997 * len(goals) and m["mean_distance_success"] <= 0.025 and seconds < 0.2
        print(
            f"  gtol {gtol:.0e}: successes {m['successes']:.0f}/{len(goals)}, mean distance "
            f"{m['mean_distance_success']:.4f}, {seconds:.3f} s per goal ({seconds / base:.2f}x gtol "
            f"{args.gtol.split(',')[0]}; target: {'met' if met else 'missed'})"
        )


if __name__ == "__main__":
    main()

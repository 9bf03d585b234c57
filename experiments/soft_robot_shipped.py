"""The shipped soft-robot model on the 1,000 test goals, judged by the true FEM.

    python experiments/soft_robot_shipped.py [--data results/soft-robot-paper/data] [--refine-steps 30]
                                            [--corrections 2 --correction-steps 10] [--model soft-robot-paper]

Prints successes, mean distance over the successes and seconds per goal for the encoder alone,
with ``--refine-steps`` BFGS steps through its surrogate, and with ``--corrections`` rounds of
``--correction-steps`` steps each checked and corrected by the true FEM (one FEM solve per goal and
round, plus one), against the targets (encoder alone >= 986 at <= 0.025; with refinement >= 998
at <= 0.022 under 0.1 s per goal).
The test goals are the last 1,000 of the seed-0 dataset (`amorsyn generate soft-robot --n 40000
--out DIR --seed 0`) with the paper's seed-0 obstacles, as in the reproduce runs.

Answer (docs/notes/soft-robot.md and docs/shipped-models.md): the default model meets both. 998/1000 at 0.0151
alone, 6e-5 s per goal; 1000/1000 at 0.0102 with ``--refine-steps 30``, 0.051 s per goal; 999/1000
at 0.0008 with ``--refine-steps 0 --corrections 2 --correction-steps 10``, 0.083 s per goal with
other jobs on the cores. ``--model soft-robot-paper --refine-steps 30``: 996/1000 at 0.0533, 0.035 s
per goal (the paper's recipe; its surrogate already believes the designs reach the target).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

import amorsyn.data as datamod
from amorsyn.judge.evaluation import evaluate, network_method
from amorsyn.judge.refine import refined_method
from amorsyn.problem.protocols import evaluation_goals
from amorsyn.problem.registry import make_problem
from amorsyn.store.checkpoints import load_companion_surrogate, load_model
from amorsyn.store.shipped import resolve_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--data",
        default="results/soft-robot-paper/data",
        help="the seed-0 40,000-sample dataset (the soft robot's reproduce runs all use it)",
    )
    parser.add_argument("--refine-steps", type=int, default=30)
    parser.add_argument("--corrections", type=int, default=0)
    parser.add_argument("--correction-steps", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--model", default="soft-robot", help="shipped model name (or a run directory)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if not Path(args.data).is_dir():
        raise SystemExit(f"no dataset at {args.data}: run `amorsyn generate soft-robot --n 40000 --out {args.data}`")
    problem = make_problem("soft-robot")
    test = datamod.load(Path(args.data)).split((36000, 3000, 1000))[2]
    goals = evaluation_goals(problem, test)
    path = resolve_model(args.model, "soft-robot")
    encoder, problem, _ = load_model(path, problem)
    surrogate = load_companion_surrogate(path, problem)
    plain = network_method(encoder)
    rows = [("encoder alone", evaluate(problem, plain, goals, workers=args.workers), (986, 0.025, None))]
    if args.refine_steps:
        method = refined_method(problem, plain, surrogate, args.refine_steps)
        rows.append(
            (
                f"encoder + {args.refine_steps} BFGS steps",
                evaluate(problem, method, goals, batched=False, workers=args.workers),
                (998, 0.022, 0.1),
            )
        )
    if args.corrections:
        # the corrections as shipped (a rejected step is retried at half length) beside the earlier
        # scheme without that line search, measured in the same run
        for backtrack in (False, True):
            method = refined_method(
                problem, plain, surrogate, args.correction_steps, corrections=args.corrections, backtrack=backtrack
            )
            rows.append(
                (
                    f"encoder + {args.corrections} x {args.correction_steps} corrected BFGS steps"
                    + ("" if backtrack else " (no backtracking)"),
                    evaluate(problem, method, goals, batched=False, workers=args.workers),
                    (998, 0.022, 0.1),
                )
            )
    print(f"shipped model {path}, {len(goals)} test goals, true FEM")
    for name, result, (successes, distance, seconds) in rows:
        m = result.metrics
        met = (
            m["successes"] >= successes
            and m["mean_distance_success"] <= distance
            and (seconds is None or result.seconds_per_design < seconds)
        )
        target = f">= {successes}, <= {distance}" + (f", < {seconds} s" if seconds else "")
        print(
            f"  {name}: successes {m['successes']:.0f}/{m['n_goals']:.0f}, mean distance "
            f"{m['mean_distance_success']:.4f}, {result.seconds_per_design:.2e} s per goal "
            f"(target {target}: {'met' if met else 'MISSED'})"
        )


if __name__ == "__main__":
    main()

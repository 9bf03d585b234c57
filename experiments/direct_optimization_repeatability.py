"""Does per-goal BFGS through a surrogate give the same design twice? Bit for bit, and across BLAS threads.

    python experiments/direct_optimization_repeatability.py [--run results/extruder-path-paper] [--seed 0]
                                                            [--reg-weight 0.1] [--goals 1]

The reproduce run's own direct-optimization (its objective, gtol and iteration cap) on the first
``--goals`` test goals through seed ``--seed``'s surrogate: twice with NumPy's BLAS on one thread
(what the CLI sets), then once on two threads. Prints a digest of each run's designs, the largest
design difference from the first run, and the true-simulator metric of each run. A long BFGS
amplifies rounding, so a change of thread count (or of NumPy / SciPy / PyTorch release) may move
the designs although the code, data and surrogate are the same.

Answer (docs/notes/extruder-path.md, ``paper`` preset): bit for bit in one environment; it moves once
NumPy's BLAS runs on two threads instead of one (design difference up to 0.046), since a BFGS of
several hundred steps over 292 coordinates amplifies rounding. Remade seed-0 and seed-1 L_do designs
scored 0.00973 and 0.01004 against the first runs' 0.00968 and 0.01012.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from amorsyn.judge.evaluation import optimization_method
from amorsyn.pipeline import Reproduction
from amorsyn.problem.protocols import evaluation_goals
from amorsyn.store.environment import library_versions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", default="results/extruder-path-paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reg-weight", type=float, default=None, help="default: the problem's")
    parser.add_argument("--goals", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)

    out = Path(args.run)
    preset = json.loads((out / "preset.json").read_text())
    repro = Reproduction(
        preset["problem"],
        preset["preset"],
        out,
        overrides=preset.get("overrides") or {},
        progress=False,
        log=lambda m: None,
    )
    problem = repro.problem(args.reg_weight)
    goals = evaluation_goals(problem, repro.splits()[2])[: args.goals]
    solve = optimization_method(problem, repro.surrogate(args.seed), **repro.preset.optimize)
    print(f"{preset['problem']} seed {args.seed}, {len(goals)} goal(s); {library_versions()}")

    first = None
    for label, threads in (("1 BLAS thread", 1), ("1 BLAS thread, again", 1), ("2 BLAS threads", 2)):
        with threadpool_limits(threads):
            t0 = time.perf_counter()
            theta = solve(goals)
            seconds = time.perf_counter() - t0
        first = theta if first is None else first
        metric = problem.primary_metric[0]
        score = problem.metrics(theta, problem.simulate(theta), goals)[metric]
        print(
            f"{label:22s} designs {hashlib.sha1(theta.tobytes()).hexdigest()[:12]}  "
            f"max |difference| {np.abs(theta - first).max():.3g}  {metric} {score:.5g}  {seconds:.1f} s"
        )


if __name__ == "__main__":
    main()

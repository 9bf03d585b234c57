"""Goals the verified ladder passes at each budget, on the 3-link arm whose obstacle is a goal condition.

    python benchmarks/ladder_shares.py [--budgets 6,12,20] [--baseline-src DIR]

Trains the arm's surrogate and a 3-head encoder as tests/test_verdict_invariant.py does (seeded,
about 10 s), then runs every rung on 200 reachable goals at each budget and prints the goals passed
in all and at each rung. With ``--baseline-src`` (another tree's ``src``, e.g. ``git archive COMMIT
src | tar -x -C /tmp/old``) it runs the same in a second process on that tree, so two ways of
sharing a budget are measured side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(budgets: list[int]) -> dict[str, dict]:
    import torch

    sys.path.insert(0, str(ROOT / "tests"))
    from amorsyn.judge.ladder import RUNGS
    from amorsyn.judge.verify import synthesize_verified
    from arm_problem import QUICK_RUNGS, reachable_goals, trained_models

    torch.set_num_threads(1)
    problem, surrogate, heads, _, _ = trained_models()
    goals = reachable_goals(200)
    settings = QUICK_RUNGS
    out = {}
    for budget in budgets:
        result = synthesize_verified(
            problem, heads, goals, surrogate=surrogate, rungs=RUNGS, budget_sims=budget, settings=settings
        )
        out[str(budget)] = {
            "passed": int(result.passed.sum()),
            "by_rung": {r.rung: r.passed for r in result.records},
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budgets", default="6,12,20", help="true simulations per goal, comma-separated")
    parser.add_argument("--baseline-src", type=Path, help="another tree's src directory to measure beside")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # the baseline's own run
    args = parser.parse_args()
    budgets = [int(b) for b in args.budgets.split(",")]
    if args.json:
        print(json.dumps(measure(budgets)))
        return 0
    trees = {"this tree": measure(budgets)}
    if args.baseline_src:
        env = {**os.environ, "PYTHONPATH": f"{args.baseline_src}{os.pathsep}{ROOT / 'tests'}"}
        run = subprocess.run(
            [sys.executable, __file__, "--budgets", args.budgets, "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        trees[f"baseline {args.baseline_src}"] = json.loads(run.stdout.strip().splitlines()[-1])
    print("| tree | budget | goals passed of 200 | passed at each rung |")
    print("|---|---|---|---|")
    for name, rows in trees.items():
        for budget, row in rows.items():
            rungs = ", ".join(f"{r} {n}" for r, n in row["by_rung"].items() if n)
            print(f"| {name} | {budget} | {row['passed']} | {rungs} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

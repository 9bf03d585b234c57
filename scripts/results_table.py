"""Print compact markdown tables (ours beside the paper's) from a reproduce run's results.json.

    python scripts/results_table.py runs/sr-fast successes mean_distance_success
    python scripts/results_table.py results/soft-robot-paper successes --reg-weight 0.03
    python scripts/results_table.py results/soft-robot-paper successes --sweep

The default table is the run's default weight; ``--reg-weight`` picks another weight of the sweep;
``--sweep`` prints one row per method and one column per weight for each metric (the paper's
Tables 3 and 4 layout).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from amorsyn.pipeline.report import fmt
from amorsyn.problem.registry import problem_class


def _cell(r: dict | None, p: dict, metric: str) -> str:
    ours = "–" if r is None else fmt(r["metrics"].get(metric), (r.get("metrics_se") or {}).get(metric))
    return f"{ours} / {fmt(p.get(metric))}"


def _weight_key(table: dict, weight: float) -> str:
    for key in table:
        if math.isclose(float(key), weight):
            return key
    sys.exit(f"results_table: no weight {weight} in the run (has {', '.join(table)})")


def method_table(methods: dict, paper: dict, metrics: list[str]) -> None:
    header = (
        ["method"] + [f"{m} (ours / paper)" for m in metrics] + ["s / design (ours / paper)", "designs / s", "seeds"]
    )
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for method, r in methods.items():
        p = paper.get(method, {})
        cells = [f"`{method}`"] + [_cell(r, p, m) for m in metrics]
        cells.append(f"{fmt(r['seconds_per_design'])} / {fmt(p.get('seconds_per_design'))}")
        cells.append(fmt(r["designs_per_second"]))
        cells.append(str(len(r.get("seeds", []))))
        print("| " + " | ".join(cells) + " |")


def sweep_table(by_weight: dict, paper_by_weight: dict, metric: str) -> None:
    weights = list(by_weight)
    methods = list(dict.fromkeys(m for w in weights for m in by_weight[w]))
    print(f"{metric} (ours / paper) by regularizer weight\n")
    print("| method | " + " | ".join(f"λ = {w}" for w in weights) + " |")
    print("|" + "---|" * (len(weights) + 1))
    for method in methods:
        cells = [_cell(by_weight[w].get(method), paper_by_weight.get(w, {}).get(method, {}), metric) for w in weights]
        print(f"| `{method}` | " + " | ".join(cells) + " |")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="reproduce output directory (holds results.json)")
    parser.add_argument("metrics", nargs="+")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--reg-weight", type=float, help="a weight of the sweep instead of the default")
    group.add_argument("--sweep", action="store_true", help="one column per weight")
    args = parser.parse_args()
    path = args.run / "results.json"
    if not path.is_file():
        sys.exit(f"results_table: {path} does not exist (run `amorsyn reproduce ... --aggregate-only` first)")
    results = json.loads(path.read_text())
    paper = problem_class(results["problem"]).paper_results
    by_weight = results.get("tables", {}).get("by_reg_weight", {})
    if args.sweep:
        for metric in args.metrics:
            sweep_table(by_weight, paper.get("by_reg_weight", {}), metric)
    elif args.reg_weight is not None:
        key = _weight_key(by_weight, args.reg_weight)
        method_table(by_weight[key], paper.get("by_reg_weight", {}).get(key, {}), args.metrics)
    else:
        method_table(results["methods"], paper.get("methods", {}), args.metrics)


if __name__ == "__main__":
    main()

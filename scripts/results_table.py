"""Print a compact markdown table (ours beside the paper's) from a reproduce run's results.json.

    python scripts/results_table.py runs/sr-fast successes mean_distance_success
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from amorsyn.registry import problem_class
from amorsyn.report import fmt


def main() -> None:
    run, metrics = Path(sys.argv[1]), sys.argv[2:]
    results = json.loads((run / "results.json").read_text())
    paper = problem_class(results["problem"]).paper_results.get("methods", {})
    header = ["method"] + [f"{m} (ours / paper)" for m in metrics] + ["s / design (ours / paper)", "designs / s", "seeds"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for method, r in results["methods"].items():
        p = paper.get(method, {})
        cells = [f"`{method}`"]
        for m in metrics:
            cells.append(f"{fmt(r['metrics'].get(m), (r.get('metrics_se') or {}).get(m))} / {fmt(p.get(m))}")
        cells.append(f"{fmt(r['seconds_per_design'])} / {fmt(p.get('seconds_per_design'))}")
        cells.append(fmt(r["designs_per_second"]))
        cells.append(str(len(r.get("seeds", []))))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

"""How many true simulations EngiBench's Beams2D optimizer needs from a network's designs, against
its own start (every density at the volume fraction).

    python benchmarks/engibench_warm_start.py --out DIR [--starts direct-learning,...]
        [--simulations 2,4,6,10,20] [--conditions 50] [--engibench-version 1]

``DIR`` is a finished ``benchmarks/engibench_beams2d.py`` run: its held-out conditions (drawn
from the same seed), the optimizer's designs for them (the reference) and each method's designs
(``DIR/NAME.npy``). For every budget K of true simulations and the first ``--conditions`` held-out
conditions: the optimizer cold-started for K iterations (K simulations), and warm-started from each
``--starts`` method's designs (``Beams2D.warm_optimized``: K simulations, v0's extra
solve of the start among them). Prints the median compliance / the reference's per budget and start and writes
DIR/warm-start-v1.json (each point as it is measured; a rerun resumes) and DIR/warm-start-v1.png.
``--engibench-version 0``: EngiBench's Beams2D v0, whose warm start keeps a density at 0 at 0
(DIR/warm-start.json and DIR/warm-start.png, the names from before v1); the default, v1, lets it regrow.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np
from engibench_beams2d import STRIDE, held_out_conditions  # this directory's comparison

from amorsyn.adapters.engibench.problem import Beams2D, Beams2DV0
from amorsyn.data.files import atomic_write_bytes, atomic_write_text

OWN_START = "optimizer from its own start"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="a finished engibench_beams2d.py run")
    parser.add_argument("--starts", default="direct-learning", help="methods whose designs start it, comma-separated")
    parser.add_argument("--simulations", default="2,4,6,10,20", help="budgets of true simulations, comma-separated")
    parser.add_argument("--conditions", type=int, default=50, help="the first N held-out conditions")
    parser.add_argument(
        "--engibench-version", type=int, choices=(0, 1), default=1, help="EngiBench's Beams2D version (0: v0)"
    )
    args = parser.parse_args()
    # v0's file keeps the name it had when v0 was the only version: a rerun of an old run resumes it
    suffix = "" if args.engibench_version == 0 else f"-v{args.engibench_version}"
    try:
        budgets = sorted({int(k) for k in args.simulations.split(",")})
    except ValueError:
        parser.error(f"--simulations: integers, comma-separated (got {args.simulations!r})")
    if budgets[0] < 2:
        parser.error("--simulations: at least 2 (v0's warm start spends one)")
    reference_path = args.out / "optimizer.npy"
    starts = [s.strip() for s in args.starts.split(",") if s.strip()]
    missing = [p for p in [reference_path, *(args.out / f"{s}.npy" for s in starts)] if not p.is_file()]
    if missing:
        parser.error(f"{missing[0]} is missing: run benchmarks/engibench_beams2d.py --out {args.out} first")

    problem = (Beams2D if args.engibench_version == 1 else Beams2DV0)(max_iter=100, history_stride=STRIDE)
    reference = np.load(reference_path)
    n = min(args.conditions, len(reference))
    goals = held_out_conditions(problem, len(reference))[:n]
    u_ref = problem.simulate(reference[:n], goals)[:, 0]
    # every point is kept in DIR/warm-start.json as soon as it is measured: a rerun resumes
    path = args.out / f"warm-start{suffix}.json"
    kept = json.loads(path.read_text()) if path.is_file() else {}
    if kept.get("conditions") != n:
        kept = {"conditions": n, "median_ratio": {}}
    curves: dict[str, dict[str, float]] = kept["median_ratio"]

    def point(curve: str, k: int, make) -> None:
        if str(k) not in curves.setdefault(curve, {}):
            u = problem.simulate(np.clip(make(), 0, 1), goals)[:, 0]
            curves[curve][str(k)] = float(np.nanmedian(u / u_ref))
            atomic_write_text(path, json.dumps(kept, indent=2))
        print(f"{curve}, {k} simulations: {curves[curve][str(k)]:.3f}", flush=True)

    for k in budgets:
        point(OWN_START, k, lambda k=k: problem.optimizer_designs(goals, max_iter=k, progress=True))
    for name in starts:
        start = np.load(args.out / f"{name}.npy")[:n]
        point(f"from {name}", 0, lambda start=start: start)
        for k in budgets:
            point(f"from {name}", k, lambda k=k, start=start: problem.warm_optimized(start, goals, k, progress=True)[0])

    shown = [OWN_START, *(f"from {name}" for name in starts)]
    lines = ["| start | " + " | ".join(f"{k} sims" for k in budgets) + " |", "|---|" + "---|" * len(budgets)]
    for c in shown:
        lines.append(f"| {c} | " + " | ".join(f"{curves[c][str(k)]:.3f}" for k in budgets) + " |")
    print(f"median compliance / the optimizer's (100 iterations at most), {n} held-out conditions")
    print("\n".join(lines))

    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for c in shown:
        ks = sorted(int(k) for k in curves[c] if int(k) == 0 or int(k) in budgets)
        ax.plot(
            ks, [curves[c][str(k)] for k in ks], marker="o", label=c + (" (0: the start itself)" if 0 in ks else "")
        )
    ax.axhline(1.02, color="gray", lw=0.8, ls="--")
    ax.text(0.6 * max(budgets), 1.02, "1.02", color="gray", fontsize=7, va="bottom")
    ax.set_xlabel("true simulations per condition")
    ax.set_ylabel("compliance / optimizer's (median)")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%.2g"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_yticks([1, 1.2, 1.5, 2, 3, 5, 10])
    ax.set_title(f"EngiBench Beams2D v{problem.engine.version}, {n} held-out conditions", fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(args.out / f"warm-start{suffix}.png", buffer.getvalue())


if __name__ == "__main__":
    sys.exit(main())

"""amorsyn on EngiBench ThermoElastic2D: amortized designs against EngiBench's own optimizer, on held-out conditions.

    python benchmarks/engibench_thermoelastic2d.py --out DIR [--runs 40] [--test 16] [--epochs 30]
        [--max-iter 121] [--optimizer-sims 10] [--workers 1]

Every step keeps its result in DIR and a rerun resumes after the last finished one: the data
(``amorsyn.data.generate``, sharded and resumable), each network (its resume file written every
epoch), each method's designs, the optimizer's designs for the held-out conditions.

Data: ``--runs`` runs of EngiBench's optimizer (``--max-iter`` iterations, one finite-element
solve each; 121 is EngiBench's default) on conditions drawn uniformly (volfrac 0.2-0.4, weight
0-1, rmin at its default), every 5th solved design of each run and its last. Held out: ``--test``
conditions drawn from another seed; EngiBench's ``optimize`` is the reference on each.

Methods, each judged by EngiBench's ``simulate`` and its ``check_constraints`` (plus a volume
fraction within 0.01) under the condition, the designs clipped into the design box:
* ``encoder``: the paper's method, a convolutional decoder trained through a convolutional
  surrogate (fitted on the log of both compliances) on freshly drawn conditions each step;
* ``direct-learning``: the same decoder trained supervised on the runs' final designs;
* ``nearest-neighbour``: the final design of the run whose condition is nearest (scaled);
* ``NAME+optimizerK``: EngiBench's optimizer warm-started from the network's designs and
  stopped after K iterations (fewer where it converges first, counted as used);
* ``engibench-optimizerK``: the optimizer from its own start stopped after K iterations;
* ``engibench-optimizer``: ``optimize`` itself.
No row goes through true gradients: EngiBench exposes none for this problem.

Prints, per method: the median over conditions of its objective (``weight * structural + (1 -
weight) * thermal`` compliance, what the optimizer minimizes) over the optimizer's, its 90th
percentile, the share of conditions whose design violates a constraint, true simulations and
seconds per design, the speed-up over the optimizer measured in the same run, the median objective
the true simulator and the surrogate give the same designs and, beside the rows made through the
surrogate, its exploitation ratio (``amorsyn.judge.exploitation``); writes DIR/results.json,
DIR/results.md and DIR/designs.png.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))

from engibench_beams2d import (
    HELD_OUT_SEED,
    baseline_rows,
    counted_cached,
    final_designs,
    paper_networks,
)

import amorsyn.data as data
from amorsyn.adapters.engibench.thermoelastic2d import ThermoElastic2D
from amorsyn.data.files import atomic_write_bytes, atomic_write_text
from amorsyn.fit.train import TrainConfig
from amorsyn.judge.exploitation import describe, exploitation

STRIDE = 5
ENGIBENCH_ITERATIONS = 121  # EngiBench's default: its max_iter of 120, and its loop runs one more


def optimizer_runs(problem: ThermoElastic2D, goals: np.ndarray, max_iter: int) -> tuple[np.ndarray, float]:
    """EngiBench's optimizer from its own start for each goal, at most ``max_iter`` iterations;
    (designs, iterations per design as run: one true simulation each)."""
    from amorsyn.progress import progress

    designs, used = [], []
    for c in progress(goals, desc="EngiBench optimizer", unit="condition"):
        design, history = problem.optimize_one(c, max_iter=max_iter)
        designs.append(design)
        used.append(len(history))
    return np.stack(designs), float(np.mean(used))


def warm_optimized(problem: ThermoElastic2D, goals: np.ndarray, start: np.ndarray, k: int) -> tuple[np.ndarray, float]:
    """EngiBench's optimizer warm-started from ``start``, at most ``k`` iterations each."""
    theta, used = problem.warm_optimized(np.clip(start, *problem.design_bounds()), goals, k, progress=True)
    return theta, float(used.mean())


def draw_designs(problem: ThermoElastic2D, designs: dict, goals: np.ndarray, path: Path, n: int = 4) -> None:
    """The first ``n`` held-out conditions' designs, a row per method, each titled with its objective."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(n, len(goals))
    fig, axes = plt.subplots(len(designs), n, figsize=(1.8 * n, 1.9 * len(designs)), squeeze=False)
    for i, (row, (name, theta)) in enumerate(zip(axes, designs.items(), strict=True)):
        theta = np.clip(theta[:n], *problem.design_bounds())
        objective = problem.objective(problem.simulate(theta, goals[:n]), goals[:n])
        for ax, t, f, g in zip(row, theta, objective, goals[:n], strict=True):
            ax.imshow(t, cmap="Greys", vmin=0, vmax=1)
            ax.set_axis_off()
            head = f"volfrac {g[0]:.2f}, weight {g[2]:.2f}\n" if i == 0 else ""
            ax.set_title(f"{head}objective {f:.4g}", fontsize=6)
        row[0].text(-0.08, 0.5, name, transform=row[0].transAxes, ha="right", va="center", fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=80)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--runs", type=int, default=40, help="optimizer runs of the data")
    parser.add_argument("--test", type=int, default=16, help="held-out conditions")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--max-iter", type=int, default=ENGIBENCH_ITERATIONS, help="iterations of each run")
    parser.add_argument("--optimizer-sims", type=int, default=10, help="K of the optimizerK rows (0: none)")
    parser.add_argument("--workers", type=int, default=1, help="processes of the data")
    args = parser.parse_args()
    torch.set_num_threads(1)
    problem = ThermoElastic2D(max_iter=args.max_iter, history_stride=STRIDE)
    per_run = len(range(0, args.max_iter, STRIDE)) + (0 if (args.max_iter - 1) % STRIDE == 0 else 1)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)

    # data: optimizer histories, resumable shards of 5 runs each (fewer where runs converge early)
    t0 = time.perf_counter()
    shard_size = 5 * per_run
    summary = data.generate(
        problem, args.runs * per_run, out / "data", seed=0, workers=args.workers, shard_size=shard_size
    )
    print(f"data: {summary}", flush=True)
    dataset = data.load(out / "data")
    dataset = dataset.subset(np.flatnonzero(np.all(np.isfinite(dataset.u), axis=1)))
    n_val = max(len(dataset) // 10, 1)
    train, val = dataset.subset(slice(0, len(dataset) - n_val)), dataset.subset(slice(len(dataset) - n_val, None))
    final_train, final_val = final_designs(train, shard_size), final_designs(val, shard_size)
    if not len(final_val):  # a validation split inside one run: its end stands in for a final design
        final_val = val.subset(slice(len(val) - 1, None))
    print(f"data: {len(dataset)} samples, {len(final_train)} final designs in {time.perf_counter() - t0:.0f} s")

    goals = problem.sample_conditions(args.test, np.random.default_rng(HELD_OUT_SEED))
    seconds: dict[str, float] = {}
    sims: dict[str, float] = {}
    designs: dict[str, np.ndarray] = {}

    config = TrainConfig(epochs=args.epochs, batch_size=32, lr=1e-3, lr_decay=0.95)
    surrogate, _ = paper_networks(problem, out, train, val, goals, config, config, designs, seconds)
    baseline_rows(problem, out, final_train, final_val, goals, config, designs, seconds)
    k = args.optimizer_sims
    if k:
        for base in ("encoder", "direct-learning"):
            name = f"{base}+optimizer{k}"
            designs[name], sims[name] = counted_cached(
                out / f"{name}.npy",
                lambda start=designs[base]: warm_optimized(problem, goals, start, k),
                seconds=seconds,
                name=name,
            )
            seconds[name] += seconds[base]
        name = f"engibench-optimizer{k}"
        designs[name], sims[name] = counted_cached(
            out / f"{name}.npy", lambda: optimizer_runs(problem, goals, k), seconds=seconds, name=name
        )
    # the reference last: the networks need not wait for its minute per condition
    reference, sims["engibench-optimizer"] = counted_cached(
        out / "optimizer.npy",
        lambda: optimizer_runs(problem, goals, args.max_iter),
        seconds=seconds,
        name="engibench-optimizer",
    )
    designs = {"engibench-optimizer": reference, **designs}

    # judged by EngiBench: simulate and check_constraints under each condition
    results = {}
    low, high = problem.design_bounds()
    objective_ref = problem.objective(problem.simulate(np.clip(reference, low, high), goals), goals)
    for name, theta in designs.items():
        theta = np.clip(theta, low, high)
        u = problem.simulate(theta, goals)
        objective = problem.objective(u, goals)
        violated = ~np.isfinite(objective) | problem.violations(theta, goals)
        ratio = objective / objective_ref
        with torch.no_grad():  # what the surrogate believes of the same designs
            predicted = surrogate(
                torch.as_tensor(theta, dtype=torch.float32), torch.as_tensor(goals, dtype=torch.float32)
            ).numpy()
        results[name] = {
            "median_ratio": float(np.nanmedian(ratio)),
            "ratio_q90": float(np.nanquantile(ratio, 0.9)),
            "violation_rate": float(violated.mean()),
            "simulations_per_design": sims.get(name, 0),
            "seconds_per_design": seconds[name],
            "speedup": seconds["engibench-optimizer"] / seconds[name],
            "median_objective": float(np.nanmedian(objective)),
            "surrogate_median_objective": float(np.median(problem.objective(predicted, goals))),
            "median_volume_error": float(np.median(problem.volume_error(theta, goals))),
        }
        if name == "encoder":  # the surrogate's error at its designs over its error on the validation split
            results[name]["exploitation"] = exploitation(problem, surrogate, theta, u, goals, val).to_dict()
    meta = {
        "optimizer_runs": args.runs,
        "final_designs": len(final_train) + len(final_val),
        "samples": len(dataset),
        "held_out_conditions": args.test,
        "epochs": args.epochs,
        "max_iter": args.max_iter,
        "optimizer_sims": k,
    }
    atomic_write_text(out / "results.json", json.dumps({"meta": meta, "methods": results}, indent=2))
    lines = [
        f"{args.runs} optimizer runs of {args.max_iter} iterations ({len(dataset)} samples), "
        f"{args.test} held-out conditions, {args.epochs} epochs",
        "",
        "| method | objective / optimizer's (median) | 90th percentile | violation rate | true simulations "
        "| s per design | speed-up | objective (median): true / surrogate | exploitation ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['median_ratio']:.3f} | {r['ratio_q90']:.3f} | {r['violation_rate']:.3f} | "
            f"{r['simulations_per_design']:.3g} | {r['seconds_per_design']:.3g} | {r['speedup']:.3g}x | "
            f"{r['median_objective']:.4g} / {r['surrogate_median_objective']:.4g} | "
            f"{describe(r.get('exploitation', {}).get('ratio'))} |"
        )
    atomic_write_text(out / "results.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    draw_designs(problem, designs, goals, out / "designs.png")


if __name__ == "__main__":
    sys.exit(main())

"""The tables, figure and held-out file of ``benchmarks/engibench_anytime.py`` (judging included)."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from amorsyn.data.files import atomic_write_bytes, atomic_write_text

VOLUME_MISS = 0.01  # EngiOpt's violation: the volume fraction misses its condition by this or more


def npz_bytes(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def inputs_digest(*arrays: np.ndarray) -> np.ndarray:
    """A SHA-256 of the arrays' bytes, as 32 bytes: what a cached result was made from."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


def is_cached(file: Path, keys: list[str], digest: np.ndarray) -> bool:
    """``file`` holds every one of ``keys``, made from the inputs whose digest is ``digest``."""
    if not file.is_file():
        return False
    with np.load(file) as z:
        return set(keys) <= set(z.files) and "inputs_digest" in z.files and np.array_equal(z["inputs_digest"], digest)


def judged(problem, designs: np.ndarray, c: np.ndarray, cache: Path) -> dict[str, np.ndarray]:
    """EngiBench's compliance and ``check_constraints`` verdict of each design under its condition,
    kept in ``cache`` with a digest of the designs and conditions: a rerun judges nothing twice,
    and never takes another set of designs' verdicts for these."""
    d, c = np.asarray(designs, dtype=np.float64), np.asarray(c, dtype=np.float64)
    digest = inputs_digest(d, c)
    if is_cached(cache, ["compliance", "violates"], digest):
        with np.load(cache) as z:
            return {"compliance": z["compliance"], "violates": z["violates"]}
    result = {"compliance": problem.simulate(d, c)[:, 0], "violates": problem.violations(d, c)}
    cache.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(cache, npz_bytes(**result, inputs_digest=digest))
    return result


def comparable(optimizer: np.ndarray) -> np.ndarray:
    """Conditions with a compliance to compare with: where EngiBench puts the load on a fixed
    degree of freedom (a few ``forcedist`` near 0), every design's compliance is 0 (stored as NaN)."""
    return np.isfinite(optimizer)


def ratio_stats(compliance: np.ndarray, optimizer: np.ndarray) -> dict[str, float]:
    """Compliance over the optimizer's on the comparable conditions; a design whose simulation
    failed where the optimizer's did not counts as infinitely worse."""
    keep = comparable(optimizer)
    r = np.asarray(compliance)[keep] / np.asarray(optimizer)[keep]
    r = np.where(np.isfinite(r), r, np.inf)
    return {"median": float(np.median(r)), "p90": float(np.quantile(r, 0.9)), "max": float(r.max())}


def checkerboard_index(designs: np.ndarray) -> float:
    """How much of the designs is checkerboard: the mean of |a - b - c + d| / 2 over every 2 x 2
    window (a b / c d) of pixels; 1 for a 0/1 checkerboard, 0 for a design linear across every
    window, about 0.5 along a corner. Bilinear elements rate a checkerboard stiffer than any real
    material arrangement, so a design judged by the finite-element solve alone can profit from one."""
    x = np.asarray(designs, dtype=np.float64)
    return float(np.mean(np.abs(x[:, :-1, :-1] - x[:, :-1, 1:] - x[:, 1:, :-1] + x[:, 1:, 1:])) / 2)


def _finite_or_none(values: np.ndarray) -> list[float | None]:
    """A JSON list: a failed (NaN) compliance is null."""
    return [float(v) if np.isfinite(v) else None for v in np.asarray(values, dtype=np.float64)]


def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return "n/a"
    if abs(x) >= 1e4:
        return f"{x:.2g}"
    return f"{x:,.3f}" if abs(x) < 10 else f"{x:,.1f}"


def _surrogate_facts(run: Path | None, row: str) -> dict:
    """What the surrogate-route run says of its row: seconds per design, exploitation ratio, and
    the true simulations its training cost (every optimizer step of its runs, and for the
    refined row every design its refinement rounds simulated)."""
    if run is None:
        return {}
    facts: dict = {}
    timing = run / f"{row}.seconds.json"
    if timing.is_file():
        facts["seconds"] = json.loads(timing.read_text())["seconds_per_design"]
    results = run / "results.json"
    if results.is_file():
        r = json.loads(results.read_text())
        facts["exploitation_ratio"] = r["methods"].get(row, {}).get("exploitation", {}).get("ratio")
        meta = r["meta"]
        facts["training_simulations"] = meta.get("data_simulations_at_most")
        if row == "encoder-refined" and facts["training_simulations"] is not None:
            facts["training_simulations"] += int(meta.get("rounds", 0)) * int(meta.get("round_samples", 0))
    return facts


def report(problem, args, budgets, test_c, val_c, ref, val_ref, zero, val_zero, polished, blends,
           surrogate, info, inside, runs) -> None:  # fmt: skip
    out: Path = args.out
    cache = out / "judged"
    optimizer = judged(problem, ref["final"], test_c, cache / "optimizer.npz")
    val_optimizer = judged(problem, val_ref["final"], val_c, cache / "validation-optimizer.npz")
    c_opt, opt_seconds, opt_sims = optimizer["compliance"], float(np.mean(ref["seconds"])), float(np.mean(ref["steps"]))
    results: dict = {
        "command": "python benchmarks/engibench_anytime.py " + " ".join(args.argv),
        "conditions": len(test_c),
        "degenerate_conditions": int((~comparable(optimizer["compliance"])).sum()),
        "validation_conditions": len(val_c),
        "optimizer": {
            "seconds_per_condition": opt_seconds,
            "simulations_per_condition": opt_sims,
            "violation_rate": float(optimizer["violates"].mean()),
            "checkerboard_index": checkerboard_index(ref["final"]),
        },
        "training": info,
    }

    # ---- zero simulations per query
    rows = []
    exact = judged(problem, zero["designs"], test_c, cache / "exact-amortized.npz")
    rows.append(
        {
            "method": "exact-amortized",
            "route": "exact-gradient",
            **ratio_stats(exact["compliance"], c_opt),
            "violation_rate": float(exact["violates"].mean()),
            "checkerboard_index": checkerboard_index(zero["designs"]),
            "seconds": zero["seconds"],
            "training_simulations": info["training_simulations"],
            "training_seconds": info["seconds"],
        }
    )
    facts = _surrogate_facts(args.surrogate_run, args.surrogate_row)
    if surrogate is not None:
        s = judged(problem, surrogate, test_c, cache / "surrogate-route.npz")
        rows.append(
            {
                "method": args.surrogate_row,
                "route": "surrogate",
                **ratio_stats(s["compliance"], c_opt),
                "violation_rate": float(s["violates"].mean()),
                "checkerboard_index": checkerboard_index(surrogate),
                "seconds": facts.get("seconds", float("nan")),
                "training_simulations": facts.get("training_simulations"),
                "exploitation_ratio": facts.get("exploitation_ratio"),
                "chosen_of_validation_medians": args.surrogate_medians,
            }
        )
    for row in rows:
        row["speed_up"] = opt_seconds / row["seconds"] if row["seconds"] > 0 else float("nan")
        if row.get("training_seconds"):  # queries after which training has paid for itself in time
            row["break_even_queries"] = row["training_seconds"] / (opt_seconds - row["seconds"])
        if row.get("training_simulations"):
            row["break_even_queries_in_simulations"] = row["training_simulations"] / opt_sims
    results["zero_simulations"] = rows
    val_exact = judged(problem, val_zero["designs"], val_c, cache / "validation-exact-amortized.npz")
    results["validation_zero_simulations"] = ratio_stats(val_exact["compliance"], val_optimizer["compliance"])

    # ---- the anytime curve: the optimizer from its own start against the update from the network
    chosen, validation_medians = blends
    curve = []
    for k in budgets:
        own = judged(problem, ref[f"k{k}"], test_c, cache / f"optimizer{k}.npz")
        name = f"a{chosen[k]:.2f}_k{k}"
        ours = judged(problem, polished[name], test_c, cache / f"exact+update-{name}.npz")
        curve.append(
            {
                "simulations": k,
                "alpha": chosen[k],
                "optimizer": {**ratio_stats(own["compliance"], c_opt), "violation_rate": float(own["violates"].mean())},
                "ours": {
                    **ratio_stats(ours["compliance"], c_opt),
                    "violation_rate": float(ours["violates"].mean()),
                    "simulations_used": float(np.mean(polished[f"sims_{name}"])),
                },
            }
        )
    results["anytime"] = {
        "held_out": curve,
        "validation_medians": {str(k): {f"{a:.2f}": m for a, m in v.items()} for k, v in validation_medians.items()},
    }

    # ---- EngiOpt's protocol: full warm-started runs, absolute compliance gaps
    engiopt_rows = []
    usable = comparable(c_opt[inside])  # the runs' rows follow ``inside``
    inside = inside[usable]
    c_in = c_opt[inside]
    starts = {"exact-amortized": zero["designs"], "surrogate-route": surrogate}
    for name, run in runs.items():
        start = np.asarray(starts[name])[inside]
        start_c = judged(problem, start, test_c[inside], cache / f"engiopt-start-{name}.npz")["compliance"]
        history, finals = run["history"][usable], run["final"][usable]
        final = judged(problem, finals, test_c[inside], cache / f"engiopt-final-{name}.npz")
        gaps = history - c_in[:, None]
        miss_start = np.abs(start.reshape(len(start), -1).mean(1) - test_c[inside, 0]) >= VOLUME_MISS
        miss_final = np.abs(finals.reshape(len(start), -1).mean(1) - test_c[inside, 0]) >= VOLUME_MISS
        engiopt_rows.append(
            {
                "method": name,
                "conditions": len(inside),
                "iog_mean": float(np.mean(start_c - c_in)),
                "iog_median": float(np.median(start_c - c_in)),
                "cog_mean": float(np.mean(np.nansum(gaps, axis=1))),
                "fog_mean": float(np.mean(final["compliance"] - c_in)),
                "fog_median": float(np.median(final["compliance"] - c_in)),
                "steps_mean": float(np.mean(np.sum(np.isfinite(history), axis=1))),
                "violation_start": float(miss_start.mean()),
                "violation_final": float(miss_final.mean()),
            }
        )
    results["engiopt"] = engiopt_rows

    # each held-out design's compliance as judged here, so that a re-judge can compare design by design
    results["per_condition"] = {
        "optimizer": _finite_or_none(optimizer["compliance"]),
        "amortized": _finite_or_none(exact["compliance"]),
    }
    if surrogate is not None:
        results["per_condition"]["surrogate_route"] = _finite_or_none(s["compliance"])

    # ---- files
    arrays = {
        "conditions": test_c.astype(np.float32),
        "optimizer": ref["final"].astype(np.float32),
        "amortized": np.asarray(zero["designs"], dtype=np.float32),
    }
    if surrogate is not None:
        arrays["surrogate_route"] = np.asarray(surrogate, dtype=np.float32)
    atomic_write_bytes(out / "heldout.npz", npz_bytes(**arrays))
    draw_record = {
        "n": len(test_c),
        "seed": args.held_out_seed,
        "draw": "amorsyn.adapters.engibench.problem.Beams2D().sample_conditions(n, numpy.random.default_rng(seed))",
        "ranges": {name: list(r) for name, r in zip(problem.condition_names, problem.ranges.tolist(), strict=True)},
        "validation": {"n": len(val_c), "seed": args.validation_seed},
        "engibench_problem": "engibench.problems.beams2d.v1:Beams2D",
    }
    atomic_write_text(out / "heldout.json", json.dumps(draw_record, indent=1))
    atomic_write_text(out / "results.json", json.dumps(results, indent=1, default=float))
    atomic_write_text(out / "results.md", markdown(results, budgets))
    draw(results, out / "anytime.png")
    print(markdown(results, budgets))


def markdown(results: dict, budgets: list[int]) -> str:
    lines = [
        f"`{results['command']}`",
        "",
        f"{results['conditions']} held-out conditions ({results['degenerate_conditions']} with the load on a "
        "fixed degree of freedom, where every compliance is 0, left out of the ratios); the optimizer: "
        f"{_fmt(results['optimizer']['seconds_per_condition'])} s and "
        f"{_fmt(results['optimizer']['simulations_per_condition'])} simulations per condition, its designs' "
        f"checkerboard index {results['optimizer']['checkerboard_index']:.4f} (1 for a 0/1 checkerboard, 0 for a "
        "design linear across every 2 x 2 window of pixels).",
        "",
        "| method | route | compliance / optimizer's (median) | 90th percentile | violation rate | "
        "true simulations per query | training simulations | s per design | speed-up | break-even queries "
        "(time) | exploitation ratio | checkerboard index |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["zero_simulations"]:
        ratio = r.get("exploitation_ratio")
        lines.append(
            f"| {r['method']} | {r['route']} | {_fmt(r['median'])} | {_fmt(r['p90'])} | "
            f"{r['violation_rate']:.3f} | 0 | "
            f"{r.get('training_simulations') or 'n/a'} | {r['seconds']:.2g} | {r['speed_up']:,.0f}x | "
            f"{_fmt(r.get('break_even_queries', float('nan')))} | "
            f"{'' if ratio is None else _fmt(ratio) + (' (over 2: exploits its surrogate)' if ratio > 2 else '')} | "
            f"{r['checkerboard_index']:.4f} |"
        )
    lines += [
        "",
        "Median compliance / the optimizer's full run at K true simulations per condition. Ours: the optimizer's "
        "own update from the network's raw densities blended with its uniform start, (1 - alpha) x_net + alpha "
        "volfrac, alpha chosen per K on the validation conditions (alpha 1 is the optimizer's own start):",
        "",
        "| K | optimizer from its own start | exact-amortized + the optimizer's update | alpha | 90th percentile: "
        "optimizer / ours | never worse |",
        "|---|---|---|---|---|---|",
    ]
    for e in results["anytime"]["held_out"]:
        lines.append(
            f"| {e['simulations']} | {_fmt(e['optimizer']['median'])} | {_fmt(e['ours']['median'])} | "
            f"{e['alpha']:.1f} | {_fmt(e['optimizer']['p90'])} / {_fmt(e['ours']['p90'])} | "
            f"{'yes' if e['ours']['median'] <= e['optimizer']['median'] else 'no'} |"
        )
    if results["engiopt"]:
        lines += [
            "",
            "EngiOpt's protocol (absolute compliance gaps to the optimizer's own full run; mean over conditions):",
            "",
            "| start | conditions | IOG | COG | FOG | FOG median | steps | violation at start | at the end |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in results["engiopt"]:
            lines.append(
                f"| {r['method']} | {r['conditions']} | {_fmt(r['iog_mean'])} | {_fmt(r['cog_mean'])} | "
                f"{_fmt(r['fog_mean'])} | {_fmt(r['fog_median'])} | {_fmt(r['steps_mean'])} | "
                f"{r['violation_start']:.3f} | {r['violation_final']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def draw(results: dict, path: Path) -> None:
    """Left: the median compliance ratio against true simulations per condition; right: its excess
    over 1, on a log scale, where the differences at large budgets show."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    curve = results["anytime"]["held_out"]
    k = [e["simulations"] for e in curve]
    series = {
        "EngiBench's optimizer from its own start": ([e["optimizer"]["median"] for e in curve], "o-"),
        "exact-amortized network, then the optimizer's update": ([e["ours"]["median"] for e in curve], "s-"),
    }
    fig, (left, right) = plt.subplots(1, 2, figsize=(10.5, 4.0))
    for label, (values, style) in series.items():
        left.plot(k, values, style, label=label)
        right.plot(k, [v - 1 for v in values], style, label=label)
    for r in results["zero_simulations"]:
        if r["median"] < 10:
            left.axhline(r["median"], ls="--", lw=1, color="gray")
            left.annotate(f"{r['method']}, 0 simulations", (k[-1], r["median"]), ha="right", va="bottom", fontsize=8)
    left.axhline(1.0, color="black", lw=0.8)
    top = max(max(v) for v, _ in series.values())
    ticks = [t for t in (1.0, 1.1, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0) if t <= top * 1.05]
    left.set_yscale("log")
    left.set_yticks(ticks, [f"{t:g}" for t in ticks])
    left.yaxis.set_minor_formatter(NullFormatter())
    left.set_ylabel("median compliance / optimizer's full run")
    right.set_yscale("log")
    right.set_ylabel("median ratio - 1")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xticks(k, [str(v) for v in k])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("true simulations per condition")
    left.legend(fontsize=8)
    fig.suptitle(f"Beams2D v1, {results['conditions']} held-out conditions")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=130)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())

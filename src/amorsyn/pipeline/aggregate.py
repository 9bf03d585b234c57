"""From finished parts to tables: means and standard errors over seeds, amortization gaps."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ..formatting import mean_and_se
from ..store.rundir import RunDir, format_weight
from .methods import Method, report_order


def _stats(values: list[float]) -> tuple[float, float]:
    mean, se = mean_and_se(values)
    return float(mean), float(se)


def mean_over_seeds(parts: list[dict]) -> dict[str, Any]:
    """Mean and standard error over seeds of every metric and timing of one method's parts."""
    metrics = {}
    metrics_se = {}
    for name in parts[0]["metrics"]:
        metrics[name], metrics_se[name] = _stats([p["metrics"][name] for p in parts if name in p["metrics"]])
    spd, _ = _stats([p["seconds_per_design"] for p in parts])
    dps, _ = _stats([p["designs_per_second"] for p in parts])
    out = {
        "metrics": metrics,
        "metrics_se": metrics_se,
        "seconds_per_design": spd,
        "designs_per_second": dps,
        "seeds": sorted(p["seed"] for p in parts),
        "n_goals": parts[0]["n_goals"],
    }
    if all("surrogate_metrics" in p for p in parts):
        out["surrogate_metrics"] = {
            name: _stats([p["surrogate_metrics"][name] for p in parts])[0] for name in parts[0]["surrogate_metrics"]
        }
        out["surrogate_cost"] = _stats([p["surrogate_cost"] for p in parts])[0]
    if all(p.get("true_cost") is not None for p in parts):
        out["true_cost"] = _stats([p["true_cost"] for p in parts])[0]
    if all("tails" in p for p in parts):  # parts made before evaluations recorded tails have none
        out["tails"], out["tails_se"] = stats_of_keys([p["tails"] for p in parts])
    if all("exploitation" in p for p in parts):  # surrogate-route rows (amorsyn.judge.exploitation)
        out["exploitation"] = stats_of_keys([p["exploitation"] for p in parts])[0]
    if all("best_of_k" in p for p in parts):
        out["best_of_k"] = {
            "k": parts[0]["best_of_k"]["k"],  # true simulations per goal
            **{
                choice: dict(zip(("mean", "se"), stats_of_keys([p["best_of_k"][choice] for p in parts]), strict=True))
                for choice in ("first", "best_of_k")
            },
        }
    return out


def stats_of_keys(records: list[dict[str, float]]) -> tuple[dict[str, float], dict[str, float]]:
    """Mean and standard error over seeds of each key of the first record (NaN values skipped)."""
    means, ses = {}, {}
    for key in records[0]:
        values = [float(r[key]) for r in records if key in r and r[key] is not None and math.isfinite(float(r[key]))]
        means[key], ses[key] = _stats(values) if values else (math.nan, math.nan)
    return means, ses


def tables_by_weight(
    parts: list[dict], weights: tuple[float, ...], table: dict[str, Method]
) -> dict[str, dict[str, dict[str, Any]]]:
    """weight -> method -> mean over seeds, methods in report order."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for reg in weights:
        by_method: dict[str, list[dict]] = {}
        for p in parts:
            if math.isclose(p["reg_weight"], reg):
                by_method.setdefault(p["method"], []).append(p)
        out[format_weight(reg)] = {
            m: mean_over_seeds(by_method[m]) for m in sorted(by_method, key=lambda m: report_order(m, table))
        }
    return out


def amortization_gaps(runs: RunDir, seeds: tuple[int, ...], reg: float, table: dict[str, Method]) -> dict[str, float]:
    """Mean over seeds of (method's surrogate cost - direct-optimization's) on the same goals.

    Only methods judged by the same (unrefined) surrogate as direct-optimization are comparable.
    The caller checks that direct-optimization minimizes the training cost itself.
    """
    gaps: dict[str, list[float]] = {}
    for seed in seeds:
        do_path = runs.part(seed, reg, "direct-optimization", "surrogate_cost.npy")
        if not do_path.exists():
            continue
        optimum = np.load(do_path)
        for path in do_path.parent.glob("*.surrogate_cost.npy"):
            method = path.name.removesuffix(".surrogate_cost.npy")  # a file name, not a row's name
            row = table.get(method)
            if method == "direct-optimization" or (row is not None and row.judged_by != "seed"):
                continue
            cost = np.load(path)[: len(optimum)]
            gaps.setdefault(method, []).append(float(np.mean(cost - optimum[: len(cost)])))
    return {m: float(np.mean(v)) for m, v in gaps.items()}


def environments(parts: list[dict]) -> list[dict[str, Any]]:
    """The distinct environments the parts were made in, each with how many parts and which seeds
    (``environment`` None: parts made before parts recorded it)."""
    seen: dict[str, dict[str, Any]] = {}
    for p in parts:
        record = p.get("environment")
        key = json.dumps(record, sort_keys=True)
        entry = seen.setdefault(key, {"environment": record, "parts": 0, "seeds": []})
        entry["parts"] += 1
        if p["seed"] not in entry["seeds"]:
            entry["seeds"].append(p["seed"])
    return [{**e, "seeds": sorted(e["seeds"])} for e in seen.values()]

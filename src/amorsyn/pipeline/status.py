"""Where every part of a reproduce directory stands, read without changing anything."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..problem.protocols import true_realization_model
from ..store.rundir import TRAINING_STATE, RunDir

if TYPE_CHECKING:
    from .reproduction import Reproduction


def _epoch(path: Path) -> int:
    import torch

    return int(torch.load(path, map_location="cpu", weights_only=False)["epoch"])


def ensemble_progress(runs: RunDir) -> dict[str, dict[str, int]]:
    """Run directory (relative) -> {epoch, epochs} of every member of an ensemble in training."""
    progress: dict[str, dict[str, int]] = {}
    for record in sorted(runs.ensembles.glob("*.json")):
        info = json.loads(record.read_text())
        state = record.with_suffix(".pt")
        if not state.exists():  # started, no epoch finished yet
            continue
        epoch = _epoch(state)
        for member in info["members"]:
            progress[member] = {"epoch": epoch, "epochs": int(info["epochs"])}
    return progress


def status(repro: Reproduction) -> list[dict[str, Any]]:
    """Every part of the preset and where it stands.

    One row per seed's surrogate and per (seed, weight, method): ``state`` is ``done`` (with the
    primary metric), ``training`` (with ``epoch`` / ``epochs`` of the model being fitted),
    ``trained`` (model saved, evaluation pending) or ``to do``. Then one row per extra part the
    problem's report reads (``extra`` True, its name as ``method``): ``done``, ``in progress``
    (with ``goals_done``) or ``to do``.
    """
    runs, preset = repro.runs, repro.preset
    metric = repro.problem().primary_metric[0]
    has_true_optimization = bool(preset.n_true_optimize) and true_realization_model(repro.problem()) is not None
    in_ensembles = ensemble_progress(runs)

    def model_state(seed: int, method: str, reg: float | None, epochs: int) -> dict[str, Any]:
        run_dir = runs.model(seed, method, reg)
        if runs.has_model(seed, method, reg):
            return {"state": "trained"}
        if (run_dir / TRAINING_STATE).exists():
            return {"state": "training", "epoch": _epoch(run_dir / TRAINING_STATE), "epochs": epochs}
        key = run_dir.relative_to(runs.root).as_posix()
        if key in in_ensembles:
            return {"state": "training", **in_ensembles[key]}
        return {"state": "to do"}

    table = repro.method_table()
    rows: list[dict[str, Any]] = []
    for seed in preset.seeds:
        rows.append(
            {
                "seed": seed,
                "reg_weight": None,
                "method": "surrogate",
                **model_state(seed, "surrogate", None, preset.surrogate.epochs),
            }
        )
        parts = [(reg, name) for _, reg, name in repro.part_keys([seed])]
        if has_true_optimization and seed == preset.seeds[0]:
            parts += [(reg, "true-optimization") for reg in repro.reg_weights]
        for reg, name in sorted(parts, key=lambda part: part[0]):  # stable: report order per weight
            row: dict[str, Any] = {"seed": seed, "reg_weight": reg, "method": name}
            done = runs.read_part(seed, reg, name)
            method = table.get(name)
            # the network a row trains under its own name (a K-head encoder is stored under another)
            trains = method.trains if method is not None and method.kind != "candidates" else None
            if done is not None:
                row.update(state="done", metric=metric, value=done["metrics"].get(metric))
            elif trains is not None:
                row.update(model_state(seed, name, reg, trains.epochs))
            else:
                row["state"] = "to do"
            rows.append(row)
    for seed, extra in repro.extra_keys(preset.seeds):
        row = {"seed": seed, "reg_weight": repro.default_reg, "method": extra.name, "extra": True}
        done = runs.read_extra(seed, repro.default_reg, extra.name)
        partial = runs.extra(seed, repro.default_reg, extra.name, "partial.npz")
        if done is not None:
            row.update(state="done", metric=metric, value=done["metrics"].get(metric))
        elif partial.is_file():
            with np.load(partial) as z:
                row.update(state="in progress", goals_done=len(z["seconds"]))
        else:
            row["state"] = "to do"
        rows.append(row)
    return rows


def status_lines(repro: Reproduction, rows: list[dict[str, Any]]) -> list[str]:
    """``amorsyn reproduce --status``: a count of the finished evaluations, one line per part, then the
    extra parts of the report (if the problem has any)."""
    extra = [r for r in rows if r.get("extra")]
    rows = [r for r in rows if not r.get("extra")]
    done = sum(r["state"] == "done" for r in rows if r["method"] != "surrogate")
    parts = sum(r["method"] != "surrogate" for r in rows)
    lines = [f"{repro.out} ({repro.problem_name}, preset {repro.preset_name}): {done} of {parts} evaluations done"]
    lines += [_status_line(r) for r in rows]
    if extra:
        lines.append(f"extra parts of the report: {sum(r['state'] == 'done' for r in extra)} of {len(extra)} done")
        width = max(34, *(len(r["method"]) + 1 for r in extra))
        lines += [_status_line(r, width) for r in extra]
    return lines


def _status_line(r: dict[str, Any], width: int = 34) -> str:
    where = f"seed {r['seed']}" + ("" if r["reg_weight"] is None else f"  reg {r['reg_weight']:g}")
    state = r["state"]
    if state == "done" and r.get("value") is not None:
        state += f"  {r['metric']} = {r['value']:.4g}"
    elif state == "training":
        state += f"  epoch {r['epoch']}/{r['epochs']}"
    elif state == "in progress":
        state += f"  {r['goals_done']} goals done"
    return f"  {where:<16} {r['method']:<{width}} {state}"

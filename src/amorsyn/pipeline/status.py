"""Where every part of a reproduce directory stands, read without changing anything."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..problem import true_realization_model
from ..runs import TRAINING_STATE, RunDir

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
    ``trained`` (model saved, evaluation pending) or ``to do``.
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
        rows.append({"seed": seed, "reg_weight": None, "method": "surrogate",
                     **model_state(seed, "surrogate", None, preset.surrogate.epochs)})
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
    return rows

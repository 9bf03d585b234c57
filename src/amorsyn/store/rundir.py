"""The layout of a reproduce run directory: where each network, part and extra part of a run lives."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import CheckpointError as CheckpointError
from .checkpoints import MODEL_FILE


def format_weight(reg: float) -> str:
    """A regularizer weight as it appears in directory names and tables (``0.05``, ``1.5``, ``1``)."""
    return f"{reg:g}"


class RunDir:
    """Where everything of one reproduce directory lives: the public layout its readers rely on.

    Layout::

        ROOT/preset.json                          the preset the directory was made with
        ROOT/data/                                dataset shards
        ROOT/runs/seed-S/surrogate/               surrogate of a seed (shared by every weight)
        ROOT/runs/seed-S/reg-R/METHOD/            a method's trained network (encoders, direct-learning)
        ROOT/runs/seed-S/reg-R/encoder-refined/rounds/   its finished refinement rounds, while they run
        ROOT/runs/ensembles/NAME.pt, NAME.json    an ensemble in training: resume file, member list
        ROOT/parts/seed-S/reg-R/METHOD.json       true-simulator evaluation of one method (its part)
        ROOT/parts/seed-S/reg-R/METHOD.KIND.npy   arrays beside it: theta, true_cost, surrogate_cost
        ROOT/extra/seed-S/reg-R/NAME.json         an extra part (:class:`amorsyn.config.ExtraPart`):
                                                  what it is, its metrics and timing
        ROOT/extra/seed-S/reg-R/NAME.KIND.npy     arrays beside it: theta, u (true realizations), g
                                                  (its goals), seconds (per goal)
        ROOT/extra/seed-S/reg-R/NAME.partial.npz  a per-goal run in progress: theta, seconds so far
        ROOT/results.json, ROOT/results.md, ROOT/figures/

    Extra parts live apart from ``parts/`` so they never enter the method tables.
    """

    def __init__(self, root: Path | str):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"RunDir({str(self.root)!r})"

    @property
    def data(self) -> Path:
        return self.root / "data"

    @property
    def preset_file(self) -> Path:
        return self.root / "preset.json"

    @property
    def results_json(self) -> Path:
        return self.root / "results.json"

    @property
    def results_md(self) -> Path:
        return self.root / "results.md"

    @property
    def figures(self) -> Path:
        return self.root / "figures"

    def model(self, seed: int, method: str, reg: float | None = None) -> Path:
        """The run directory of a trained network; ``reg`` None for the seed's surrogate."""
        base = self.root / "runs" / f"seed-{seed}"
        return base / method if reg is None else base / f"reg-{format_weight(reg)}" / method

    def has_model(self, seed: int, method: str, reg: float | None = None) -> bool:
        return (self.model(seed, method, reg) / MODEL_FILE).is_file()

    @property
    def ensembles(self) -> Path:
        return self.root / "runs" / "ensembles"

    def part(self, seed: int, reg: float, method: str, kind: str = "json") -> Path:
        """A part's file: its evaluation (``json``) or an array beside it (``theta.npy``, ...)."""
        return self.root / "parts" / f"seed-{seed}" / f"reg-{format_weight(reg)}" / f"{method}.{kind}"

    def has_part(self, seed: int, reg: float, method: str) -> bool:
        return self.part(seed, reg, method).is_file()

    def read_part(self, seed: int, reg: float, method: str) -> dict[str, Any] | None:
        """A finished part's evaluation record, or None."""
        path = self.part(seed, reg, method)
        return json.loads(path.read_text()) if path.is_file() else None

    def part_array(self, seed: int, reg: float, method: str, kind: str = "theta") -> Any:
        """An array kept beside a part (``theta``, ``true_cost``, ``surrogate_cost``, ``primary``: each
        goal's primary metric), or None."""
        import numpy as np

        path = self.part(seed, reg, method, f"{kind}.npy")
        return np.load(path) if path.is_file() else None

    def extra(self, seed: int, reg: float, name: str, kind: str = "json") -> Path:
        """An extra part's file: its record (``json``), an array beside it (``theta.npy``, ``u.npy``,
        ``g.npy``, ``seconds.npy``) or the progress of a per-goal run (``partial.npz``)."""
        return self.root / "extra" / f"seed-{seed}" / f"reg-{format_weight(reg)}" / f"{name}.{kind}"

    def has_extra(self, seed: int, reg: float, name: str) -> bool:
        return self.extra(seed, reg, name).is_file()

    def read_extra(self, seed: int, reg: float, name: str) -> dict[str, Any] | None:
        """A finished extra part's record, or None."""
        path = self.extra(seed, reg, name)
        return json.loads(path.read_text()) if path.is_file() else None

    def extra_array(self, seed: int, reg: float, name: str, kind: str) -> Any:
        """An array of a finished extra part (``theta``, ``u``, ``g``, ``seconds``), or None."""
        import numpy as np

        if not self.has_extra(seed, reg, name):
            return None
        path = self.extra(seed, reg, name, f"{kind}.npy")
        return np.load(path) if path.is_file() else None

    def part_records(self) -> list[dict[str, Any]]:
        """Every finished part's evaluation record, in path order."""
        root = self.root / "parts"
        return [json.loads(p.read_text()) for p in sorted(root.glob("seed-*/reg-*/*.json"))] if root.exists() else []


TRAINING_STATE = "training-state.pt"
"""Per-epoch resume file of a model being trained, beside where its checkpoint will be."""

REFINEMENT_ROUNDS = "rounds"
"""Directory of a refined encoder's finished refinement rounds while they run (resume only)."""

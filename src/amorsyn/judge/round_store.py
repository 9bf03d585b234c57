"""Refinement rounds kept on disk, one file per round, so a run resumes where it stopped.

Round ``k`` is written to ``round-{k:03d}.pt`` once it is complete (atomically: a reader sees the
whole file or none): its report, the samples it simulated and the two networks' weights after
its fine-tuning. Rounds draw their seeds from their number alone, so resuming from round ``k``
gives the same networks, bit for bit, as never having stopped, and a finished run given more
rounds goes on from its last one. Each file records the settings it was made with; a directory
made with others is refused rather than silently mixed in.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..data.dataset import Dataset
from ..data.files import atomic_write_bytes
from ..errors import CheckpointError

FORMAT = "amorsyn-refinement-round-1"
_FIELDS = ("theta", "u", "g", "index")


@dataclass
class SavedRound:
    """One finished round: its report (as a dict), its samples by name, and the networks' weights."""

    report: dict[str, Any]
    parts: dict[str, Dataset]
    surrogate: dict[str, torch.Tensor]
    encoder: dict[str, torch.Tensor]


def round_path(directory: Path, k: int) -> Path:
    return Path(directory) / f"round-{k:03d}.pt"


def save_round(
    directory: Path,
    k: int,
    settings: dict[str, Any],
    report: dict[str, Any],
    parts: dict[str, Dataset],
    surrogate: nn.Module,
    encoder: nn.Module,
) -> None:
    """Write round ``k`` (counted from 1) into ``directory``."""
    payload = {
        "format": FORMAT,
        "round": k,
        "settings": _canonical(settings),
        "report": dict(report),
        "parts": {name: _tensors(part) for name, part in parts.items()},
        "surrogate": surrogate.state_dict(),
        "encoder": encoder.state_dict(),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(round_path(directory, k), buffer.getvalue())


def load_rounds(directory: Path, settings: dict[str, Any] | None, limit: int) -> list[SavedRound]:
    """The finished rounds 1, 2, ... found in ``directory``, at most ``limit``, stopping at the first
    missing one. ``settings``: those the rounds must have been made with (None: round 1's, to read
    a finished run's rounds back).

    Raises:
        CheckpointError: a round file that cannot be read or was made with other settings.
    """
    rounds: list[SavedRound] = []
    wanted = None if settings is None else _canonical(settings)
    for k in range(1, limit + 1):
        path = round_path(directory, k)
        if not path.is_file():
            break
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # torch raises many kinds for a damaged file
            raise CheckpointError(f"cannot read {path} ({e}); remove it to run that round again") from None
        if not isinstance(payload, dict) or payload.get("format") != FORMAT or payload.get("round") != k:
            raise CheckpointError(f"{path} is not refinement round {k}; remove it to run that round again")
        wanted = payload["settings"] if wanted is None else wanted
        if payload["settings"] != wanted:
            raise CheckpointError(
                f"{path} was made with other refinement settings ({_difference(payload['settings'], wanted)}); "
                "use another directory or remove its rounds"
            )
        parts = {name: _dataset(arrays) for name, arrays in payload["parts"].items()}
        rounds.append(SavedRound(payload["report"], parts, payload["surrogate"], payload["encoder"]))
    return rounds


def _canonical(settings: dict[str, Any]) -> str:
    """Settings as sorted JSON, so tuples and lists compare alike and the file needs no pickling."""
    return json.dumps(settings, sort_keys=True, default=str)


def _difference(saved: str, wanted: str) -> str:
    a, b = json.loads(saved), json.loads(wanted)
    keys = sorted(key for key in set(a) | set(b) if a.get(key) != b.get(key))
    return "; ".join(f"{key}: {a.get(key)!r} there, {b.get(key)!r} here" for key in keys)


def _tensors(part: Dataset) -> dict[str, Any]:
    arrays: dict[str, Any] = {name: torch.from_numpy(np.ascontiguousarray(getattr(part, name))) for name in _FIELDS}
    arrays["n_failed"] = int(part.n_failed)
    return arrays


def _dataset(arrays: dict[str, Any]) -> Dataset:
    theta, u, g, index = (arrays[name].numpy() for name in _FIELDS)
    return Dataset(theta, u, g, index, int(arrays["n_failed"]))

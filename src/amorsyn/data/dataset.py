"""Datasets of (design, realization, goal) and their resumable, parallel generation.

A dataset directory holds ``dataset.json`` (what was asked for) and shards ``shard-000123.npz``,
each written atomically (temporary file + rename). Shard ``k`` draws its designs and goals from a
generator seeded by ``(seed, k)``, so the data depend on the seed alone, never on how many workers
or machines produced them, and an interrupted run resumes by computing only the missing shards.

Simulation runs on any ``concurrent.futures``-style executor: local processes by default, or a
Dask cluster through ``distributed.Client(address).get_executor()``.

Data simulated elsewhere come in through :func:`import_arrays` (module :mod:`amorsyn.data.importing`),
which writes the same directory layout with ``"source": "imported"`` and, optionally, the split
later commands use (:mod:`amorsyn.data.splits`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from .shards import DIGESTS, ShardError, read_shard

MANIFEST = "dataset.json"
FORMAT = "amorsyn-dataset-1"


@dataclass(frozen=True)
class Dataset:
    """Stacked samples of successful simulations, in generation order.

    Attributes:
        theta: designs, ``(n, *design_shape)``.
        u: realizations from the true simulator, ``(n, *realization_shape)``.
        g: goals, ``(n, *goal_shape)``.
        index: position of each sample in the generation order (failed samples leave gaps).
        n_failed: number of samples whose simulation failed (recorded, not included).
    """

    theta: np.ndarray
    u: np.ndarray
    g: np.ndarray
    index: np.ndarray
    n_failed: int = 0

    def __len__(self) -> int:
        return len(self.theta)

    def subset(self, rows: slice | np.ndarray) -> Dataset:
        return Dataset(self.theta[rows], self.u[rows], self.g[rows], self.index[rows], 0)

    def split(self, sizes: Sequence[int]) -> tuple[Dataset, Dataset, Dataset]:
        """Split by position into (train, val, test) of the given sizes (the paper's rule).

        Sizes are scaled down proportionally when failures left fewer samples.
        """
        sizes = tuple(int(s) for s in sizes)
        total = sum(sizes)
        if total > len(self):
            scale = len(self) / total
            sizes = (int(sizes[0] * scale), int(sizes[1] * scale), 0)
            sizes = (sizes[0], sizes[1], len(self) - sizes[0] - sizes[1])
        a, b = sizes[0], sizes[0] + sizes[1]
        return self.subset(slice(0, a)), self.subset(slice(a, b)), self.subset(slice(b, b + sizes[2]))

    @staticmethod
    def concatenate(parts: Iterable[Dataset]) -> Dataset:
        parts = list(parts)
        return Dataset(
            np.concatenate([p.theta for p in parts]),
            np.concatenate([p.u for p in parts]),
            np.concatenate([p.g for p in parts]),
            np.concatenate([p.index for p in parts]),
            sum(p.n_failed for p in parts),
        )


def read_manifest(directory: Path) -> dict[str, Any]:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise DataError(f"{directory} is not an amorsyn dataset (no {MANIFEST})")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read {path}: {e}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DataError(f"{path} is not an amorsyn dataset manifest")
    return manifest


def shard_path(directory: Path, k: int) -> Path:
    return Path(directory) / f"shard-{k:06d}.npz"


def load(directory: Path) -> Dataset:
    """Load a complete dataset; failed samples are counted in ``n_failed`` and left out.

    Every shard is checked first (:func:`amorsyn.data.shards.read_shard`: digest, identity, shapes,
    finite values).

    Raises:
        DataError: missing, foreign, incomplete or corrupt dataset, naming the file.
    """

    directory = Path(directory)
    manifest = read_manifest(directory)
    sizes = shard_sizes(manifest["n"], manifest["shard_size"])
    parts = []
    missing = [k for k in range(len(sizes)) if not shard_path(directory, k).is_file()]
    if missing:
        raise DataError(
            f"{directory} is incomplete: {len(missing)} of {len(sizes)} shards missing; "
            "rerun the same generate command to resume"
        )
    start = 0
    for k, size in enumerate(sizes):
        path = shard_path(directory, k)
        try:
            shard = read_shard(path, manifest, k, start, start + size, require_listed=DIGESTS in manifest)
        except ShardError as e:
            again = "rerun the same generate command to repair it" if manifest.get("source") != "imported" else ""
            raise ShardError(f"{e}; {again or 'import the data again'}") from None
        ok = shard.ok
        index = np.arange(start, start + size)[ok]
        parts.append(Dataset(shard.theta[ok], shard.u[ok], shard.g[ok], index, int((~ok).sum())))
        start += size
    dataset = Dataset.concatenate(parts)
    if len(dataset) == 0:
        raise DataError(
            f"every one of the {dataset.n_failed} simulations in {directory} failed (amorsyn.data.failures lists why)"
        )
    return dataset


def failures(directory: Path) -> list[tuple[int, str]]:
    """(sample index, error message) of every recorded failure in a dataset."""
    manifest = read_manifest(directory)
    out, start = [], 0
    for k, size in enumerate(shard_sizes(manifest["n"], manifest["shard_size"])):
        with np.load(shard_path(directory, k), allow_pickle=False) as z:
            ok, errors = z["ok"], z["errors"]
        out += [(start + int(i), str(errors[i])) for i in np.flatnonzero(~ok)]
        start += size
    return out


def shard_sizes(n: int, shard_size: int) -> list[int]:
    """Samples per shard: ``shard_size`` each, the last one the rest."""
    return [min(shard_size, n - start) for start in range(0, n, shard_size)]

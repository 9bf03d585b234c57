"""Data: datasets of (design, realization, goal), their sharded resumable generation on local
processes or Dask, imported arrays, splits and atomic files."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._exports import lazy_exports
from ..errors import DataError as DataError

if TYPE_CHECKING:
    from .dataset import Dataset, failures, load, read_manifest, shard_sizes
    from .files import atomic_save_npy, atomic_torch_save, atomic_write_bytes, atomic_write_text
    from .generation import (
        check_generate_arguments,
        dataset_manifest,
        default_shard_size,
        generate,
        shard_rng,
        simulate,
        simulate_shard,
        simulate_with_errors,
        write_shard,
    )
    from .importing import import_arrays

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "Dataset": "dataset",
        "failures": "dataset",
        "generate": "generation",
        "load": "dataset",
        "read_manifest": "dataset",
        "simulate": "generation",
        "simulate_with_errors": "generation",
        "import_arrays": "importing",
        "write_shard": "generation",
        "shard_rng": "generation",
        "simulate_shard": "generation",
        "dataset_manifest": "generation",
        "default_shard_size": "generation",
        "check_generate_arguments": "generation",
        "shard_sizes": "dataset",
        "atomic_save_npy": "files",
        "atomic_torch_save": "files",
        "atomic_write_bytes": "files",
        "atomic_write_text": "files",
    },
)

__all__ = [
    "write_shard",
    "shard_rng",
    "simulate_shard",
    "dataset_manifest",
    "default_shard_size",
    "check_generate_arguments",
    "shard_sizes",
    "atomic_save_npy",
    "atomic_torch_save",
    "atomic_write_bytes",
    "atomic_write_text",
    "DataError",
    "Dataset",
    "failures",
    "generate",
    "import_arrays",
    "load",
    "read_manifest",
    "simulate",
    "simulate_with_errors",
]

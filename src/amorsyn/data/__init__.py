"""Data: datasets of (design, realization, goal), their sharded resumable generation on local
processes or Dask, imported arrays, splits and atomic files."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._exports import lazy_exports
from ..errors import DataError as DataError

if TYPE_CHECKING:
    from .dataset import Dataset, failures, generate, load, read_manifest, simulate, simulate_with_errors
    from .importing import import_arrays

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "Dataset": "dataset",
        "failures": "dataset",
        "generate": "dataset",
        "load": "dataset",
        "read_manifest": "dataset",
        "simulate": "dataset",
        "simulate_with_errors": "dataset",
        "import_arrays": "importing",
    },
)

__all__ = [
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

"""Bring an existing dataset: arrays of designs and true realizations simulated elsewhere.

:func:`import_arrays` (``amorsyn import`` on the command line; also ``amorsyn.data.import_arrays``)
validates the arrays as generated data are validated and writes a dataset directory in the
layout :func:`amorsyn.data.generate` writes, so ``load``, ``train`` and ``evaluate`` take it as
they take a generated one.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..errors import DataError, ProblemError
from ..problem.base import AbstractProblem
from . import splits
from .dataset import MANIFEST, shard_sizes
from .files import process_umask
from .generation import dataset_manifest, default_shard_size, shard_rng, write_shard
from .shards import DIGESTS, load_npy

GOAL_SEED = 0
"""Seed of the goal streams when goals are computed: shard k draws from ``shard_rng(0, k, 1)``, as
``generate(seed=0)`` does, so importing a generated dataset's designs and realizations gives
back its goals."""


def import_arrays(
    problem: AbstractProblem,
    designs: npt.ArrayLike | str | os.PathLike,
    realizations: npt.ArrayLike | str | os.PathLike,
    out: str | os.PathLike,
    *,
    goals: npt.ArrayLike | str | os.PathLike | None = None,
    split: tuple[int, int, int] | None = None,
    shuffle_seed: int | None = None,
    split_file: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Write designs and their true realizations (arrays or ``.npy`` paths) as a dataset in ``out``.

    Args:
        designs: ``(n, *design_shape)``, numeric, finite, inside the problem's hard ``design_bounds()``.
        realizations: ``(n, *realization_shape)``, numeric, finite.
        goals: ``(n, *goal_shape)``; default ``problem.goal(theta, u, rng)`` computed per shard
            with seeded generators (deterministic, see :data:`GOAL_SEED`).
        split: (train, val, test) counts, by position, or of the rows shuffled with ``shuffle_seed``.
        split_file: JSON ``{"train": [...], "val": [...], "test": [...]}`` of disjoint row indices.
            Neither: no split is recorded and later commands use their default.

    Returns:
        A summary: ``n``, ``out``, ``split`` (the recorded split or None), ``goals`` ("given" or
        "computed").

    Raises:
        ProblemError: an array of the wrong shape or dtype, a non-finite row or a design outside the
            bounds (naming the file and its first bad row).
        DataError / SplitError: ``out`` already holds something; unreadable files; a bad split.
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DataError(f"{out} already exists; import into a new directory")
    theta = _validated(problem.check_designs, designs, "designs")
    u = _validated(problem.check_realizations, realizations, "realizations")
    n = len(theta)
    if n == 0:
        raise DataError(f"{_name(designs, 'designs')} holds no designs")
    if len(u) != n:
        raise DataError(f"{n} designs but {len(u)} realizations: one realization per design")
    if goals is not None:
        g = _validated(problem.check_goals, goals, "goals")
        if len(g) != n:
            raise DataError(f"{n} designs but {len(g)} goals: one goal per design")
    recorded = _split(n, split, shuffle_seed, split_file)
    shard_size = default_shard_size(n)
    starts = np.cumsum([0, *shard_sizes(n, shard_size)])
    if goals is None:
        g = np.concatenate(
            [_computed_goals(problem, theta[a:b], u[a:b], k) for k, (a, b) in enumerate(pairwise(starts))]
        )
    manifest = {
        **dataset_manifest(problem, n, GOAL_SEED, shard_size),
        "source": "imported",
        "split": recorded,
        "files": {
            k: _name(v, "array")
            for k, v in (("designs", designs), ("realizations", realizations), ("goals", goals))
            if v is not None
        },
    }
    _write_atomically(out, manifest, theta, u, g, starts)
    return {"n": n, "out": str(out), "split": recorded, "goals": "given" if goals is not None else "computed"}


def _name(source: Any, what: str) -> str:
    return str(source) if isinstance(source, (str, os.PathLike)) else what


def _validated(check: Any, source: Any, what: str) -> np.ndarray:
    """The array of ``source`` (array-like or a ``.npy`` path) checked by ``check``; errors name the file."""
    name = _name(source, what)
    if not isinstance(source, (str, os.PathLike)):
        array = np.asarray(source)
    else:
        array = load_npy(Path(source), what)
    try:
        return check(array)
    except ProblemError as e:
        raise ProblemError(f"{name}: {e}") from None


def _split(
    n: int, split: tuple[int, int, int] | None, shuffle_seed: int | None, split_file: str | os.PathLike | None
) -> dict[str, Any] | None:
    if split_file is not None and split is not None:
        raise splits.SplitError("give a split file or split counts, not both")
    if split_file is not None:
        if shuffle_seed is not None:
            raise splits.SplitError("a shuffle seed applies to split counts, not to a split file")
        return splits.read_split_file(Path(split_file), n)
    if split is None:
        if shuffle_seed is not None:
            raise splits.SplitError("a shuffle seed needs split counts (--split TRAIN,VAL,TEST)")
        return None
    return splits.by_counts(tuple(split), n, shuffle_seed)


def _computed_goals(problem: AbstractProblem, theta: np.ndarray, u: np.ndarray, shard: int) -> np.ndarray:
    g = np.asarray(problem.goal(theta, u, shard_rng(GOAL_SEED, shard, 1)))
    try:
        return problem.check_goals(g)
    except ProblemError as e:
        raise ProblemError(f"goals computed by {type(problem).__name__}.goal: {e}") from None


def _write_atomically(
    out: Path, manifest: dict[str, Any], theta: np.ndarray, u: np.ndarray, g: np.ndarray, starts: np.ndarray
) -> None:
    """Write the whole directory beside ``out`` and rename it into place: readers see no dataset or
    all of it, and a failed import leaves nothing behind."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        tmp.chmod(0o777 & ~process_umask())  # mkdtemp makes 0700; the dataset gets the usual mode
        digests = {}
        for k, (a, b) in enumerate(pairwise(starts)):
            ok = np.ones(b - a, dtype=bool)
            digest = write_shard(tmp, manifest, k, int(a), theta[a:b], u[a:b], g[a:b], ok, [""] * (b - a))
            digests[f"shard-{k:06d}.npz"] = digest
        (tmp / MANIFEST).write_text(_manifest_text({**manifest, DIGESTS: digests}))
        if out.is_dir():
            out.rmdir()  # empty (checked above): rename cannot replace a directory on every platform
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _manifest_text(manifest: dict[str, Any]) -> str:
    """The manifest as ``generate`` writes it, with each of the split's index lists on one line
    (one line per index would make the file of a large dataset tens of thousands of lines long)."""
    split = manifest.get("split")
    text = json.dumps({**manifest, "split": None}, indent=2)
    if split is None:
        return text
    parts = ",\n".join(f"    {json.dumps(k)}: {json.dumps(v)}" for k, v in split.items())
    return text.replace('"split": null', '"split": {\n' + parts + "\n  }", 1)

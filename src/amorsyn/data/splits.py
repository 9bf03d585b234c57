"""Train / validation / test splits, and where the command line finds the one to use.

A split is a JSON object in one of two forms:

* ``{"sizes": [TRAIN, VAL, TEST]}``: by position among the loaded samples (the paper's rule,
  :meth:`amorsyn.data.Dataset.split`; scaled down when failures left fewer samples);
* ``{"train": [...], "val": [...], "test": [...]}``: disjoint lists of sample indices (rows of the
  imported arrays, or positions in a generated dataset's generation order).

A dataset records one in ``dataset.json`` (``amorsyn import --split-file`` or ``--split``), a
trained run the one it was trained with in ``run.json``; a ``"from"`` key says where it came from.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SplitError as SplitError
from .dataset import read_manifest

PARTS = ("train", "val", "test")
DEFAULT = "the default: 90/5/5 % by position"


def default_sizes(n: int) -> tuple[int, int, int]:
    """90/5/5 % by position, at least one validation and one test sample."""
    val = max(1, n // 20)
    return n - 2 * val, val, val


def parse_sizes(text: str, flag: str = "--split") -> tuple[int, int, int]:
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        sizes = ()
    if len(sizes) != 3 or min(sizes) < 0:
        raise SplitError(f"{flag} expects TRAIN,VAL,TEST sample counts, got {text!r}")
    train, val, test = sizes
    return train, val, test


def check_indices(split: Any, n: int) -> dict[str, list[int]]:
    """The three index lists of ``split``, checked: integers, in ``range(n)``, disjoint."""
    if not isinstance(split, dict) or set(split) != set(PARTS):
        raise SplitError("a split must be a JSON object with the lists train, val and test (row indices)")
    out: dict[str, list[int]] = {}
    owner: dict[int, str] = {}
    for part in PARTS:
        rows = split[part]
        if not isinstance(rows, list) or not all(isinstance(r, int) and not isinstance(r, bool) for r in rows):
            raise SplitError(f"the split's {part} must be a list of integer row indices")
        for r in rows:
            if not 0 <= r < n:
                raise SplitError(f"row {r} is out of range ({n} rows)")
            if r in owner:
                where = f"twice in {part}" if owner[r] == part else f"in both {owner[r]} and {part}"
                raise SplitError(f"row {r} is {where}")
            owner[r] = part
        out[part] = list(rows)
    return out


def read_split_file(path: Path, n: int) -> dict[str, list[int]]:
    path = Path(path)
    try:
        split = json.loads(path.read_text())
    except OSError as e:
        raise SplitError(f"cannot read the split file {path}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise SplitError(f"{path}: not JSON ({e.msg}, line {e.lineno})") from None
    try:
        return check_indices(split, n)
    except SplitError as e:
        raise SplitError(f"{path}: {e}") from None


def by_counts(sizes: Sequence[int], n: int, shuffle_seed: int | None = None) -> dict[str, Any]:
    """A split of ``n`` rows by counts: by position, or of the rows shuffled with ``shuffle_seed``."""
    sizes = tuple(int(s) for s in sizes)
    if len(sizes) != 3 or min(sizes) < 0:
        raise SplitError(f"a split by counts needs three counts >= 0, got {sizes}")
    if sum(sizes) > n:
        raise SplitError(f"split {','.join(map(str, sizes))} asks for {sum(sizes)} rows, the data have {n}")
    if shuffle_seed is None:
        return {"sizes": list(sizes)}
    rows = np.random.default_rng(int(shuffle_seed)).permutation(n)
    a, b = sizes[0], sizes[0] + sizes[1]
    return {
        "train": rows[:a].tolist(),
        "val": rows[a:b].tolist(),
        "test": rows[b : b + sizes[2]].tolist(),
        "shuffle_seed": int(shuffle_seed),
    }


def describe(split: dict[str, Any] | None) -> str:
    """One line on a recorded split: ``split 400/50/50 shuffled with seed 1``."""
    if split is None:
        return f"no split ({DEFAULT})"
    sizes = split["sizes"] if "sizes" in split else [len(split[p]) for p in PARTS]
    how = (
        "by position"
        if "sizes" in split
        else f"shuffled with seed {split['shuffle_seed']}"
        if "shuffle_seed" in split
        else "of listed rows"
    )
    return f"split {'/'.join(map(str, sizes))} {how}"


def apply_split(dataset: Any, split: dict[str, Any]) -> tuple[Any, Any, Any]:
    """(train, val, test) of a loaded :class:`~amorsyn.data.Dataset` under a recorded split."""
    if "sizes" in split:
        sizes = split["sizes"]
        if not isinstance(sizes, list) or len(sizes) != 3 or not all(_count(c) for c in sizes):
            raise SplitError(f"a split's sizes must be three whole counts >= 0, got {sizes!r}")
        if sum(sizes) > len(dataset):
            raise SplitError(
                f"split {','.join(map(str, sizes))} asks for {sum(sizes)} rows, the data have {len(dataset)}"
            )
        return dataset.split(tuple(sizes))
    parts, owner = [], {}
    for part in PARTS:
        try:
            rows = np.asarray(split[part], dtype=np.int64).reshape(-1)
        except (KeyError, TypeError, ValueError):
            raise SplitError(
                f"a split needs sizes or the lists train, val and test, got keys {sorted(split)}"
            ) from None
        for r in rows.tolist():  # a hand-edited split must not test on rows it trains on
            if r in owner:
                where = f"twice in {part}" if owner[r] == part else f"in both {owner[r]} and {part}"
                raise SplitError(f"row {r} is {where}")
            owner[r] = part
        pos = np.minimum(np.searchsorted(dataset.index, rows), max(len(dataset) - 1, 0))
        missing = rows[dataset.index[pos] != rows] if len(rows) else rows
        if len(missing):
            raise SplitError(
                f"the split's {part} names sample {int(missing[0])}, which the dataset does not hold "
                f"({len(dataset)} samples{', some failed' if dataset.n_failed else ''})"
            )
        parts.append(dataset.subset(pos))
    return parts[0], parts[1], parts[2]


def _count(c: Any) -> bool:
    return isinstance(c, int) and not isinstance(c, bool) and c >= 0


def dataset_split(data_dir: Path) -> dict[str, Any] | None:
    """The split a dataset directory records, or None."""

    return read_manifest(Path(data_dir)).get("split")


def run_split(run_dir: Path) -> dict[str, Any] | None:
    """The split a trained run recorded in its ``run.json``, or None (runs from before splits were
    recorded)."""
    path = Path(run_dir)
    path = (path.parent if path.is_file() else path) / "run.json"
    try:
        return json.loads(path.read_text()).get("split")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None


def choose(
    dataset: Any, data_dir: Path, option: str | None, run_dir: Path | None = None
) -> tuple[tuple[Any, Any, Any], dict[str, Any], str]:
    """The split a command uses: ``--split`` if given, else the one recorded with the model (run
    directory ``run_dir``), else the dataset's, else the default. Returns the three parts, the split
    as recorded (with ``"from"``) and a line saying which it is."""
    recorded = run_split(run_dir) if run_dir is not None else None
    if option:
        split, source, where = {"sizes": list(parse_sizes(option))}, "--split", "from --split"
    elif recorded is not None and run_dir is not None:  # a recorded split implies a run directory
        split, source, where = recorded, "model", f"recorded with the model in {Path(run_dir)}"
    elif (recorded := dataset_split(data_dir)) is not None:
        split, source, where = recorded, "dataset", f"recorded with the dataset in {Path(data_dir)}"
    else:
        split, source, where = {"sizes": list(default_sizes(len(dataset)))}, "default", f"({DEFAULT})"
    split = {k: v for k, v in split.items() if k != "from"}
    try:
        parts = apply_split(dataset, split)
    except SplitError as e:
        raise SplitError(f"the split {where} does not fit {data_dir}: {e}") from None
    line = f"split {'/'.join(str(len(p)) for p in parts)} {where}"
    return parts, {"from": source, **split}, line

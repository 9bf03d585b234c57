"""Train / validation / test splits: their two forms, their checks and how a dataset takes them.

The command line's use of recorded splits (import, train, evaluate) is tested in test_importing.py.
"""

import json

import numpy as np
import pytest

from amorsyn.data.dataset import Dataset
from amorsyn.data.splits import (
    SplitError,
    apply_split,
    by_counts,
    check_indices,
    default_sizes,
    describe,
    parse_sizes,
    read_split_file,
    run_split,
)


def _dataset(index):
    index = np.asarray(index)
    x = index.astype(float)[:, None]
    return Dataset(x, 2 * x, 3 * x, index, n_failed=0)


def test_default_sizes_keep_a_validation_and_a_test_sample():
    assert default_sizes(1000) == (900, 50, 50)
    assert default_sizes(10) == (8, 1, 1)


def test_sizes_parse_from_the_command_line_or_are_refused_naming_the_flag():
    assert parse_sizes("8,1,1") == (8, 1, 1)
    for bad in ("8,1", "8,1,x", "8,-1,1"):
        with pytest.raises(SplitError, match="--split expects TRAIN,VAL,TEST"):
            parse_sizes(bad)


def test_by_counts_is_by_position_unless_shuffled_with_a_seed():
    assert by_counts((3, 1, 1), 6) == {"sizes": [3, 1, 1]}
    shuffled = by_counts((3, 1, 1), 6, shuffle_seed=4)
    rows = shuffled["train"] + shuffled["val"] + shuffled["test"]
    assert len(rows) == len(set(rows)) == 5 and set(rows) <= set(range(6)) and shuffled["shuffle_seed"] == 4
    assert by_counts((3, 1, 1), 6, shuffle_seed=4) == shuffled  # the same seed, the same rows
    with pytest.raises(SplitError, match="asks for 7 rows, the data have 6"):
        by_counts((5, 1, 1), 6)


@pytest.mark.parametrize(
    "split, message",
    [
        ({"train": [0], "val": [1]}, "lists train, val and test"),
        ({"train": [0, 1.5], "val": [], "test": []}, "train must be a list of integer row indices"),
        ({"train": [0, True], "val": [], "test": []}, "train must be a list of integer row indices"),
        ({"train": [0], "val": [7], "test": []}, "row 7 is out of range"),
        ({"train": [0, 0], "val": [], "test": []}, "row 0 is twice in train"),
        ({"train": [0], "val": [1], "test": [0]}, "row 0 is in both train and test"),
    ],
)
def test_index_lists_are_checked(split, message):
    with pytest.raises(SplitError, match=message):
        check_indices(split, 5)


def test_a_split_file_is_read_and_checked(tmp_path):
    path = tmp_path / "split.json"
    path.write_text(json.dumps({"train": [2, 0], "val": [1], "test": [3]}))
    assert read_split_file(path, 4) == {"train": [2, 0], "val": [1], "test": [3]}
    path.write_text("{not json")
    with pytest.raises(SplitError, match="not JSON"):
        read_split_file(path, 4)
    with pytest.raises(SplitError, match="cannot read the split file"):
        read_split_file(tmp_path / "missing.json", 4)


def test_a_dataset_takes_either_form_by_its_generation_order():
    data = _dataset([0, 1, 2, 4, 5, 6])  # sample 3 failed
    train, val, test = apply_split(data, {"sizes": [4, 1, 1]})
    assert train.index.tolist() == [0, 1, 2, 4] and val.index.tolist() == [5] and test.index.tolist() == [6]
    train, val, test = apply_split(data, {"train": [6, 0], "val": [4], "test": [1]})
    assert train.index.tolist() == [6, 0] and train.theta[:, 0].tolist() == [6.0, 0.0]
    assert val.index.tolist() == [4] and test.index.tolist() == [1]
    with pytest.raises(SplitError, match="names sample 3, which the dataset does not hold"):
        apply_split(data, {"train": [3], "val": [], "test": []})


def test_a_split_is_described_in_one_line():
    assert describe(None).startswith("no split (the default")
    assert describe({"sizes": [8, 1, 1]}) == "split 8/1/1 by position"
    assert describe(by_counts((2, 1, 1), 5, shuffle_seed=1)) == "split 2/1/1 shuffled with seed 1"
    assert describe({"train": [0, 1], "val": [2], "test": [3]}) == "split 2/1/1 of listed rows"


def test_a_run_without_a_recorded_split_has_none(tmp_path):
    assert run_split(tmp_path) is None
    (tmp_path / "run.json").write_text(json.dumps({"split": {"sizes": [8, 1, 1]}}))
    assert run_split(tmp_path) == {"sizes": [8, 1, 1]}
    (tmp_path / "model.pt").write_bytes(b"")
    assert run_split(tmp_path / "model.pt") == {"sizes": [8, 1, 1]}  # a checkpoint file names its run

"""Atomic writes: all or nothing, the umask's mode, and outputs checked before the work."""

import os
import stat

import numpy as np
import pytest

from amorsyn.data import files


def test_atomic_writes_leave_the_old_file_or_the_new_one(tmp_path, monkeypatch):
    path = tmp_path / "sub" / "x.bin"
    files.atomic_write_bytes(path, b"old")

    def fail(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(OSError, match="No space"):
        files.atomic_write_bytes(path, b"new")
    assert path.read_bytes() == b"old" and [p.name for p in path.parent.iterdir()] == ["x.bin"]


def test_process_umask_is_read_without_changing_it():
    old = os.umask(0o037)
    try:
        assert files.process_umask() == 0o037
        assert files.process_umask() == 0o037
    finally:
        os.umask(old)


@pytest.mark.parametrize("umask", [0o002, 0o077])
def test_modes_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        files.atomic_save_npy(tmp_path / "a.npy", np.zeros(2))
        files.atomic_torch_save(tmp_path / "a.pt", {"x": 1})
    finally:
        os.umask(old)
    for name in ("a.npy", "a.pt"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask


def test_check_writable(tmp_path):
    files.check_writable(tmp_path / "new" / "deeper" / "out.json")  # parents are made later
    assert not (tmp_path / "new").exists()
    (tmp_path / "plain").write_text("")
    with pytest.raises(OSError, match="is not a directory"):
        files.check_writable(tmp_path / "plain" / "out.json", "results file")
    with pytest.raises(OSError, match="is a directory"):
        files.check_writable(tmp_path)
    with pytest.raises(OSError, match="cannot write results file /proc/x.json"):
        files.check_writable("/proc/x.json", "results file")

"""Atomic file writes: readers see the old file or the whole new one, never a part.

Files get the mode the process umask gives (``0o666 & ~umask``), as other tools' files do, although
they are written through ``mkstemp`` (which creates 0600) and renamed into place.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~process_umask())  # mkstemp makes 0600; files get the mode other tools give
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def process_umask() -> int:
    """The process umask, read without changing it where Linux allows (os.umask sets it to read it,
    which races with threads creating files)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_save_npy(path: Path, array: np.ndarray) -> None:
    import io

    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def atomic_torch_save(path: Path, obj: object) -> None:
    """``torch.save`` of ``obj`` to ``path``, atomically (checkpoints, training state)."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def check_writable(path: Path, what: str = "output") -> None:
    """Refuse an output path that cannot be written, before the work that would fill it is done.

    Tried, not guessed from permission bits (root passes those; a read-only mount does not): a
    temporary file is created and removed in the nearest existing directory above ``path``.
    """
    path = Path(path)
    if path.is_dir():
        raise OSError(f"{what} {path} is a directory, expected a file path")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OSError(f"cannot write {what} {path}: {parent} is not a directory")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise OSError(f"cannot write {what} {path}: {e.strerror or type(e).__name__}") from None


def check_writable_directory(path: Path, what: str = "output directory") -> None:
    """:func:`check_writable` for a directory to be created or filled: the directory itself if it
    exists, else the nearest existing one above it, must take a new file."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OSError(f"{what} {path} is a file, expected a directory")
    probe = path / ".amorsyn-write-check"
    try:
        check_writable(probe, what)
    except OSError as e:
        raise OSError(str(e).replace(str(probe), str(path))) from None

"""Shard files of a dataset directory: what each one holds, its digest, and the checks on reading it.

A shard ``shard-000123.npz`` holds the arrays ``theta``, ``u``, ``g``, ``ok``, ``errors`` and
``identity``: a JSON string saying what the shard is (problem, its options, seed, shard index,
sample range, array shapes). The manifest ``dataset.json`` lists the SHA-256 digest of every
finished shard under ``shard_sha256``. :func:`read_shard` checks a shard against both before
anything reads its numbers, so a damaged, foreign or substituted shard is named instead of being
used. Datasets written before identities and digests still read: what they lack is not checked.

:class:`WriterLock` keeps one writer per dataset directory (an OS lock on a file in it).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..errors import ShardError as ShardError
from .files import atomic_write_bytes

SHARD_FORMAT = "amorsyn-shard-1"
DIGESTS = "shard_sha256"
"""Manifest key: shard file name -> SHA-256 of its bytes, for every finished shard."""
LOCK_FILE = ".amorsyn-writer.lock"
ARRAYS = ("theta", "u", "g", "ok", "errors")


@dataclass(frozen=True)
class Shard:
    """The arrays of one verified shard; ``identity`` is None for a shard written before identities."""

    theta: np.ndarray
    u: np.ndarray
    g: np.ndarray
    ok: np.ndarray
    errors: np.ndarray
    identity: dict[str, Any] | None
    digest: str


def shard_name(k: int) -> str:
    return f"shard-{k:06d}.npz"


def shard_identity(manifest: dict[str, Any], k: int, start: int, stop: int) -> dict[str, Any]:
    """What shard ``k`` (samples ``start:stop``) of the dataset ``manifest`` describes must say it is."""
    return {
        "format": SHARD_FORMAT,
        "problem": manifest["problem"],
        "problem_config": manifest["problem_config"],
        "source": manifest.get("source", "generated"),
        "seed": manifest["seed"],
        "shard": k,
        "start": start,
        "stop": stop,
        "design_shape": manifest["design_shape"],
        "realization_shape": manifest["realization_shape"],
        "goal_shape": manifest["goal_shape"],
    }


def write_shard(path: Path, identity: dict[str, Any], **arrays: np.ndarray) -> str:
    """Write a shard atomically; returns the SHA-256 of its bytes (for the manifest)."""
    buf = io.BytesIO()
    # identity last: the members before it are laid out byte for byte as before identities existed
    np.savez(buf, **arrays, identity=np.asarray(json.dumps(identity, sort_keys=True)))  # pyright: ignore[reportArgumentType]
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def read_shard(
    path: Path, manifest: dict[str, Any], k: int, start: int, stop: int, *, require_listed: bool = True
) -> Shard:
    """Read shard ``k`` and check it: digest (if the manifest lists digests), identity (if the shard
    has one), shapes, and that every row marked ok is finite.

    ``require_listed``: a shard the manifest's digests leave out is refused (a loader); a writer
    resuming after a kill between a shard's rename and the manifest's update passes False.

    Raises:
        ShardError: naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise ShardError(f"shard {path} is missing")
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    digests = manifest.get(DIGESTS)
    if digests is not None:
        listed = digests.get(path.name)
        if listed is None and require_listed:
            raise ShardError(f"shard {path} is not listed in the manifest's digests")
        if listed is not None and listed != digest:
            raise ShardError(f"corrupt shard {path}: modified or damaged (its SHA-256 differs from the manifest's)")
    arrays, identity = _arrays(path, data)
    expected = shard_identity(manifest, k, start, stop)
    if identity is not None and identity != expected:
        diff = sorted(key for key in expected if identity.get(key) != expected[key])
        said = ", ".join(f"{key}={identity.get(key)!r} (expected {expected[key]!r})" for key in diff[:3])
        raise ShardError(f"shard {path} belongs to another dataset: {said}")
    size = stop - start
    shapes = {
        "theta": (size, *manifest["design_shape"]),
        "u": (size, *manifest["realization_shape"]),
        "g": (size, *manifest["goal_shape"]),
        "ok": (size,),
        "errors": (size,),
    }
    for name, shape in shapes.items():
        if arrays[name].shape != shape:
            raise ShardError(f"shard {path}: {name} has shape {arrays[name].shape}, expected {shape}")
        if name != "errors" and arrays[name].dtype.kind not in "fiub":
            raise ShardError(f"shard {path}: {name} has dtype {arrays[name].dtype}, expected numbers")
    ok = arrays["ok"].astype(bool)
    finite = np.ones(size, dtype=bool)
    for name in ("theta", "u", "g"):
        finite &= np.isfinite(arrays[name].reshape(size, -1)).all(axis=1)
    bad = np.flatnonzero(ok & ~finite)
    if len(bad):
        rows = ", ".join(str(start + int(i)) for i in bad[:5]) + (", ..." if len(bad) > 5 else "")
        raise ShardError(f"shard {path}: {len(bad)} samples marked ok hold NaN or infinite values (samples {rows})")
    return Shard(arrays["theta"], arrays["u"], arrays["g"], ok, arrays["errors"], identity, digest)


def _arrays(path: Path, data: bytes) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    if not data.startswith(b"PK\x03\x04"):
        raise ShardError(f"corrupt shard {path}: {describe_bytes(data)}, expected a NumPy .npz archive")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            missing = [name for name in ARRAYS if name not in z.files]
            if missing:
                raise ShardError(f"corrupt shard {path}: no {', '.join(missing)} array (not an amorsyn shard)")
            arrays = {name: z[name] for name in ARRAYS}
            raw = str(z["identity"]) if "identity" in z.files else None
    except ShardError:
        raise
    except Exception as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ShardError(f"corrupt shard {path}: {first}") from None
    if raw is None:
        return arrays, None
    try:
        identity = json.loads(raw)
        assert isinstance(identity, dict) and identity.get("format") == SHARD_FORMAT
    except Exception:
        raise ShardError(f"corrupt shard {path}: unreadable identity") from None
    return arrays, identity


def describe_bytes(data: bytes) -> str:
    """What a file starting with ``data`` is, in a few words (for messages about the wrong file)."""
    if data.startswith(b"\x93NUMPY"):
        return "a NumPy .npy array"
    if data.startswith(b"PK\x03\x04"):
        return "a zip archive (a NumPy .npz archive?)"
    if data[:1] == b"\x80" or data.startswith((b"(dp", b"(lp", b"ccopy_reg")):
        return "a Python pickle"
    if not data:
        return "an empty file"
    try:
        data[:4096].decode("utf-8")
    except UnicodeDecodeError:
        return "a binary file of unknown format"
    return "a text file"


def describe_file(path: Path) -> str:
    with open(path, "rb") as f:
        return describe_bytes(f.read(4096))


def load_npy(path: Path, what: str) -> np.ndarray:
    """The array of a ``.npy`` file; anything else (pickle, text, npz, object array) is refused in one
    line saying what the file is and what was expected."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{what} file {path} does not exist")
    kind = describe_file(path)
    if kind != "a NumPy .npy array":
        raise DataError(f"cannot read {what} from {path}: it is {kind}, expected a NumPy .npy array (numpy.save)")
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as e:
        if "pickle" in str(e):
            raise DataError(
                f"cannot read {what} from {path}: it holds Python objects (dtype object), expected numbers"
            ) from None
        raise DataError(f"cannot read {what} from {path}: {str(e).strip().splitlines()[0]}") from None
    except Exception as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DataError(f"cannot read {what} from {path}: {first}") from None


class WriterLock:
    """One writer per dataset directory: an exclusive ``flock`` on ``LOCK_FILE`` in it, held for the
    whole run. The OS drops it when the process dies (even by SIGKILL), so a lock never goes stale.
    Holding it also means no other process has temporary files in flight in the directory."""

    def __init__(self, directory: Path):
        self.path = Path(directory) / LOCK_FILE
        self.fd: int | None = None

    def __enter__(self) -> WriterLock:
        import fcntl  # POSIX only, as the spawn/fork worker handling is

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise DataError(
                f"{self.path.parent} is being written by another run (pid {holder}); wait for it to finish "
                "or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing releases the flock
            self.fd = None

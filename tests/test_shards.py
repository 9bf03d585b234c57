"""Shard files: identity, digest and the checks of read_shard; the writer lock; wrong files named."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import amorsyn.data as data
from amorsyn.data import shards
from amorsyn.problems.ballistic import Ballistic


@pytest.fixture
def dataset(tmp_path):
    data.generate(Ballistic(), 30, tmp_path, seed=4, shard_size=10, progress=False)
    return tmp_path, data.read_manifest(tmp_path)


def test_a_shard_says_what_it_is_and_its_digest_is_in_the_manifest(dataset):
    out, manifest = dataset
    shard = shards.read_shard(out / "shard-000001.npz", manifest, 1, 10, 20)
    assert shard.identity == {
        **shards.shard_identity(manifest, 1, 10, 20),
        "problem": "ballistic",
        "seed": 4,
        "shard": 1,
        "start": 10,
        "stop": 20,
    }
    assert manifest[shards.DIGESTS]["shard-000001.npz"] == shard.digest
    assert shard.theta.shape == (10, 1) and shard.ok.dtype == bool


@pytest.mark.parametrize(
    "k, start, stop, said",
    [
        (2, 10, 20, "shard=1 (expected 2)"),  # read as another index
        (1, 11, 21, "start=10 (expected 11)"),  # another sample range
    ],
)
def test_identity_mismatch_is_named(dataset, k, start, stop, said):
    out, manifest = dataset
    with pytest.raises(
        shards.ShardError, match=rf"belongs to another dataset: .*{said}".replace("(", r"\(").replace(")", r"\)")
    ):
        shards.read_shard(out / "shard-000001.npz", manifest, k, start, stop, require_listed=False)


def test_unlisted_shards_are_refused_by_loaders_and_accepted_by_resuming_writers(dataset):
    out, manifest = dataset
    del manifest[shards.DIGESTS]["shard-000002.npz"]
    with pytest.raises(shards.ShardError, match="not listed in the manifest"):
        shards.read_shard(out / "shard-000002.npz", manifest, 2, 20, 30)
    assert shards.read_shard(out / "shard-000002.npz", manifest, 2, 20, 30, require_listed=False).identity


def test_missing_arrays_and_unreadable_identity(dataset, tmp_path):
    out, manifest = dataset
    listed = {k: v for k, v in manifest.items() if k != shards.DIGESTS}
    np.savez(out / "shard-000000.npz", theta=np.zeros((10, 1)))
    with pytest.raises(shards.ShardError, match="no u, g, ok, errors array"):
        shards.read_shard(out / "shard-000000.npz", listed, 0, 0, 10)
    arrays = {k: np.zeros(10) for k in ("u", "g", "ok", "errors")}
    np.savez(out / "shard-000000.npz", theta=np.zeros((10, 1)), identity=np.asarray("{not json"), **arrays)
    with pytest.raises(shards.ShardError, match="unreadable identity"):
        shards.read_shard(out / "shard-000000.npz", listed, 0, 0, 10)


@pytest.mark.parametrize(
    "data_, said",
    [
        (b"\x93NUMPY\x01\x00", "a NumPy .npy array"),
        (b"PK\x03\x04rest", "a zip archive (a NumPy .npz archive?)"),
        (b"\x80\x04\x95", "a Python pickle"),
        (b"", "an empty file"),
        (b"x,y\n1,2\n", "a text file"),
        (b"\xff\xfe\x00\xd8\x00", "a binary file of unknown format"),
    ],
)
def test_describe_bytes(data_, said):
    assert shards.describe_bytes(data_) == said


def test_load_npy_reads_arrays_and_names_anything_else(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(3.0))
    np.testing.assert_array_equal(shards.load_npy(tmp_path / "a.npy", "designs"), np.arange(3.0))
    with pytest.raises(data.DataError, match="designs file .* does not exist"):
        shards.load_npy(tmp_path / "missing.npy", "designs")
    (tmp_path / "b.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(data.DataError, match="cannot read goals from"):
        shards.load_npy(tmp_path / "b.npy", "goals")


def test_the_writer_lock_is_held_across_processes_and_released_by_death(tmp_path):
    holder = textwrap.dedent(
        f"""
        import sys, time
        from amorsyn.data.shards import WriterLock
        with WriterLock({str(tmp_path)!r}):
            print("held", flush=True)
            sys.stdin.readline()
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", holder], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(data.DataError, match=rf"being written by another run \(pid {proc.pid}\)"):
            shards.WriterLock(tmp_path).__enter__()
        proc.kill()  # SIGKILL: the OS drops the lock, nothing goes stale
        proc.wait(timeout=10)
        with shards.WriterLock(tmp_path) as lock:
            assert json.loads((tmp_path / shards.LOCK_FILE).read_text()) == lock_pid(lock)
    finally:
        proc.stdin.close()
        proc.stdout.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def lock_pid(lock):
    import os

    assert lock.fd is not None
    return os.getpid()

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import amorsyn.data as data
from amorsyn.problems.ballistic import Ballistic
from toy_problems import FlakyBallistic, SlowBallistic


def _arrays(ds):
    return ds.theta, ds.u, ds.g, ds.index


def test_same_seed_same_dataset_whatever_the_workers(tmp_path):
    p = Ballistic()
    data.generate(p, 50, tmp_path / "a", seed=3, shard_size=7, workers=1, progress=False)
    data.generate(p, 50, tmp_path / "b", seed=3, shard_size=7, workers=2, progress=False)
    a, b = data.load(tmp_path / "a"), data.load(tmp_path / "b")
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)
    c = data.generate(p, 50, tmp_path / "c", seed=4, shard_size=7, progress=False)
    assert c["computed"] == 50
    assert not np.array_equal(data.load(tmp_path / "c").theta, a.theta)


def test_generated_data_are_true_simulations(tmp_path):
    p = Ballistic()
    data.generate(p, 20, tmp_path, seed=0, progress=False)
    ds = data.load(tmp_path)
    np.testing.assert_allclose(ds.u, p.simulate(ds.theta))
    np.testing.assert_array_equal(ds.g, ds.u)


def test_failures_are_recorded_and_counted_not_dropped_silently(tmp_path):
    p = FlakyBallistic()
    summary = data.generate(p, 400, tmp_path, seed=0, shard_size=25, progress=False)
    ds = data.load(tmp_path)
    fails = data.failures(tmp_path)
    assert summary["failed"] == ds.n_failed == len(fails) > 0
    assert len(ds) + ds.n_failed == 400
    messages = {m for _, m in fails}
    assert any("diverged" in m for m in messages) and any("non-finite" in m for m in messages)
    # failed samples leave gaps in the index; successful ones are finite
    assert np.isfinite(ds.u).all()
    assert len(np.setdiff1d(np.arange(400), ds.index)) == ds.n_failed


def test_resume_after_kill_loses_nothing_and_duplicates_nothing(tmp_path):
    ref_dir, dir_ = tmp_path / "ref", tmp_path / "killed"
    p = SlowBallistic(delay=0.0)
    data.generate(p, 60, ref_dir, seed=1, shard_size=3, progress=False)
    cmd = [
        sys.executable,
        "-m",
        "amorsyn",
        "generate",
        "toy_problems:SlowBallistic",
        "--n",
        "60",
        "--out",
        str(dir_),
        "--seed",
        "1",
        "--shard-size",
        "3",
        "--option",
        "delay=0.05",
        "--quiet",
    ]
    # nothing reads the killed run's output: a pipe left open would be an unclosed file (ResourceWarning)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and len(list(dir_.glob("shard-*.npz"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list(dir_.glob("shard-*.npz")))
    assert 3 <= done < 20, "the run must be killed part-way"
    with pytest.raises(data.DataError, match="incomplete"):
        data.load(dir_)
    summary = data.generate(SlowBallistic(delay=0.05), 60, dir_, seed=1, shard_size=3, progress=False)
    assert summary["resumed_from"] >= 9 and summary["computed"] == 60 - summary["resumed_from"]
    resumed, ref = data.load(dir_), data.load(ref_dir)
    # the slow variant's config differs only by the delay, which does not change the physics
    for x, y in zip(_arrays(resumed), _arrays(ref), strict=True):
        np.testing.assert_array_equal(x, y)
    assert not list(dir_.glob(".*.tmp"))


def test_resume_refuses_a_different_dataset(tmp_path):
    data.generate(Ballistic(), 10, tmp_path, seed=0, progress=False)
    with pytest.raises(data.DataError, match="different dataset"):
        data.generate(Ballistic(), 10, tmp_path, seed=1, progress=False)
    with pytest.raises(data.DataError, match="different dataset"):
        data.generate(Ballistic(speed=5.0), 10, tmp_path, seed=0, progress=False)
    again = data.generate(Ballistic(), 10, tmp_path, seed=0, progress=False)
    assert again["computed"] == 0


def test_load_rejects_foreign_or_corrupt_directories(tmp_path):
    with pytest.raises(data.DataError, match="not an amorsyn dataset"):
        data.load(tmp_path)
    (tmp_path / "dataset.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(data.DataError, match="not an amorsyn dataset"):
        data.load(tmp_path)
    good = tmp_path / "good"
    data.generate(Ballistic(), 10, good, seed=0, shard_size=5, progress=False)
    (good / "shard-000001.npz").write_bytes(b"garbage")
    with pytest.raises(data.DataError, match="corrupt shard"):
        data.load(good)


def test_split_is_by_position(tmp_path):
    data.generate(Ballistic(), 30, tmp_path, seed=0, progress=False)
    ds = data.load(tmp_path)
    train, val, test = ds.split((20, 5, 5))
    np.testing.assert_array_equal(np.concatenate([train.theta, val.theta, test.theta]), ds.theta)


def test_dask_local_cluster_gives_the_same_dataset(tmp_path):
    distributed = pytest.importorskip("distributed")
    p = Ballistic()
    # the scheduler's HTTP server binds 8787 even with no dashboard: a free loopback port instead, so
    # that another cluster on this machine does not make it warn and move
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
    ) as cluster:
        data.generate(
            p, 40, tmp_path / "dask", seed=5, shard_size=6, scheduler=cluster.scheduler_address, progress=False
        )
        u = data.simulate(p, data.load(tmp_path / "dask").theta, scheduler=cluster.scheduler_address)
    data.generate(p, 40, tmp_path / "local", seed=5, shard_size=6, progress=False)
    a, b = data.load(tmp_path / "dask"), data.load(tmp_path / "local")
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(u, a.u)


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    with pytest.raises(data.DataError, match="cannot reach the Dask scheduler"):
        data.generate(Ballistic(), 5, tmp_path, scheduler="tcp://127.0.0.1:1", progress=False)


def test_default_shard_size_ignores_the_worker_count(tmp_path):
    p = Ballistic()
    data.generate(p, 230, tmp_path / "one", seed=2, workers=1, progress=False)
    data.generate(p, 230, tmp_path / "two", seed=2, workers=2, progress=False)
    np.testing.assert_array_equal(data.load(tmp_path / "one").theta, data.load(tmp_path / "two").theta)

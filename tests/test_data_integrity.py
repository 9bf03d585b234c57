"""Datasets that cannot be silently wrong: damaged, foreign, substituted or non-finite shards, two
writers at once, bad settings, wrong files and file modes; faults injected in temporary directories."""

import json
import os
import shutil
import stat
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

import amorsyn.data as data
from amorsyn.cli.main import main
from amorsyn.problems.ballistic import Ballistic

DIGESTS = "shard_sha256"  # the manifest key (amorsyn.data.shards.DIGESTS), spelled out: it is a contract


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def make(directory, n=40, seed=0, shard_size=10, problem=None):
    data.generate(problem or Ballistic(), n, directory, seed=seed, shard_size=shard_size, progress=False)
    return directory


def arrays(directory):
    ds = data.load(directory)
    return ds.theta, ds.u, ds.g, ds.index


def same_dataset(a, b):
    return all(np.array_equal(x, y) for x, y in zip(arrays(a), arrays(b), strict=True))


def flip_theta_byte(path):
    """Flip one byte inside the data of the shard's theta member (the zip's CRC then disagrees too)."""
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("theta.npy")
    raw = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 128 + 8  # past the .npy header
    raw[start] ^= 0x10
    path.write_bytes(bytes(raw))


# ---- a shard that is not what it should be -----------------------------------------------------
def test_flipped_bytes_are_refused_by_load_and_repaired_by_generate(tmp_path, capsys):
    ref, bad = make(tmp_path / "ref"), make(tmp_path / "bad")
    flip_theta_byte(bad / "shard-000002.npz")
    with pytest.raises(data.DataError, match=r"shard-000002\.npz.*SHA-256"):
        data.load(bad)
    capsys.readouterr()
    summary = data.generate(Ballistic(), 40, bad, seed=0, shard_size=10, progress=False)
    err = capsys.readouterr().err
    assert summary["computed"] == 10 and summary["resumed_from"] == 30
    assert err.count("recomputing") == 1 and "shard-000002.npz" in err
    assert (bad / "shard-000002.npz").read_bytes() == (ref / "shard-000002.npz").read_bytes()
    assert (bad / "dataset.json").read_text() == (ref / "dataset.json").read_text()


def test_a_shard_of_another_problem_or_shape_is_named(tmp_path, capsys):
    from amorsyn.problem.registry import make_problem

    ref, bad = make(tmp_path / "ref"), make(tmp_path / "bad")
    other = make(tmp_path / "other", n=20, problem=make_problem("soft-robot"))
    shutil.copy(other / "shard-000001.npz", bad / "shard-000001.npz")
    with pytest.raises(data.DataError, match=r"shard-000001\.npz"):
        data.load(bad)
    # without the manifest's digests (a dataset from before them) the identity and shapes still tell
    manifest = json.loads((bad / "dataset.json").read_text())
    (bad / "dataset.json").write_text(json.dumps({k: v for k, v in manifest.items() if k != DIGESTS}))
    with pytest.raises(data.DataError, match=r"shard-000001\.npz belongs to another dataset: design_shape"):
        data.load(bad)
    code, out, err = run(capsys, "train", "ballistic", "--method", "surrogate", "--data", bad, "--out", tmp_path / "r")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "shard-000001.npz" in err
    capsys.readouterr()
    summary = data.generate(Ballistic(), 40, bad, seed=0, shard_size=10, progress=False)
    assert summary["computed"] == 10 and "shard-000001.npz" in capsys.readouterr().err
    assert same_dataset(bad, ref)


def test_substituted_shards_and_an_edited_seed_are_refused(tmp_path, capsys):
    ref, bad = make(tmp_path / "ref"), make(tmp_path / "bad")
    seed1 = make(tmp_path / "seed1", seed=1)
    shutil.copy(bad / "shard-000003.npz", bad / "shard-000002.npz")  # shard 2 replaced by shard 3
    with pytest.raises(data.DataError, match=r"shard-000002\.npz"):
        data.load(bad)
    data.generate(Ballistic(), 40, bad, seed=0, shard_size=10, progress=False)
    assert same_dataset(bad, ref)
    shutil.copy(seed1 / "shard-000001.npz", bad / "shard-000001.npz")  # shard 1 of a seed-1 dataset
    with pytest.raises(data.DataError, match=r"shard-000001\.npz"):
        data.load(bad)
    capsys.readouterr()
    data.generate(Ballistic(), 40, bad, seed=0, shard_size=10, progress=False)
    assert "shard-000001.npz" in capsys.readouterr().err and same_dataset(bad, ref)
    # the manifest's seed edited: every shard says it is seed 0's
    manifest = json.loads((bad / "dataset.json").read_text())
    (bad / "dataset.json").write_text(json.dumps({**manifest, "seed": 1}))
    with pytest.raises(data.DataError, match=r"belongs to another dataset: seed=0 \(expected 1\)"):
        data.load(bad)


def test_non_finite_rows_marked_ok_are_refused_naming_file_and_rows(tmp_path):
    bad = make(tmp_path / "bad")
    with np.load(bad / "shard-000001.npz") as z:
        theta, u, g, ok, errors = (z[k] for k in ("theta", "u", "g", "ok", "errors"))
    u[3], g[7] = np.nan, np.inf
    manifest = data.read_manifest(bad)
    # as a faulty writer would: the digest is the shard's own, so only the values are wrong
    manifest[DIGESTS]["shard-000001.npz"] = data.write_shard(bad, manifest, 1, 10, theta, u, g, ok, errors)
    (bad / "dataset.json").write_text(json.dumps(manifest))
    with pytest.raises(
        data.DataError, match=r"shard-000001\.npz: 2 samples marked ok hold NaN or infinite values \(samples 13, 17\)"
    ):
        data.load(bad)


def test_a_training_run_whose_loss_is_not_finite_stops_in_one_line(tmp_path, capsys):
    ds = make(tmp_path / "d", n=200, shard_size=100)
    argv = ["train", "ballistic", "--method", "surrogate", "--data", ds, "--out", tmp_path / "run"]
    code, out, err = run(capsys, *argv, "--epochs", "2", "--lr", "1e30", "--quiet")
    assert code == 2 and "training diverged" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "model.pt").exists()


def test_a_dataset_from_before_digests_loads_and_generate_upgrades_it(tmp_path, capsys):
    ref, old = make(tmp_path / "ref"), make(tmp_path / "old")
    manifest = json.loads((old / "dataset.json").read_text())
    (old / "dataset.json").write_text(json.dumps({k: v for k, v in manifest.items() if k != DIGESTS}, indent=2))
    for k in range(4):  # shards as they were written before identities: the five arrays alone
        path = old / f"shard-{k:06d}.npz"
        with np.load(path) as z:
            kept = {name: z[name] for name in ("theta", "u", "g", "ok", "errors")}
        np.savez(path, **kept)
    assert same_dataset(old, ref)
    summary = data.generate(Ballistic(), 40, old, seed=0, shard_size=10, progress=False)
    assert summary["computed"] == 0 and sorted(data.read_manifest(old)[DIGESTS]) == [
        f"shard-{k:06d}.npz" for k in range(4)
    ]
    assert same_dataset(old, ref)
    shutil.copy(ref / "shard-000000.npz", old / "shard-000000.npz")  # new-format bytes: digest differs
    with pytest.raises(data.DataError, match=r"shard-000000\.npz.*SHA-256"):
        data.load(old)


def test_shard_layout_is_the_old_one_plus_the_identity(tmp_path):
    """Shards are byte for byte what np.savez of the five arrays wrote before, then the identity."""
    path = make(tmp_path / "d") / "shard-000001.npz"
    with np.load(path) as z:
        kept = {name: z[name] for name in ("theta", "u", "g", "ok", "errors")}
    np.savez(tmp_path / "old.npz", **kept)
    old, new = (tmp_path / "old.npz").read_bytes(), path.read_bytes()
    with zipfile.ZipFile(path) as z:
        offset = z.getinfo("identity.npy").header_offset
    assert new[:offset] == old[: old.index(b"PK\x01\x02")]  # every member before the central directory


# ---- one writer per dataset --------------------------------------------------------------------
def test_a_second_writer_refuses_and_leaves_the_first_ones_temp_files(tmp_path):
    out = make(tmp_path / "d")
    (out / "shard-000003.npz").unlink()
    in_flight = out / ".shard-000003.npz.abc123.tmp"
    in_flight.write_bytes(b"partial")
    from amorsyn.data.shards import WriterLock

    with WriterLock(out):  # the first writer, still running
        with pytest.raises(data.DataError, match="being written by another run"):
            data.generate(Ballistic(), 40, out, seed=0, shard_size=10, progress=False)
        assert in_flight.exists()
    data.generate(Ballistic(), 40, out, seed=0, shard_size=10, progress=False)  # the lock is free again
    assert not in_flight.exists()


def test_two_generate_runs_with_different_seeds_into_one_directory(tmp_path):
    out = tmp_path / "d"
    base = ["generate", "toy_problems:SlowBallistic", "--n", "40", "--out", str(out), "--shard-size", "2"]
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", "amorsyn", *base, "--seed", str(seed), "--option", "delay=0.02", "--quiet"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed in (0, 1)
    ]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in runs]
    for p in runs:
        p.stderr.close()
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    refused = next(err for code, err in results if code == 2)
    assert len(refused.strip().splitlines()) == 1
    assert "being written by another run" in refused or "different dataset" in refused
    seed = data.read_manifest(out)["seed"]
    make(tmp_path / "ref", n=40, seed=seed, shard_size=2)
    assert same_dataset(out, tmp_path / "ref")


# ---- settings checked before anything is written -----------------------------------------------
@pytest.mark.parametrize(
    "flags, message",
    [
        (["--workers", "0"], "--workers must be positive (a whole number), got 0"),
        (["--workers", "-3"], "--workers must be positive (a whole number), got -3"),
        (["--shard-size", "0"], "--shard-size must be positive (a whole number), got 0"),
        (["--shard-size", "-1"], "--shard-size must be positive (a whole number), got -1"),
        (["--seed", "-1"], "--seed must be 0 or more (a whole number), got -1"),
        (["--n", "0"], "--n must be positive (a whole number), got 0"),
    ],
)
def test_bad_generate_settings_are_refused_before_anything_is_written(tmp_path, capsys, flags, message):
    argv = ["generate", "ballistic", "--out", tmp_path / "d", "--quiet"]
    code, _, err = run(capsys, *argv, *(flags if "--n" in flags else ["--n", "20", *flags]))
    assert code == 2 and err.strip() == f"amorsyn generate: error: {message}"
    assert not (tmp_path / "d").exists()


def test_simulate_and_evaluate_refuse_bad_worker_counts(tmp_path, capsys):
    np.save(tmp_path / "designs.npy", np.full((4, 1), 0.5))
    argv = ["simulate", "ballistic", "--designs", tmp_path / "designs.npy", "--out", tmp_path / "u.npy"]
    code, _, err = run(capsys, *argv, "--workers", "0")
    assert code == 2 and "--workers must be positive (a whole number)" in err
    assert not (tmp_path / "u.npy").exists()


# ---- files that are not what they are given as -------------------------------------------------
def test_a_text_file_given_as_a_shard_is_named_as_such(tmp_path):
    out = make(tmp_path / "d")
    (out / "shard-000001.npz").write_text("theta,u\n0.1,0.2\n")
    manifest = data.read_manifest(out)
    (out / "dataset.json").write_text(json.dumps({k: v for k, v in manifest.items() if k != DIGESTS}))
    with pytest.raises(data.DataError, match=r"shard-000001\.npz: a text file, expected a NumPy \.npz archive"):
        data.load(out)


@pytest.mark.parametrize(
    "write, said",
    [
        (lambda p: p.write_bytes(__import__("pickle").dumps([[0.5]])), "it is a Python pickle, expected a NumPy .npy"),
        (lambda p: p.write_text("0.5\n0.6\n"), "it is a text file, expected a NumPy .npy"),
        (lambda p: np.savez(p, x=np.ones(2)), "it is a zip archive (a NumPy .npz archive?), expected a NumPy .npy"),
        (lambda p: np.save(p, np.array([{"a": 1}], dtype=object)), "it holds Python objects (dtype object)"),
    ],
)
def test_a_wrong_file_given_as_npy_says_what_it_is(tmp_path, capsys, write, said):
    path = tmp_path / "designs.npy"
    write(path)
    if not path.exists():  # np.savez adds .npz
        (tmp_path / "designs.npy.npz").rename(path)
    code, _, err = run(capsys, "simulate", "ballistic", "--designs", path, "--out", tmp_path / "u.npy")
    assert code == 2 and said in err and "allow_pickle" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(data.DataError, match="cannot read designs from"):
        data.import_arrays(Ballistic(), path, path, tmp_path / "imported")


# ---- modes -------------------------------------------------------------------------------------
@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_files_written_take_the_process_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        out = make(tmp_path / "d")
        data.import_arrays(
            Ballistic(), np.full((5, 1), 0.5), Ballistic().simulate(np.full((5, 1), 0.5)), tmp_path / "i"
        )
        data.atomic_write_text(tmp_path / "x.json", "{}")
    finally:
        os.umask(old)
    files = [out / "dataset.json", out / "shard-000000.npz", tmp_path / "i" / "shard-000000.npz", tmp_path / "x.json"]
    for path in files:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path
    assert stat.S_IMODE((tmp_path / "i").stat().st_mode) == 0o777 & ~umask


def test_generate_resume_after_kill_is_byte_identical(tmp_path):
    """SIGKILL of the whole process group mid-run, then a rerun: the same bytes as an uninterrupted run."""
    ref, out = tmp_path / "ref", tmp_path / "killed"
    args = ["generate", "toy_problems:SlowBallistic", "--n", "40", "--shard-size", "2", "--seed", "2", "--quiet"]
    slow = ["--option", "delay=0.05"]  # one process: workers' startup would make the test slow (the soak uses 2)
    subprocess.run([sys.executable, "-m", "amorsyn", *args, "--out", str(ref), *slow], check=True, timeout=120)
    proc = subprocess.Popen([sys.executable, "-m", "amorsyn", *args, "--out", str(out), *slow], start_new_session=True)
    deadline = time.time() + 60
    while time.time() < deadline and len(list(out.glob("shard-*.npz"))) < 4:
        time.sleep(0.02)
    os.killpg(proc.pid, 9)
    proc.wait()
    assert 4 <= len(list(out.glob("shard-*.npz"))) < 20
    subprocess.run([sys.executable, "-m", "amorsyn", *args, "--out", str(out), *slow], check=True, timeout=120)
    names = sorted(p.name for p in ref.iterdir() if not p.name.startswith("."))
    assert names == sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert all((ref / name).read_bytes() == (out / name).read_bytes() for name in names)

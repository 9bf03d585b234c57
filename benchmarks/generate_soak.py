"""Soak test of resumable generation: random SIGKILLs of the whole process group during
``amorsyn generate``, then a resume; the result must be byte-identical to an uninterrupted run.

    python benchmarks/generate_soak.py --kills 20 --n 3000 --workers 2 --out /tmp/soak

Prints one line per kill (when, how many shards were on disk), then the figures: kills survived
(a kill is survived when the next run resumes without error and loses no finished shard) and
whether every shard and the manifest equal the uninterrupted run's bytes. Exit status 0 only if
both hold. Kill moments are drawn from ``--seed``: a share (``--startup-share``) during startup, the others
after 1 to 3 more shards are on disk plus 0 to 0.3 s, so they land between and during shard writes.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path


def generate_command(args: argparse.Namespace, out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "amorsyn",
        "generate",
        args.problem,
        "--n",
        str(args.n),
        "--out",
        str(out),
        "--seed",
        str(args.data_seed),
        "--workers",
        str(args.workers),
        "--quiet",
    ]


def dataset_files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if not p.name.startswith(".")}


def shards_on_disk(directory: Path) -> set[str]:
    return {p.name for p in directory.glob("shard-*.npz")} if directory.exists() else set()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument("--n", type=int, default=3000, help="samples (the soft robot's paper dataset: 3000)")
    parser.add_argument("--problem", default="soft-robot")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--data-seed", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill times")
    parser.add_argument("--startup-share", type=float, default=0.15, help="share of kills during startup")
    parser.add_argument("--reuse-reference", action="store_true", help="keep an uninterrupted run already in --out")
    parser.add_argument("--out", default="generate-soak", help="work directory (replaced)")
    args = parser.parse_args()
    work = Path(args.out)
    ref, killed = work / "uninterrupted", work / "killed"
    shutil.rmtree(killed, ignore_errors=True)
    if not args.reuse_reference:
        shutil.rmtree(ref, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subprocess.run(generate_command(args, ref), check=True)  # a no-op resume when reused
    print(f"uninterrupted run: {time.perf_counter() - t0:.1f} s", flush=True)

    rng = random.Random(args.seed)
    survived = 0
    for kill in range(1, args.kills + 1):
        before = shards_on_disk(killed)
        proc = subprocess.Popen(
            generate_command(args, killed), start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        started = time.perf_counter()
        if rng.random() < args.startup_share:  # during startup: before any shard of this run
            target, extra = None, rng.uniform(0.2, 3.0)
        else:  # mid-run: after a few more shards, at a random moment between shard writes
            target, extra = len(before) + rng.randint(1, 4), rng.uniform(0.0, 0.3)
        while target is not None and proc.poll() is None and len(shards_on_disk(killed)) < target:
            time.sleep(0.01)
        time.sleep(extra)
        delay = time.perf_counter() - started
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        err = proc.stderr.read().decode() if proc.stderr else ""
        if proc.stderr:
            proc.stderr.close()
        after = shards_on_disk(killed)
        lost = before - after
        finished = proc.returncode == 0
        ok = not lost and (finished or proc.returncode == -signal.SIGKILL)
        survived += ok
        state = "finished before the kill" if finished else f"killed at {delay:.1f} s"
        print(
            f"kill {kill}: {state}, {len(after)} shards on disk" + (f", LOST {sorted(lost)}" if lost else ""),
            flush=True,
        )
        if not ok and err.strip():
            print(f"  stderr: {err.strip().splitlines()[-1]}")
        if finished:
            break
    resume = subprocess.run(generate_command(args, killed), capture_output=True, text=True)
    print(f"resume: exit {resume.returncode}; {resume.stdout.strip()}")
    a, b = dataset_files(ref), dataset_files(killed)
    identical = resume.returncode == 0 and a == b
    differing = sorted(name for name in a.keys() | b.keys() if a.get(name) != b.get(name))
    print(f"kills survived: {survived} of {kill}")
    print(
        f"byte-identical to the uninterrupted run: {'yes' if identical else 'NO'} "
        f"({len(a)} files{'; differing: ' + ', '.join(differing[:5]) if differing else ''})"
    )
    return 0 if identical and survived == kill else 1


if __name__ == "__main__":
    sys.exit(main())

"""Soak test of resumable generation: random SIGKILLs of the whole process group during
``amorsyn generate``, then a resume; the result must be byte-identical to an uninterrupted run.

    python benchmarks/generate_soak.py --kills 20 --n 3000 --workers 2 --out /tmp/soak

Prints one line per kill (when, how many shards were on disk), then the figures: kills survived
(a kill is survived when the next run resumes without error and loses no finished shard) and
whether every shard and the manifest equal the uninterrupted run's bytes. Exit status 0 only if
both hold. Kill times are drawn from ``--seed`` between 0.3 s and ``--max-delay`` after each start
(startup included, so some kills land before any shard is written).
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
    parser.add_argument("--max-delay", type=float, default=8.0, help="latest kill after a start, seconds")
    parser.add_argument("--out", default="generate-soak", help="work directory (replaced)")
    args = parser.parse_args()
    work = Path(args.out)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    ref, killed = work / "uninterrupted", work / "killed"

    t0 = time.perf_counter()
    subprocess.run(generate_command(args, ref), check=True)
    uninterrupted = time.perf_counter() - t0
    print(f"uninterrupted run: {uninterrupted:.1f} s")

    rng = random.Random(args.seed)
    survived = 0
    for kill in range(1, args.kills + 1):
        before = shards_on_disk(killed)
        proc = subprocess.Popen(
            generate_command(args, killed), start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        delay = rng.uniform(0.3, args.max_delay)
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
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
        print(f"kill {kill}: {state}, {len(after)} shards on disk" + (f", LOST {sorted(lost)}" if lost else ""))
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

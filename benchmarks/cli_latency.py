"""How fast the command line answers when it has nothing heavy to do: ``--help``, ``problems`` and
a usage error, each as a whole process, beside a process that only imports PyTorch (what every
answer cost when the CLI imported it first).

    python benchmarks/cli_latency.py [--runs 10]

Prints the median and the minimum seconds of each over ``--runs`` runs, and each median's ratio
to the PyTorch import measured in the same run. The target for the three answers is under 0.3 s.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

CASES = {
    "amorsyn --help": ["-m", "amorsyn", "--help"],
    "amorsyn problems": ["-m", "amorsyn", "problems"],
    "amorsyn train (usage error)": ["-m", "amorsyn", "train"],
    "python -c 'import torch'": ["-c", "import torch"],
}
TARGET = 0.3


def seconds(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    times = {name: [] for name in CASES}
    for _ in range(args.runs):  # interleaved, so a busy moment of the machine touches every case
        for name, argv in CASES.items():
            times[name].append(seconds(argv))
    torch_median = statistics.median(times["python -c 'import torch'"])
    print(f"{'command':<32} {'median s':>9} {'min s':>7} {'/ torch import':>15}")
    for name, values in times.items():
        median = statistics.median(values)
        flag = "" if name.startswith("python") else ("  (under 0.3 s)" if median < TARGET else "  (over 0.3 s)")
        print(f"{name:<32} {median:9.3f} {min(values):7.3f} {median / torch_median:15.2f}{flag}")


if __name__ == "__main__":
    main()

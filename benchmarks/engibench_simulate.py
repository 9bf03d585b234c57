"""Beams2D's true simulator: EngiBench's ``simulate`` after the reset each design needs, against
the adapter's solve on a cached load state (:mod:`amorsyn.adapters.engibench.beams2d_fem`).

    python benchmarks/engibench_simulate.py [--designs 20] [--repeats 3]

Prints milliseconds per design of each, the ratio measured in the same run, and whether the
compliances are identical to the bit.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from amorsyn.adapters.engibench.problem import Beams2D, EngiBenchProblem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--designs", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    problem, rng = Beams2D(), np.random.default_rng(0)
    theta, c = rng.random((args.designs, 50, 100)), problem.sample_conditions(args.designs, rng)
    engibench, adapter = [], []
    identical = True
    for _ in range(args.repeats):  # interleaved, so load on the machine hits both alike
        t0 = time.perf_counter()
        reference = EngiBenchProblem.simulate(problem, theta, c)  # engine.simulate, reset before each
        engibench.append((time.perf_counter() - t0) / args.designs)
        t0 = time.perf_counter()
        ours = problem.simulate(theta, c)
        adapter.append((time.perf_counter() - t0) / args.designs)
        identical &= bool(np.array_equal(reference, ours))
    a, b = min(engibench), min(adapter)
    print(f"EngiBench simulate after reset: {a * 1e3:.1f} ms per design (best of {args.repeats})")
    print(f"adapter's cached-state solve:   {b * 1e3:.1f} ms per design")
    print(f"ratio {a / b:.1f}x; compliances identical to the bit: {identical}")


if __name__ == "__main__":
    main()

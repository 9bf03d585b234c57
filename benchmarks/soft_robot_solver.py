"""Throughput of the soft robot's true simulator (``amorsyn.problems.soft_robot.fem.solve``): the
compiled Newton solver (``solve(..., solver="compiled")``) against the PyTorch one (the default),
measured in the same run.

Times solves of uniform random designs in [0.8, 1.2]^40 on one thread: in batches (``--batch-size``,
32 by default), one at a time (batch size 1 in one call), and one design per call (as the studio
solves a drag). Each is run ``--rounds`` times, the two solvers alternating, and the median rate is
kept, so that a busy moment of a shared machine touches both. Times are process CPU time, which
is what a core delivers even when the machine is shared. Prints each solver's rate, the ratio,
the Newton steps, the largest difference of the realizations and the 40,000-sample data set
projected onto 2 processes.

    python benchmarks/soft_robot_solver.py --n 640 --batch-size 32
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from amorsyn.problems.soft_robot import fem

DATASET_SIZE = 40_000
PROCESSES = 2
SOLVER = {True: "pytorch", False: "compiled"}  # reference -> solver name


def rate(theta: np.ndarray, reference: bool, batch_size: int, per_call: bool) -> tuple[float, fem.SolveResult]:
    """Designs per CPU second, and the last result."""
    cpu = time.process_time()
    if per_call:
        for row in theta:
            result = fem.solve(row[None], batch_size=1, solver=SOLVER[reference])
    else:
        result = fem.solve(theta, batch_size=batch_size, solver=SOLVER[reference])
    return len(theta) / (time.process_time() - cpu), result


def compare(label: str, theta: np.ndarray, batch_size: int, rounds: int, per_call: bool = False) -> None:
    rates: dict[bool, list[float]] = {True: [], False: []}
    results = {}
    for k in range(rounds):
        for reference in (k % 2 == 0, k % 2 == 1):
            r, results[reference] = rate(theta, reference, batch_size, per_call)
            rates[reference].append(r)
    new, old = (statistics.median(rates[ref]) for ref in (False, True))
    fast, slow = results[False], results[True]
    agreement = np.nanmax(np.abs(fast.u - slow.u)) if not per_call else float("nan")
    steps = fast.iterations[fast.converged]
    print(f"{label}: {len(theta)} designs, median of {rounds} rounds")
    print(f"  compiled  {new:8.1f} solves/s per core ({1e3 / new:.2f} ms CPU per solve)")
    print(f"  pytorch   {old:8.1f} solves/s per core ({1e3 / old:.2f} ms CPU per solve)")
    print(f"  ratio compiled / pytorch: {new / old:.2f}x")
    if not per_call:
        same = np.array_equal(fast.converged, slow.converged)
        print(
            f"  converged {int(fast.converged.sum())}/{len(theta)} (the same designs: {same}); Newton steps mean "
            f"{steps.mean():.2f}, max {steps.max()}; max |u difference| {agreement:.1e}"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=640, help="designs in the batched run")
    parser.add_argument("--batch-size", type=int, default=fem.DEFAULT_BATCH_SIZE)
    parser.add_argument("--single-n", type=int, default=100, help="designs solved one at a time")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    theta = np.random.default_rng(args.seed).uniform(0.8, 1.2, (args.n, fem.N_CONTROLS))
    for reference in (False, True):  # warm-up: the mesh operators, numba's compiled code
        fem.solve(theta[:2], solver=SOLVER[reference])
    print(f"machine load (1-minute load average, {os.cpu_count()} cores) at start: {os.getloadavg()[0]:.2f}")
    compare(f"batched (batch size {args.batch_size}, 1 thread)", theta, args.batch_size, args.rounds)
    single = theta[: args.single_n]
    compare("one at a time (batch size 1)", single, 1, args.rounds)
    compare("one design per call (a studio drag)", single, 1, args.rounds, per_call=True)
    new, _ = rate(theta, False, args.batch_size, False)
    projected = DATASET_SIZE / (PROCESSES * new)
    print(f"projected {DATASET_SIZE} solves on {PROCESSES} processes with the compiled solver: {projected:.0f} s")
    print(f"machine load at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

"""Throughput of the soft robot's true simulator (``amorsyn.problems.soft_robot.fem.solve``).

Times batched solves of uniform random designs in [0.8, 1.2]^40 on one thread, projects the
40,000-sample data set onto 2 processes, and compares with unbatched solves (batch size 1)
measured in the same run. Times are process CPU time, which is what a core delivers even when
the machine is shared; wall time is printed beside it.

    python benchmarks/soft_robot_solver.py --n 2000 --batch-size 32
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from amorsyn.problems.soft_robot import fem

DATASET_SIZE = 40_000
PROCESSES = 2
TARGET_SECONDS = 300.0


def _timed_solve(theta: np.ndarray, batch_size: int) -> tuple[fem.SolveResult, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = fem.solve(theta, batch_size=batch_size)
    return result, time.process_time() - cpu, time.perf_counter() - wall


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="designs in the batched run")
    parser.add_argument("--batch-size", type=int, default=fem.DEFAULT_BATCH_SIZE)
    parser.add_argument("--baseline-n", type=int, default=50, help="designs solved one by one")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    theta = np.random.default_rng(args.seed).uniform(0.8, 1.2, (args.n, fem.N_CONTROLS))
    fem.solve(theta[:2])  # warm-up: builds the cached mesh operators

    result, cpu, wall = _timed_solve(theta, args.batch_size)
    rate = args.n / cpu
    projected = DATASET_SIZE / (PROCESSES * rate)
    print(f"batched (batch size {args.batch_size}, 1 thread): {args.n} solves")
    print(f"  {rate:.1f} solves/s per core ({1e3 / rate:.2f} ms CPU per solve; wall {wall:.1f} s)")
    print(
        f"  projected {DATASET_SIZE} solves on {PROCESSES} processes: {projected:.0f} s "
        f"({projected / 60:.1f} min; target {TARGET_SECONDS / 60:.0f} min)"
    )
    iterations = result.iterations[result.converged]
    print(
        f"  converged {int(result.converged.sum())}/{args.n} "
        f"(failure rate {result.n_failed / args.n:.2%}); Newton steps mean "
        f"{iterations.mean():.2f}, max {iterations.max()}; max residual "
        f"{result.residual[result.converged].max():.1e}"
    )

    baseline_n = min(args.baseline_n, args.n)
    baseline, baseline_cpu, _ = _timed_solve(theta[:baseline_n], batch_size=1)
    baseline_rate = baseline_n / baseline_cpu
    agreement = np.nanmax(np.abs(baseline.u - result.u[:baseline_n]))
    print(f"baseline (batch size 1): {baseline_n} solves, {baseline_rate:.1f} solves/s per core")
    print(f"  batching speed-up: {rate / baseline_rate:.1f}x; max |u difference| {agreement:.1e}")


if __name__ == "__main__":
    main()

"""Throughput of the taut-fiber leash simulator (extruder-path problem) on one core.

Run from the repository root:

    python benchmarks/extruder_leash.py [--paths 1000] [--points 1000] [--seed 0]

Designs are seeded random smooth closed curves: a radial Fourier series with 1/k^2-decaying
harmonics, scaled to perimeter 10 and translated to start at the origin, like the problem's
GP loops (perimeter 8-11). Every print lays the first 4.35 units of fiber, as the authors'
simulator does. NumPy only: torch is never imported.
"""

from __future__ import annotations

import os

# Pin BLAS/OpenMP pools to one thread before NumPy loads, so the figure is single-core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from amorsyn.problems.extruder_path.leash import (  # noqa: E402
    LeashParams,
    lay_fiber,
    simulate_paths,
)
from amorsyn.problems.extruder_path.materials import material  # noqa: E402


def random_closed_curves(count: int, points: int, rng: np.random.Generator, *, perimeter: float = 10.0) -> np.ndarray:
    """Smooth closed curves, first point = last point = origin, `(count, points, 2)`."""
    harmonics = np.arange(2, 13)
    phi = np.linspace(0.0, 2.0 * np.pi, points)  # closed: the last angle repeats the first
    coeff = rng.normal(size=(count, 2, harmonics.size)) * (0.35 / harmonics**2)
    waves = np.cos(np.outer(harmonics, phi)), np.sin(np.outer(harmonics, phi))
    radius = 1.0 + coeff[:, 0] @ waves[0] + coeff[:, 1] @ waves[1]  # (count, points)
    curves = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=-1)
    length = np.hypot(*np.moveaxis(np.diff(curves, axis=1), -1, 0)).sum(axis=1)
    curves *= (perimeter / length)[:, None, None]
    return curves - curves[:, :1]


def _time(fn, repeats: int) -> tuple[float, float]:
    """Best wall-clock and best CPU seconds of ``repeats`` calls (CPU time resists contention)."""
    wall, cpu = np.inf, np.inf
    for _ in range(repeats):
        start_wall, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - start_wall)
        cpu = min(cpu, time.process_time() - start_cpu)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=1000, help="curves in the batch")
    parser.add_argument("--points", type=int, default=1000, help="points per curve")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()

    curves = random_closed_curves(args.paths, args.points, np.random.default_rng(args.seed))
    print(f"{args.paths} curves x {args.points} points, perimeter 10, fiber limit 4.35")
    singles = min(20, args.paths)
    for name, params in [
        ("carbon-fiber", material("carbon-fiber")),
        ("kevlar", material("kevlar")),
        ("fine d=0.005", LeashParams(0.15, 0.05, element_length=0.005)),
    ]:
        wall, cpu = _time(lambda params=params: simulate_paths(curves, params), args.repeats)
        one_wall, one_cpu = _time(lambda params=params: [lay_fiber(c, params) for c in curves[:singles]], args.repeats)
        print(
            f"  {name:13s} simulate_paths, batch of {args.paths}: "
            f"{wall / args.paths * 1e3:6.3f} ms/path wall ({args.paths / wall:6.0f} paths/s), "
            f"{cpu / args.paths * 1e3:6.3f} ms/path CPU | lay_fiber, one path per call: "
            f"{one_wall / singles * 1e3:5.1f} ms/path wall, {one_cpu / singles * 1e3:5.1f} CPU"
        )


if __name__ == "__main__":
    main()

"""Throughput of the extruder-path sampler and of its simplicity test, against shapely.

Measures, in one run and on one core:

* the simplicity test per call, on a realistic mix of inputs: the 1,000-vertex proposals that one
  slice-sampling run actually evaluates (mostly self-crossing; ~1 in 12 simple), for amorsyn's
  ``is_simple`` and for shapely's ``LinearRing(points).is_simple`` (the prototype's check);
* whole paths per second at the default settings (1,000 points, 1,000 updates) for
  ``sample_paths`` and for the same elliptical slice sampler driven by shapely's check.

Times are CPU seconds of this process (``time.process_time``), so other load on the machine
inflates them less than wall time; wall-clock rates are printed too.

Usage:
    .venv/bin/python benchmarks/extruder_sampling.py [--paths 10] [--shapely-paths 2]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch
from shapely.geometry import LinearRing

from amorsyn.problems.extruder_path.intersect import is_simple, loop_is_simple_strict
from amorsyn.problems.extruder_path.sampling import (
    sample_latent_curve,
    sample_paths,
    sample_prior,
)


def shapely_slice_sampler(rng: np.random.Generator, n_points: int, iterations: int, lengthscale: float) -> np.ndarray:
    """The prototype: elliptical slice sampling in Python with shapely's simplicity check."""
    angles = 2 * np.pi * np.arange(n_points) / n_points
    state = np.c_[np.cos(angles), np.sin(angles)]
    for _ in range(iterations):
        nu = sample_prior(1, rng, n_points=n_points, lengthscale=lengthscale)[0]
        angle = rng.uniform(0, 2 * math.pi)
        low, high = angle - 2 * math.pi, angle
        while True:
            proposal = math.cos(angle) * state + math.sin(angle) * nu
            if LinearRing(proposal).is_simple:
                state = proposal
                break
            if angle < 0:
                low = angle
            else:
                high = angle
            angle = rng.uniform(low, high)
    return state


def proposals_of_one_run(seed: int, updates: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Every proposal a slice-sampling run evaluates, started from a sampled loop."""
    rng = np.random.default_rng(seed)
    state = sample_latent_curve(rng, iterations=300)
    proposals, verdicts = [], []
    for _ in range(updates):
        nu = sample_prior(1, rng)[0]
        angle = rng.uniform(0, 2 * math.pi)
        low, high = angle - 2 * math.pi, angle
        while True:
            proposal = math.cos(angle) * state + math.sin(angle) * nu
            simple = is_simple(proposal)
            proposals.append(proposal)
            verdicts.append(simple)
            if simple:
                state = proposal
                break
            if angle < 0:
                low = angle
            else:
                high = angle
            angle = rng.uniform(low, high)
    return proposals, np.array(verdicts)


def cpu_and_wall(function, *args, repeats: int = 1) -> tuple[float, float]:
    """Best-of-``repeats`` CPU and wall seconds of one call."""
    cpu = wall = math.inf
    for _ in range(repeats):
        cpu_start, wall_start = time.process_time(), time.perf_counter()
        function(*args)
        cpu = min(cpu, time.process_time() - cpu_start)
        wall = min(wall, time.perf_counter() - wall_start)
    return cpu, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=10, help="paths timed for amorsyn")
    parser.add_argument("--shapely-paths", type=int, default=2, help="paths timed for shapely")
    parser.add_argument("--iterations", type=int, default=1000, help="slice-sampling updates")
    parser.add_argument("--n-points", type=int, default=1000)
    parser.add_argument("--updates", type=int, default=100, help="updates whose proposals are timed")
    args = parser.parse_args()
    torch.set_num_threads(1)

    sample_paths(1, np.random.default_rng(0), n_points=50, iterations=2)  # compile / load numba
    proposals, verdicts = proposals_of_one_run(seed=1, updates=args.updates)
    # The sampler's form: coordinates with the closing vertex repeated.
    xs = [np.append(p[:, 0], p[0, 0]) for p in proposals]
    ys = [np.append(p[:, 1], p[0, 1]) for p in proposals]
    shapely_verdicts = np.array([LinearRing(p).is_simple for p in proposals])
    assert np.array_equal(verdicts, shapely_verdicts), "amorsyn and shapely disagree"

    def run_ours():
        for p in proposals:
            is_simple(p)

    def run_compiled():
        for x, y in zip(xs, ys, strict=True):
            loop_is_simple_strict(x, y)

    def run_shapely():
        for p in proposals:
            _ = LinearRing(p).is_simple

    per_call = {}
    for name, function in [
        ("amorsyn is_simple (Python API)", run_ours),
        ("amorsyn loop_is_simple_strict (the sampler's check)", run_compiled),
        ("shapely LinearRing(points).is_simple", run_shapely),
    ]:
        cpu, _ = cpu_and_wall(function, repeats=3)
        per_call[name] = cpu / len(proposals)
    print(
        f"simplicity test on {len(proposals)} ESS proposals of {args.n_points} vertices "
        f"({verdicts.mean():.0%} simple), CPU us per call:"
    )
    shapely_time = per_call["shapely LinearRing(points).is_simple"]
    for name, seconds in per_call.items():
        print(f"  {name:56s} {seconds * 1e6:8.1f}   shapely / this = {shapely_time / seconds:6.1f}")

    rng = np.random.default_rng(2)
    cpu, wall = cpu_and_wall(lambda: sample_paths(args.paths, rng, n_points=args.n_points, iterations=args.iterations))
    ours = args.paths / cpu
    print(
        f"sampler, {args.n_points} points, {args.iterations} updates: amorsyn {ours:.2f} paths/s "
        f"per core ({cpu / args.paths:.3f} CPU s per path; wall {args.paths / wall:.2f} paths/s)"
    )
    rng = np.random.default_rng(3)
    cpu, wall = cpu_and_wall(
        lambda: [shapely_slice_sampler(rng, args.n_points, args.iterations, 0.1) for _ in range(args.shapely_paths)]
    )
    baseline = args.shapely_paths / cpu
    print(
        f"sampler with shapely's check: {baseline:.3f} paths/s per core "
        f"({cpu / args.shapely_paths:.2f} CPU s per path; "
        f"wall {args.shapely_paths / wall:.3f} paths/s)"
    )
    print(f"speed-up of the sampler: {ours / baseline:.1f}x")


if __name__ == "__main__":
    main()

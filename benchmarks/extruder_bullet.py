"""Cost of the Bullet fiber simulator (extruder-path problem), and its ratio to the leash.

Run from the repository root (needs ``pip install amorsyn[bullet]``):

    python benchmarks/extruder_bullet.py [--paths 3] [--seed 0] [--material carbon-fiber]
                                         [--dask] [--crosscheck]
                                         [--baseline REV [--repeats 2] [--failure-cases]]

Designs are seeded smooth closed curves: a radial Fourier series with 1/k^2-decaying
harmonics, scaled to perimeter 10 and started at the origin, like the problem's GP loops
(perimeter 8-11). Each is cut to the part the nozzle travels while laying 4.35 units of fiber
(``leash.printed_prefix`` with the leash preset of the same material). Both simulators lay the
same cut paths in this run, on one thread, and the script prints seconds per path for each and
their ratio. It also prints what limits the Bullet speed: steps per path, live links, chain
rebuilds and solver iterations.

``--dask`` runs the same paths through a ``distributed.LocalCluster(n_workers=2,
threads_per_worker=1)``. Each path is one ``client.map`` task calling
``simulate_paths_bullet`` (the problem wiring is not needed), and the script reports paths per
second.

``--baseline REV`` loads ``bullet.py`` as it was at git revision REV (for example the commit
before a speed-up) beside the current one, lays the same paths with both, alternating, and
prints CPU and wall seconds per path for each and their ratio (the best of ``--repeats`` runs
of each, since other jobs on the machine slow single runs). It also checks that both engines
lay bit-identical fibers and fails if they do not. With ``--failure-cases`` the paths are
instead a fixed selection from ``extruder_bullet_failures.py``'s groups (``IDENTITY_CASES``:
ellipses, a rounded triangle, the three shapes, three of the sampler's test paths).
``--time-step DT`` runs the current engine at time step DT instead, a physics change: the table
then gives the Chamfer distance between the two engines' fibers, and of each to the leash
preset's fiber, in place of the identity check.

``--crosscheck`` lays the paper's square, star and H shapes (length 4.35) with both simulators.
It prints the Chamfer distance between the two fibers for the leash preset, then fits the
leash's (l, lambda_b) to the Bullet fibers of the three shapes.
"""

from __future__ import annotations

import os

# Pin BLAS/OpenMP pools to one thread before NumPy loads, so the figures are single-core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import dataclasses
import importlib.util
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from amorsyn.problems.extruder_path.bullet import (
    BulletParams,
    bullet_material,
    lay_fiber_bullet,
    simulate_paths_bullet,
)
from amorsyn.problems.extruder_path.leash import (
    lay_fiber,
    printed_prefix,
    simulate_paths,
)
from amorsyn.problems.extruder_path.materials import material


def smooth_closed_curves(
    count: int, points: int, rng: np.random.Generator, *, perimeter: float = 10.0
) -> list[np.ndarray]:
    """Closed curves r(phi) = 1 + sum_k (a_k cos k phi + b_k sin k phi) / k^2, from the origin."""
    harmonics = np.arange(2, 13)
    phi = np.linspace(0.0, 2.0 * np.pi, points)  # the last angle closes the loop
    curves = []
    for _ in range(count):
        a, b = rng.normal(size=(2, harmonics.size)) * (0.35 / harmonics**2)
        radius = 1.0 + a @ np.cos(np.outer(harmonics, phi)) + b @ np.sin(np.outer(harmonics, phi))
        curve = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=1)
        curve *= perimeter / np.hypot(*np.diff(curve, axis=0).T).sum()
        curves.append(curve - curve[0])
    return curves


def _timed(fn):
    """(result, wall seconds, CPU seconds) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return result, time.perf_counter() - wall, time.process_time() - cpu


def _best_wall(fn, repeats: int = 5) -> float:
    return min(_timed(fn)[1] for _ in range(repeats))


def serial(paths: list[np.ndarray], curves: list[np.ndarray], bullet: BulletParams, leash) -> float:
    """Time both simulators on each path; returns the mean Bullet wall seconds per path.

    The leash's batched figure lays the uncut curves in one ``simulate_paths`` call (the
    fiber limit stops it at the same place), since the cut paths differ in length.
    """
    print(
        f"{'path':>4} {'travel':>6} {'Bullet s':>8} {'CPU s':>6} {'steps':>6} {'ms/step':>7} "
        f"{'live':>9} {'builds':>6} {'leash ms':>8} {'ratio':>6}"
    )
    walls, leash_walls = [], []
    for i, path in enumerate(paths):
        stats: dict = {}
        laid, wall, cpu = _timed(lambda p=path, s=stats: lay_fiber_bullet(p, bullet, stats=s))
        leash_wall = _best_wall(lambda p=path: lay_fiber(p, leash))
        walls.append(wall)
        leash_walls.append(leash_wall)
        print(
            f"{i:4d} {laid.extruder_arclength[-1]:6.2f} {wall:8.2f} {cpu:6.2f} "
            f"{stats['steps']:6d} {1e3 * wall / stats['steps']:7.3f} "
            f"{stats['live_links_mean']:5.1f}/{stats['live_links_max']:<3d} "
            f"{stats['chain_builds']:6d} {1e3 * leash_wall:8.1f} {wall / leash_wall:6.0f}"
        )
    mean, leash_mean = float(np.mean(walls)), float(np.mean(leash_walls))
    batch = _best_wall(lambda: simulate_paths(np.stack(curves), leash)) / len(curves)
    print(
        f"mean: Bullet {mean:.2f} s/path; leash {1e3 * leash_mean:.1f} ms/path one path per "
        f"call (ratio {mean / leash_mean:.0f}x), {1e3 * batch:.2f} ms/path batched "
        f"(ratio {mean / batch:.0f}x); solver iterations {bullet.solver_iterations}, "
        f"time step {bullet.time_step}"
    )
    return mean


def with_dask(paths: list[np.ndarray], bullet: BulletParams, serial_seconds: float) -> None:
    """The same paths as one-path tasks on a 2-worker, 1-thread-each local cluster."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster,
        Client(cluster) as client,
    ):
        client.run(lambda: __import__("amorsyn.problems.extruder_path.bullet"))  # warm up
        start = time.perf_counter()
        futures = client.map(simulate_paths_bullet, [p[None] for p in paths], [bullet] * len(paths), pure=False)
        rows = client.gather(futures)
        wall = time.perf_counter() - start
    failed = sum(int(np.isnan(r).any()) for r in rows)
    print(
        f"dask LocalCluster(2 workers x 1 thread): {len(paths)} paths in {wall:.1f} s = "
        f"{len(paths) / wall:.3f} paths/s ({failed} failed); serial {1 / serial_seconds:.3f} "
        f"paths/s -> speed-up {serial_seconds * len(paths) / wall:.2f}x"
    )


IDENTITY_CASES = (
    "ellipse-p4.3-a2",
    "ellipse-p1-a1",
    "rounded-3gon-p4.3",
    "square-0deg",
    "star-90deg",
    "H-180deg",
    "test-0",
    "test-1",
    "test-2",
)
"""Paths of the failure benchmark laid by both engines with ``--baseline --failure-cases``."""


def failure_cases(material_name: str, seed: int) -> dict[str, np.ndarray]:
    """``IDENTITY_CASES`` from the failure benchmark's groups (its test paths at ``seed``)."""
    import tempfile

    from extruder_bullet_failures import shape_paths, smooth_paths, test_paths

    cache = Path(tempfile.gettempdir()) / f"amorsyn-bullet-test-paths-{material_name}-seed{seed}.npy"
    cases = {**smooth_paths(), **shape_paths(), **test_paths(material_name, seed, 3, cache)}
    return {name: cases[name] for name in IDENTITY_CASES}


def load_engine_at(rev: str):
    """The Bullet engine module as it was at git revision ``rev``, imported under its own name."""
    root = Path(__file__).resolve().parents[1]
    source = subprocess.run(
        ["git", "show", f"{rev}:src/amorsyn/problems/extruder_path/bullet.py"],
        cwd=root,
        capture_output=True,
        text=True,
        check=False,
    )
    if source.returncode != 0:
        sys.exit(f"extruder_bullet.py: error: cannot read bullet.py at {rev!r}: {source.stderr.strip()}")
    name = "bullet_at_" + rev.replace("~", "_").replace("^", "_")
    spec = importlib.util.spec_from_loader(name, loader=None)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up here
    exec(compile(source.stdout, f"{rev}:bullet.py", "exec"), module.__dict__)
    return module


def against_baseline(
    paths: dict[str, np.ndarray], rev: str, material_name: str, repeats: int, time_step: float | None = None
) -> None:
    """Seconds per path, the engine at ``rev`` vs the current one, and a bit-identity check.

    With ``time_step``, the current engine runs at that time step instead (a physics change, so
    no bit identity): the table then gives the Chamfer distance between the two engines' fibers
    and of each to the leash preset's fiber.
    """
    from amorsyn.problems.extruder_path import bullet as current
    from amorsyn.problems.extruder_path.geometry import chamfer_distance

    baseline = load_engine_at(rev)
    engines = {"baseline": baseline, "current": current}
    leash = material(material_name)
    print(f"baseline: bullet.py at {rev}; best of {repeats} alternating runs per engine and path")
    if time_step is not None:
        print(f"the current engine at time step {time_step} (the baseline at its default)")
    last = f"{'same':>5}" if time_step is None else f"{'B-vs-B':>7} {'base-vs-leash':>13} {'new-vs-leash':>12}"
    print(f"{'path':>17} {'base CPU s':>10} {'new CPU s':>9} {'ratio':>5} {'base wall':>9} {'new wall':>8} {last}")
    chamfers = []
    totals = {name: [0.0, 0.0] for name in engines}
    mismatches = 0
    for label, path in paths.items():
        best = {name: [math.inf, math.inf] for name in engines}
        fibers = {}
        for _ in range(repeats):
            for name, engine in engines.items():
                params = engine.bullet_material(material_name)
                if time_step is not None and engine is current:
                    params = dataclasses.replace(params, time_step=time_step)
                start_wall, start_cpu = time.perf_counter(), time.process_time()
                fibers[name] = engine.lay_fiber_bullet(path, params)
                cpu, wall = time.process_time() - start_cpu, time.perf_counter() - start_wall
                best[name] = [min(best[name][0], cpu), min(best[name][1], wall)]
        old, new = fibers["baseline"], fibers["current"]
        identical = old.ran_out_of_fiber == new.ran_out_of_fiber and all(
            np.array_equal(getattr(old, f), getattr(new, f)) for f in ("extruder", "fiber", "extruder_arclength")
        )
        mismatches += not identical
        for name in engines:
            totals[name][0] += best[name][0]
            totals[name][1] += best[name][1]
        (bc, bw), (nc, nw) = best["baseline"], best["current"]
        if time_step is None:
            last = f"{str(identical):>5}"
        else:
            leash_fiber = lay_fiber(path, leash).fiber
            row = (
                chamfer_distance(old.fiber, new.fiber),
                chamfer_distance(old.fiber, leash_fiber),
                chamfer_distance(new.fiber, leash_fiber),
            )
            chamfers.append(row)
            last = f"{row[0]:7.4f} {row[1]:13.4f} {row[2]:12.4f}"
        print(f"{label:>17} {bc:10.2f} {nc:9.2f} {bc / nc:5.2f} {bw:9.2f} {nw:8.2f} {last}")
    (bc, bw), (nc, nw) = totals["baseline"], totals["current"]
    n = len(paths)
    print(
        f"mean: baseline {bc / n:.2f} CPU s/path ({bw / n:.2f} wall), current {nc / n:.2f} CPU s/path "
        f"({nw / n:.2f} wall); speed-up {bc / nc:.2f}x CPU, {bw / nw:.2f}x wall; "
        f"{n - mismatches} of {n} fibers bit-identical"
    )
    if time_step is not None:
        mean = np.mean(chamfers, axis=0)
        print(
            f"mean Chamfer: baseline vs time step {time_step} {mean[0]:.4f}; to the leash preset: "
            f"baseline {mean[1]:.4f}, time step {time_step} {mean[2]:.4f}"
        )
    elif mismatches:
        sys.exit(f"extruder_bullet.py: error: {mismatches} of {n} fibers differ from the baseline's")


def crosscheck(bullet: BulletParams, leash) -> None:
    """Chamfer Bullet vs leash on the paper's shapes, and the best-fitting leash."""
    from amorsyn.applications.printing.crosscheck import (
        cross_check,
        fit_leash_to_bullet,
        lay_bullet_fibers,
    )
    from amorsyn.problems.extruder_path.shapes import shape

    names = ("square", "star", "H")
    shapes = [shape(name) for name in names]
    start = time.perf_counter()
    fibers = lay_bullet_fibers(shapes, bullet)
    print(f"crosscheck: laid {len(shapes)} shapes with Bullet in {time.perf_counter() - start:.0f} s")
    preset = cross_check(shapes, bullet, leash, bullet_fibers=fibers)
    fitted = fit_leash_to_bullet(shapes, bullet, bullet_fibers=fibers)
    best = cross_check(shapes, bullet, fitted, bullet_fibers=fibers)
    print(f"{'shape':>6} {'Bullet raw':>10} {'leash raw':>9} {'B-vs-leash':>10} {'B-vs-fit':>8}")
    for i, name in enumerate(names):
        print(
            f"{name:>6} {preset['bullet_deformation'][i]:10.4f} "
            f"{preset['leash_deformation'][i]:9.4f} {preset['chamfer'][i]:10.4f} "
            f"{best['chamfer'][i]:8.4f}"
        )
    print(
        f"mean Chamfer Bullet vs leash preset (l={leash.free_length}, "
        f"lambda_b={leash.bending_length}): {preset['mean_chamfer']:.4f}; best-fit leash "
        f"l={fitted.free_length:.4f}, lambda_b={fitted.bending_length:.4f}: "
        f"{best['mean_chamfer']:.4f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=3, help="random curves to lay")
    parser.add_argument("--points", type=int, default=1000, help="points per closed curve")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--material", default="carbon-fiber", choices=("carbon-fiber", "kevlar"))
    parser.add_argument("--dask", action="store_true", help="also run on a 2-worker cluster")
    parser.add_argument("--crosscheck", action="store_true", help="square/star/H vs the leash")
    parser.add_argument("--baseline", metavar="REV", help="compare with bullet.py at this git revision")
    parser.add_argument("--repeats", type=int, default=2, help="runs per engine and path with --baseline")
    parser.add_argument("--time-step", type=float, help="with --baseline: run the current engine at this step")
    parser.add_argument("--failure-cases", action="store_true", help="with --baseline: IDENTITY_CASES' paths")
    args = parser.parse_args()

    bullet, leash = bullet_material(args.material), material(args.material)
    curves = smooth_closed_curves(args.paths, args.points, np.random.default_rng(args.seed))
    paths = [printed_prefix(c, leash) for c in curves]
    if args.baseline:
        if args.failure_cases:
            print(f"the failure benchmark's paths {', '.join(IDENTITY_CASES)}; material {args.material}")
            cases = failure_cases(args.material, args.seed)
        else:
            print(f"{args.paths} curves (perimeter 10), cut to 4.35 of fiber; material {args.material}")
            cases = {f"curve-{i}": p for i, p in enumerate(paths)}
        against_baseline(cases, args.baseline, args.material, max(1, args.repeats), args.time_step)
        return
    print(f"{args.paths} curves (perimeter 10), cut to 4.35 of fiber; material {args.material}")
    seconds = serial(paths, curves, bullet, leash)
    if args.dask:
        with_dask(paths, bullet, seconds)
    if args.crosscheck:
        crosscheck(bullet, leash)


if __name__ == "__main__":
    main()

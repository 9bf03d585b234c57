"""Failure rate of the Bullet fiber simulator (extruder-path problem), by cause, and seconds per path.

Run from the repository root (needs ``pip install amorsyn[bullet]``):

    python benchmarks/extruder_bullet_failures.py OUT.jsonl [--limit N] [--groups smooth,shapes,test]
                                                  [--material carbon-fiber] [--seed 0]
                                                  [--wall-time-limit SECONDS]

The paths, in three groups:

* ``smooth``: smooth closed curves a user would plan, of the sizes ``amorsyn plan`` accepts
  (perimeter 1-4.3, within one print's 4.35 of fiber), started where a CSV would start them:
  ellipses of perimeter 1, 2, 3 and 4.3 and aspect ratios 1, 1.5, 2 and 3 (started at the end of
  the long axis, their tightest bend), and regular 3-, 4-, 5- and 6-gons with corners rounded to
  a sixth of their circumradius, of perimeter 1.5, 3 and 4.3. Points every 0.005, as ``plan``
  densifies a path before laying it;
* ``shapes``: the shape test's square, star and H, each turned about its start by 0, 30, ...,
  330 degrees (12 turns);
* ``test``: extruder paths drawn by the problem's own design sampler at ``--seed`` (500 of them,
  like the data's test split; the first ``--limit`` with that option).

Each path is laid once with ``lay_fiber_bullet``. A failure is counted under its cause (the
``cause`` of a ``BulletSimulationError``; for an engine without one, read from its message).
Results are appended to OUT.jsonl one path per line, and a rerun skips the paths already there,
so an interrupted run resumes. The table is printed at the end (and alone with ``--report``).
``--wall-time-limit`` raises the engine's wall-clock limit (600 s) for runs on a busy machine, or
at a low priority, whose prints would otherwise fail for the machine's load, not the engine's.
Run it with another engine on the path (``PYTHONPATH=other/src``) and another OUT to compare.
"""

from __future__ import annotations

import os

# Pin BLAS/OpenMP pools to one thread before NumPy loads, so the figures are single-core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections import Counter, defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from amorsyn.problems.extruder_path.bullet import BulletSimulationError, bullet_material, lay_fiber_bullet  # noqa: E402
from amorsyn.problems.extruder_path.shapes import SHAPES, shape  # noqa: E402

GROUPS = ("smooth", "shapes", "test")
STEP = 0.005  # point spacing of the smooth curves (``plan`` densifies to this)
_MESSAGE_CAUSES = (  # for engines whose errors carry no ``cause``
    ("wall-clock", "wall_clock"),
    ("time limit", "time_limit"),
    ("piles up", "pile_up"),
    ("non-finite", "non_finite"),
)


def _closed(points: np.ndarray, perimeter: float) -> np.ndarray:
    """A closed loop through ``points`` (first point repeated at the end), scaled to ``perimeter``,
    resampled every ``STEP`` and moved to start at the origin."""
    loop = np.concatenate([points, points[:1]])
    loop = loop * (perimeter / np.hypot(*np.diff(loop, axis=0).T).sum())
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(loop, axis=0).T))])
    s = np.linspace(0.0, arc[-1], max(8, math.ceil(arc[-1] / STEP)) + 1)
    out = np.stack([np.interp(s, arc, loop[:, 0]), np.interp(s, arc, loop[:, 1])], axis=1)
    return out - out[0]


def ellipse(perimeter: float, aspect: float) -> np.ndarray:
    """An ellipse of axes ``aspect`` : 1, counter-clockwise from the end of its long axis."""
    t = np.linspace(0.0, 2 * np.pi, 4000, endpoint=False)
    return _closed(np.stack([aspect * np.cos(t), np.sin(t)], axis=1), perimeter)


def rounded_polygon(perimeter: float, sides: int, rounding: float = 1 / 6) -> np.ndarray:
    """A regular polygon (circumradius 1) whose corners are arcs of radius ``rounding``, from the
    middle of a corner arc."""
    corners = np.exp(2j * np.pi * np.arange(sides) / sides)
    inner = corners * (1.0 - rounding / math.cos(math.pi / sides))  # the arcs' centres
    arcs = []
    for k, centre in enumerate(inner):
        a = 2 * np.pi * k / sides + np.linspace(-np.pi / sides, np.pi / sides, 60)
        arcs.append(centre + rounding * np.exp(1j * a))
    z = np.roll(np.concatenate(arcs), -30)  # start mid-arc of corner 0
    return _closed(np.stack([z.real, z.imag], axis=1), perimeter)


def smooth_paths() -> dict[str, np.ndarray]:
    cases = {}
    for perimeter in (1.0, 2.0, 3.0, 4.3):
        for aspect in (1.0, 1.5, 2.0, 3.0):
            cases[f"ellipse-p{perimeter:g}-a{aspect:g}"] = ellipse(perimeter, aspect)
    for perimeter in (1.5, 3.0, 4.3):
        for sides in (3, 4, 5, 6):
            cases[f"rounded-{sides}gon-p{perimeter:g}"] = rounded_polygon(perimeter, sides)
    return cases


def shape_paths() -> dict[str, np.ndarray]:
    cases = {}
    for name in SHAPES:
        points = shape(name)
        for turn in range(12):
            a = math.radians(30 * turn)
            rotation = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            cases[f"{name}-{30 * turn}deg"] = points @ rotation.T
    return cases


def test_paths(material: str, seed: int, count: int, cache: Path) -> dict[str, np.ndarray]:
    """The sampler's first ``count`` of 500 paths at ``seed`` (cached beside the output)."""
    if cache.exists():
        designs = np.load(cache)
    else:
        from amorsyn.problems.extruder_path.problem import ExtruderPath

        designs = ExtruderPath(material=material).sample(500, np.random.default_rng(seed))
        tmp = cache.with_suffix(".tmp.npy")
        np.save(tmp, designs)
        tmp.replace(cache)
    return {f"test-{i}": d - d[0] for i, d in enumerate(designs[:count])}


def cause_of(error: BulletSimulationError) -> str:
    cause = getattr(error, "cause", None)
    if cause:
        return str(cause)
    message = str(error)
    return next((c for key, c in _MESSAGE_CAUSES if key in message), "other")


def run(
    cases: dict[str, tuple[str, np.ndarray]], out: Path, material: str, wall_time_limit: float | None = None
) -> None:
    done = set()
    if out.exists():
        done = {json.loads(line)["case"] for line in out.read_text().splitlines() if line.strip()}
    todo = [(name, group, path) for name, (group, path) in cases.items() if name not in done]
    params = bullet_material(material)
    if wall_time_limit is not None:
        params = dataclasses.replace(params, wall_time_limit=wall_time_limit)
    with out.open("a") as log:
        for name, group, path in tqdm(todo, desc="Bullet paths", unit="path"):
            stats: dict = {}
            start = time.perf_counter()
            try:
                lay_fiber_bullet(path, params, stats=stats)
                cause, message = "", ""
            except BulletSimulationError as e:
                cause, message = cause_of(e), str(e)
            record = {
                "case": name,
                "group": group,
                "cause": cause,
                "message": message,
                "seconds": time.perf_counter() - start,
                **{k: stats.get(k) for k in ("simulated_seconds", "live_links_max")},
            }
            log.write(json.dumps(record) + "\n")
            log.flush()


def report(out: Path, names: set[str]) -> None:
    rows = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r["case"] in names]
    by_group: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_group[r["group"]].append(r)
    causes = sorted({r["cause"] for r in rows if r["cause"]})
    header = f"{'group':>8} {'paths':>5} {'failed':>6} {'rate %':>6} " + " ".join(f"{c:>10}" for c in causes)
    print(header + f" {'s/path':>6}")
    for group in [*GROUPS, "all"]:
        part = rows if group == "all" else by_group.get(group, [])
        if not part:
            continue
        counts = Counter(r["cause"] for r in part if r["cause"])
        failed = sum(counts.values())
        seconds = float(np.mean([r["seconds"] for r in part]))
        print(
            f"{group:>8} {len(part):5d} {failed:6d} {100 * failed / len(part):6.2f} "
            + " ".join(f"{counts.get(c, 0):10d}" for c in causes)
            + f" {seconds:6.1f}"
        )
    for r in rows:
        if r["cause"]:
            print(f"  failed {r['case']}: {r['message']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="results file (JSON lines; a rerun resumes it)")
    parser.add_argument("--limit", type=int, default=500, help="test paths to lay (of 500)")
    parser.add_argument("--groups", default=",".join(GROUPS), help="comma-separated: smooth, shapes, test")
    parser.add_argument("--material", default="carbon-fiber", choices=("carbon-fiber", "kevlar"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the test paths")
    parser.add_argument("--report", action="store_true", help="only print the table of OUT")
    parser.add_argument("--wall-time-limit", type=float, help="wall-clock seconds per print (engine: 600)")
    args = parser.parse_args()
    groups = [g for g in args.groups.split(",") if g]
    if unknown := set(groups) - set(GROUPS):
        parser.error(f"unknown groups {sorted(unknown)}; known: {', '.join(GROUPS)}")
    out = Path(args.out)
    cases: dict[str, tuple[str, np.ndarray]] = {}
    if "smooth" in groups:
        cases.update({k: ("smooth", v) for k, v in smooth_paths().items()})
    if "shapes" in groups:
        cases.update({k: ("shapes", v) for k, v in shape_paths().items()})
    if "test" in groups:
        cache = out.parent / f"test-paths-{args.material}-seed{args.seed}.npy"
        tests = test_paths(args.material, args.seed, min(args.limit, 500), cache)
        cases.update({k: ("test", v) for k, v in tests.items()})
    if not args.report:
        if args.wall_time_limit is not None and not args.wall_time_limit > 0:
            parser.error("--wall-time-limit must be > 0")
        run(cases, out, args.material, args.wall_time_limit)
    tests = f"; test paths: seed {args.seed}, the first {min(args.limit, 500)} of 500" if "test" in groups else ""
    print(f"material {args.material}; groups {', '.join(groups)}{tests}")
    report(out, set(cases))


if __name__ == "__main__":
    main()

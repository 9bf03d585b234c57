"""Turn an extruder-path reproduce directory's old report caches into extra parts (one time).

The extruder's results.md section used to run its own per-goal BFGS at aggregation time, cached in
DIR/extruder/direct-optimization/{test,shapes}-seed-S-do-W.npz (designs and seconds per goal), and
to re-simulate and refine designs there. It now reads extra parts that `amorsyn reproduce` makes
(ROOT/extra/, see amorsyn.config.ExtraPart). For a directory made before, this script

1. regenerates the test split, which directories kept in git leave out (only the shards that hold
   it, from the preset's data seed, cached in --shards), and checks it against the directory's own
   no-planning part (the true cost of printing each test goal);
2. hands every cached L_do run to its extra part as its progress (the part then only judges the
   cached designs with the true simulator and keeps the cached seconds);
3. makes the other extra parts with the pipeline (network forward passes, refine-after BFGS and
   corrections on the shapes, no-planning and the stored designs on the test goals);
4. removes the old caches once every extra part is done.

    python scripts/migrate_extruder_caches.py DIR [--shards CACHE_DIR] [--workers N]

Then `amorsyn reproduce extruder-path --preset P --out DIR --aggregate-only` writes the section.
"""

from __future__ import annotations

import argparse
import io
import json
import multiprocessing as mp
import os
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from amorsyn.data.dataset import Dataset
from amorsyn.data.files import atomic_write_bytes
from amorsyn.data.generation import default_shard_size, simulate_shard
from amorsyn.judge.evaluation import per_goal_cost
from amorsyn.pipeline import Reproduction
from amorsyn.pipeline.extras import save_partial
from amorsyn.problem.protocols import evaluation_goals


class WithoutData(Reproduction):
    """A reproduce directory whose data are not kept: its test split is given, train and val are empty."""

    def __init__(self, *args, test: Dataset, **kwargs):
        super().__init__(*args, **kwargs)
        self.test = test

    def splits(self) -> tuple[Dataset, Dataset, Dataset]:
        empty = self.test.subset(slice(0, 0))
        return empty, empty, self.test


def shard(problem, seed: int, k: int, size: int, cache: Path) -> dict[str, np.ndarray]:
    """Shard ``k`` of the dataset, from the cache or simulated (as amorsyn.data.generate makes it)."""
    path = cache / f"seed-{seed}-size-{size}-shard-{k:06d}.npz"
    if not path.is_file():
        result = simulate_shard(problem, seed, k, size)
        buf = io.BytesIO()
        np.savez(buf, theta=result["theta"], u=result["u"], g=result["g"], ok=result["ok"])
        atomic_write_bytes(path, buf.getvalue())
    with np.load(path) as z:
        return {name: z[name] for name in ("theta", "u", "g", "ok")}


def test_split(repro: Reproduction, cache: Path, workers: int) -> Dataset:
    """The test split, regenerated from the shards that hold it (the dataset had no failed samples)."""
    preset = repro.preset
    n, shard_size = preset.n_samples, default_shard_size(preset.n_samples)
    start, stop = sum(preset.split[:2]), sum(preset.split)
    first, last = start // shard_size, (stop - 1) // shard_size
    sizes = [min(shard_size, n - k * shard_size) for k in range(first, last + 1)]
    problem, keys = repro.problem(), list(range(first, last + 1))
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            shards = list(
                pool.map(shard, [problem] * len(keys), [preset.data_seed] * len(keys), keys, sizes, [cache] * len(keys))
            )
    else:
        shards = [shard(problem, preset.data_seed, k, size, cache) for k, size in zip(keys, sizes, strict=True)]
    ok = np.concatenate([s["ok"] for s in shards])
    if not ok.all():
        sys.exit(f"the regenerated shards {first}-{last} hold failed samples: the test split cannot be placed")
    offset = start - first * shard_size
    rows = slice(offset, offset + stop - start)
    stack = {name: np.concatenate([s[name] for s in shards])[rows] for name in ("theta", "u", "g")}
    return Dataset(stack["theta"], stack["u"], stack["g"], np.arange(start, stop))


def check_test_split(repro: Reproduction, test: Dataset) -> None:
    """The regenerated goals must be the directory's: printing each goal itself costs what its
    no-planning part recorded (to rounding: parts made by other releases differ in the last bits)."""
    seed, reg = repro.preset.seeds[0], repro.default_reg
    recorded = repro.runs.part_array(seed, reg, "no-planning", "true_cost")
    if recorded is None:
        sys.exit(f"{repro.out} has no no-planning part to check the regenerated test goals against")
    problem = repro.problem(reg)
    goals = evaluation_goals(problem, test)
    cost = per_goal_cost(problem, goals, problem.simulate(goals), goals)
    if recorded.shape != cost.shape or not np.allclose(cost, recorded, rtol=1e-9, atol=0):
        sys.exit(f"the regenerated test goals are not {repro.out}'s (no-planning costs differ)")


def old_cache(repro: Reproduction, seed: int, extra) -> Path | None:
    """The old report's cache of an L_do extra part (None: the part has none)."""
    if extra.method != "direct-optimization" or extra.objective.get("objective") != "do":
        return None
    weight = repro.extra_objective(extra)["reg_weight"]
    path = repro.out / "extruder" / "direct-optimization" / f"{extra.goals}-seed-{seed}-do-{weight:g}.npz"
    return path if path.is_file() else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="reproduce directory of extruder-path")
    parser.add_argument(
        "--shards",
        type=Path,
        default=Path("/tmp/amorsyn-extruder-shards"),
        help="where the regenerated test shards are cached",
    )
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    # the threads amorsyn reproduce runs with: BFGS results depend on how BLAS splits its sums
    threads = int(os.environ.get("AMORSYN_THREADS", "1"))
    torch.set_num_threads(threads)
    threadpool_limits(threads)
    record = json.loads((args.out / "preset.json").read_text())
    if record.get("problem") != "extruder-path":
        sys.exit(f"{args.out} is not an extruder-path reproduce directory")
    probe = Reproduction("extruder-path", record["preset"], args.out, overrides=record.get("overrides") or {})
    args.shards.mkdir(parents=True, exist_ok=True)
    test = test_split(probe, args.shards, args.workers)
    repro = WithoutData(
        "extruder-path",
        record["preset"],
        args.out,
        overrides=record.get("overrides") or {},
        workers=args.workers,
        progress=False,
        test=test,
    )
    check_test_split(repro, test)
    reg = repro.default_reg
    for seed, extra in repro.extra_keys(repro.preset.seeds):
        if repro.runs.has_extra(seed, reg, extra.name):
            continue
        cache = old_cache(repro, seed, extra)
        if cache is not None:
            n = len(repro.problem().goal_set(extra.goals, test)[: extra.n_goals])
            with np.load(cache) as z:
                theta, seconds = z["theta"][:n], z["seconds"][:n]
            save_partial(repro.runs.extra(seed, reg, extra.name, "partial.npz"), theta, seconds)
            print(f"seed {seed} {extra.name}: {len(theta)} of {n} designs from {cache.relative_to(args.out)}")
        repro.evaluate_extra(seed, extra)
    missing = [(s, e.name) for s, e in repro.extra_keys(repro.preset.seeds) if not repro.runs.has_extra(s, reg, e.name)]
    if missing:
        sys.exit(f"extra parts not made: {missing}; the old caches are kept")
    shutil.rmtree(args.out / "extruder" / "direct-optimization", ignore_errors=True)
    print(f"{args.out}: every extra part made; old caches removed")


if __name__ == "__main__":
    main()

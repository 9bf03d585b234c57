"""Resumable, parallel generation of a dataset, and the true simulator's calls that record each failure.

Shard ``k`` draws its designs and goals from a generator seeded by ``(seed, k)``, so the data depend on the seed
alone, never on how many workers or machines produced them, and an interrupted run resumes by computing only the
missing shards. Simulation runs on any ``concurrent.futures``-style executor: local processes by default, or a
Dask cluster.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import DataError, ProblemError
from ..problem.base import AbstractProblem
from ..problem.conditions import conditioned_goal, goal_conditions, simulate_under
from ..problem.protocols import Conditioned, SimulatedSamples, check_conditions
from ..problem.registry import problem_reference
from ..progress import progress as progress_bar
from . import executors
from .dataset import FORMAT, MANIFEST, read_manifest, shard_path, shard_sizes
from .files import atomic_write_text
from .shards import DIGESTS, ShardError, WriterLock, read_shard, shard_identity
from .shards import write_shard as write


# ---- shards ------------------------------------------------------------------------------------
def write_shard(
    directory: Path,
    manifest: dict[str, Any],
    k: int,
    start: int,
    theta: np.ndarray,
    u: np.ndarray,
    g: np.ndarray,
    ok: np.ndarray,
    errors: Iterable[str],
) -> str:
    """Write shard ``k`` (samples ``start:``) of the dataset ``manifest`` atomically, in the layout
    :func:`load` reads; returns its SHA-256 for the manifest (:mod:`amorsyn.shards`)."""

    identity = shard_identity(manifest, k, start, start + len(ok))
    arrays = {"theta": theta, "u": u, "g": g, "ok": ok, "errors": np.asarray(list(errors), dtype=str)}
    return write(shard_path(directory, k), identity, **arrays)


def shard_rng(seed: int, shard: int, stream: int) -> np.random.Generator:
    """Independent generator for (seed, shard, stream); stream 0 draws designs, 1 draws goals."""
    return np.random.default_rng(np.random.SeedSequence([seed, shard, stream]))


def simulate_shard(problem: AbstractProblem, seed: int, shard: int, size: int) -> dict[str, Any]:
    """Draw, simulate and extract the goals of one shard; runs in a worker process. A conditioned
    problem's conditions are drawn from stream 2 and simulated with (:mod:`amorsyn.conditions`)."""
    _limit_threads()
    t0 = time.perf_counter()
    if isinstance(problem, SimulatedSamples):  # designs drawn with their realizations (an optimizer's history)
        theta, u, c = problem.simulated_samples(size, shard_rng(seed, shard, 0))
        errors = ["" if ok else "simulation failed (non-finite realization)" for ok in problem.simulated_rows(u)]
    else:
        theta = problem.sample(size, shard_rng(seed, shard, 0))
        c = problem.sample_conditions(size, shard_rng(seed, shard, 2)) if isinstance(problem, Conditioned) else None
        check_conditions(problem, c, "drawn conditions")
        t0 = time.perf_counter()
        u, errors = _simulate_safely(problem, theta, c)
    seconds, ok = time.perf_counter() - t0, np.asarray(np.isfinite(u.reshape(len(u), -1)).all(axis=1))
    g = np.full((size, *problem.goal_shape), np.nan)
    if ok.any():
        g[ok] = conditioned_goal(problem, theta[ok], u[ok], shard_rng(seed, shard, 1), None if c is None else c[ok])
    bad_goals = set(np.flatnonzero(ok & ~np.isfinite(g.reshape(size, -1)).all(axis=1)).tolist())
    if bad_goals:  # a sample is ok only if all of it is finite: loaders refuse NaN rows marked ok
        ok[sorted(bad_goals)] = False
        errors = ["goal not finite" if i in bad_goals else e for i, e in enumerate(errors)]
    return {"theta": theta, "u": u, "g": g, "ok": ok, "errors": errors, "seconds": seconds}


def _simulate_safely(
    problem: AbstractProblem, theta: np.ndarray, conditions: np.ndarray | None = None
) -> tuple[np.ndarray, list[str]]:
    """Simulate a batch; returns realizations and one error message per sample ('' if fine).

    If the whole batch raises, it is retried sample by sample so one bad sample fails alone.
    """
    shape = (len(theta), *problem.realization_shape)
    try:
        u = np.asarray(simulate_under(problem, theta, conditions), dtype=np.float64)
        if u.shape != shape:
            raise ValueError(f"simulate returned shape {u.shape}, expected {shape}")
    except Exception:
        if len(theta) == 1:
            return np.full(shape, np.nan), [_describe_current_exception()]
        parts = [
            _simulate_safely(problem, theta[i : i + 1], None if conditions is None else conditions[i : i + 1])
            for i in range(len(theta))
        ]
        return np.concatenate([p[0] for p in parts]), [p[1][0] for p in parts]
    ok = problem.simulated_rows(u)
    return u, ["" if good else "simulation failed (non-finite realization)" for good in ok]


def _describe_current_exception() -> str:
    exc = sys.exc_info()[1]
    return f"{type(exc).__name__}: {exc}"


def _limit_threads() -> None:
    # One thread per process: we parallelise with processes, and the other core is often busy.
    import torch

    torch.set_num_threads(1)


# ---- generation --------------------------------------------------------------------------------
def dataset_manifest(problem: AbstractProblem, n: int, seed: int, shard_size: int) -> dict[str, Any]:
    """What ``dataset.json`` records of a generated dataset (an imported one adds to it)."""

    return {
        "format": FORMAT,
        "problem": problem_reference(problem),
        "problem_config": problem.config(),
        "n": int(n),
        "seed": int(seed),
        "shard_size": int(shard_size),
        "design_shape": list(problem.design_shape),
        "realization_shape": list(problem.realization_shape),
        "goal_shape": list(problem.goal_shape),
        "amorsyn_version": __version__,
        "source": "generated",
    }


def default_shard_size(n: int) -> int:
    """About 100 shards, 10 to 1000 samples each. It depends on ``n`` only, never on the number of
    workers, because the shard size fixes how the seed's random streams are cut."""
    return int(min(1000, max(10, -(-n // 100))))


def check_generate_arguments(n: Any, seed: Any, shard_size: Any, workers: Any) -> None:
    """Refuse settings that cannot make a dataset, before anything is written."""

    for flag, value, least in (("--n", n, 1), ("--seed", seed, 0), ("--shard-size", shard_size, 1)):
        if value is None and flag == "--shard-size":
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise DataError(f"{flag} must be {'positive' if least else '0 or more'} (a whole number), got {value!r}")
    executors.check_workers(workers)


def generate(
    problem: AbstractProblem,
    n: int,
    out: Path,
    *,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    shard_size: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Generate (or resume) a dataset of ``n`` samples in directory ``out``.

    Every shard already there is verified (:func:`amorsyn.shards.read_shard`) before it counts; a
    damaged, foreign or substituted one is recomputed, with one line naming it. One run writes into
    a directory at a time (:class:`amorsyn.shards.WriterLock`). Returns a summary: samples done,
    failures, seconds, samples per second, shards recomputed.

    Raises:
        DataError: bad settings; ``out`` holds a different dataset (other problem, seed, size or
            shard size, or imported data) or is being written by another run.
        ProblemError: the sampler draws designs outside ``design_bounds()``; checked on every
            shard's designs before anything is simulated or written.
    """

    check_generate_arguments(n, seed, shard_size, workers)
    out = Path(out)
    if shard_size is None:
        shard_size = default_shard_size(n)
    sizes = shard_sizes(n, shard_size)
    starts = [sum(sizes[:k]) for k in range(len(sizes))]
    _check_sampler(problem, seed, sizes)
    out.mkdir(parents=True, exist_ok=True)
    with WriterLock(out):
        manifest = dataset_manifest(problem, n, seed, shard_size)
        if (out / MANIFEST).exists():
            old = {"source": "generated", **read_manifest(out)}  # manifests from before "source"
            keys = ("problem", "problem_config", "n", "seed", "shard_size", "source")
            diff = [k for k in keys if old.get(k) != manifest[k]]
            if diff:
                raise DataError(
                    f"{out} holds a different dataset ({', '.join(f'{k}={old.get(k)!r}' for k in diff)}); "
                    "choose another --out or the same settings to resume"
                )
            manifest = {**read_manifest(out)}  # kept as written (an old one is upgraded with digests)
        manifest.setdefault(DIGESTS, {})
        # holding the lock, no other run has temporary files here: any left were a killed run's
        for stale in [*out.glob(".shard-*.tmp"), *out.glob(f".{MANIFEST}.*.tmp")]:
            stale.unlink(missing_ok=True)
        digests, todo = _verified_shards(problem, out, manifest, sizes, starts)
        changed = digests != manifest[DIGESTS] or not (out / MANIFEST).exists()
        manifest[DIGESTS] = digests  # finish() adds to it
        if changed:
            _write_manifest(out, manifest)
        done_samples = n - sum(sizes[k] for k in todo)
        failed = 0
        t0 = time.perf_counter()
        bar = progress_bar(
            total=n,
            initial=done_samples,
            unit="sample",
            desc=f"generate {problem.name}",
            disable=not progress,
            smoothing=0.1,
        )

        def finish(k: int, result: dict[str, Any]) -> None:
            nonlocal failed
            digest = write_shard(
                out, manifest, k, starts[k], result["theta"], result["u"], result["g"], result["ok"], result["errors"]
            )
            digests[shard_path(out, k).name] = digest
            _write_manifest(out, manifest)
            failed += int((~result["ok"]).sum())
            bar.update(len(result["ok"]))
            bar.set_postfix(failed=failed)

        def kept() -> str:
            return f"the {len(digests)} of {len(sizes)} shards finished are kept"

        used = 1 if scheduler else executors.capped_workers(workers, len(todo)) if todo else 1
        with executors.open_executor(used, scheduler) as executor:
            if executor is None:
                for k in todo:
                    finish(k, simulate_shard(problem, seed, k, sizes[k]))
            else:
                tasks = [(k, (simulate_shard, problem, seed, k, sizes[k])) for k in todo]
                executors.run_all(executor, tasks, finish, scheduler=scheduler, kept=kept)
        bar.close()
    seconds = time.perf_counter() - t0
    computed = n - done_samples
    return {
        "n": n,
        "computed": computed,
        "resumed_from": done_samples,
        "failed": failed,
        "seconds": seconds,
        "samples_per_second": computed / seconds if seconds > 0 else float("nan"),
    }


def _write_manifest(out: Path, manifest: dict[str, Any]) -> None:

    digests = manifest[DIGESTS]
    manifest[DIGESTS] = {name: digests[name] for name in sorted(digests)}  # the same file however the run went
    atomic_write_text(out / MANIFEST, json.dumps(manifest, indent=2))
    manifest[DIGESTS] = digests


def _verified_shards(
    problem: AbstractProblem, out: Path, manifest: dict[str, Any], sizes: list[int], starts: list[int]
) -> tuple[dict[str, str], list[int]]:
    """Digests of the shards already present that pass every check, and the shards to compute."""

    digests: dict[str, str] = {}
    todo = []
    for k, size in enumerate(sizes):
        path = shard_path(out, k)
        if not path.is_file():
            todo.append(k)
            continue
        try:
            shard = read_shard(path, manifest, k, starts[k], starts[k] + size, require_listed=False)
            if shard.identity is None and not np.array_equal(
                shard.theta, problem.sample(size, shard_rng(manifest["seed"], k, 0))
            ):  # written before identities: its designs must be the ones this seed draws
                raise ShardError(f"shard {path} holds other designs than seed {manifest['seed']} draws")
        except ShardError as e:
            print(f"amorsyn: {e}; recomputing it", file=sys.stderr)
            todo.append(k)
            continue
        digests[path.name] = shard.digest
    return digests, todo


def _check_sampler(problem: AbstractProblem, seed: int, sizes: list[int]) -> None:
    """Refuse a sampler that draws outside the hard design bounds. The shards' designs are drawn
    here exactly as the workers will draw them (sampling only), so nothing is simulated first."""
    if problem.design_bounds() is None:
        return
    outside, first, start = 0, -1, 0
    for k, size in enumerate(sizes):
        rows = problem.outside_design_bounds(problem.sample(size, shard_rng(seed, k, 0)))
        if rows.any() and first < 0:
            first = start + int(np.argmax(rows))
        outside += int(rows.sum())
        start += size
    if outside:
        raise ProblemError(
            f"the sampler of {problem.name} drew {outside} of {start} designs outside its design_bounds() "
            f"(first: sample {first}); the bounds are hard: widen them or keep the sampler inside "
            "(a box the prior may exceed is soft_design_box())"
        )


def simulate(problem: AbstractProblem, theta: np.ndarray, **options: Any) -> np.ndarray:
    """Run the true simulator on ``theta`` in parallel; failed samples are NaN rows. A conditioned
    problem needs the designs' ``goals`` (row-aligned), whose conditions it simulates under.
    ``options``: ``workers``, ``scheduler``, ``chunk``, ``goals`` of :func:`simulate_with_errors`."""
    return simulate_with_errors(problem, theta, **options)[0]


def simulate_with_errors(
    problem: AbstractProblem,
    theta: np.ndarray,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    chunk: int | None = None,
    goals: np.ndarray | None = None,
) -> tuple[np.ndarray, list[str]]:
    """:func:`simulate`, and each sample's simulator error ('' where it was simulated)."""

    theta, conditions = np.asarray(theta), goal_conditions(problem, goals)
    executors.check_workers(workers)
    chunk = max(1, -(-len(theta) // max(4 * workers, 1))) if chunk is None else chunk
    chunks = [
        (theta[i : i + chunk], None if conditions is None else conditions[i : i + chunk])
        for i in range(0, len(theta), chunk)
    ]
    if not scheduler and workers > 1:
        workers = executors.capped_workers(workers, len(chunks), "batches")
    with executors.open_executor(workers, scheduler) as executor:
        if executor is None:
            results = [_simulate_safely(problem, *c) for c in chunks]
        else:
            results = [f.result() for f in [executor.submit(_simulate_safely, problem, *c) for c in chunks]]
    if not results:
        return np.zeros((0, *problem.realization_shape)), []
    return np.concatenate([r[0] for r in results]), [e for r in results for e in r[1]]

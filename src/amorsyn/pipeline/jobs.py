"""Units of work of a reproduce run and the scheduler that runs them in up to N processes.

A job is a small frozen dataclass naming what to do; :meth:`Reproduction.run_job` does it. Jobs
cross process boundaries by pickling, so they hold names and numbers only, and a worker rebuilds
the :class:`~amorsyn.pipeline.Reproduction` from its directory.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..data.executors import available_cores, exit_with_parent


@dataclass(frozen=True)
class TrainSurrogate:
    """Fit one seed's surrogate."""

    seed: int


@dataclass(frozen=True)
class TrainEnsemble:
    """Fit one method's networks at these (seed, weight) pairs as one ensemble."""

    method: str
    keys: tuple[tuple[int, float], ...]


@dataclass(frozen=True)
class EvaluatePart:
    """Build one method for one (seed, weight) and judge it with the true simulator."""

    seed: int
    reg: float
    method: str


@dataclass(frozen=True)
class TrueOptimization:
    """BFGS through the true simulator at the wanted weights (first seed only)."""

    reg_filter: tuple[float, ...] | None = None


@dataclass(frozen=True)
class RunSeed:
    """Every remaining part of one seed, in report order."""

    seed: int
    reg_filter: tuple[float, ...] | None = None


Job = TrainSurrogate | TrainEnsemble | EvaluatePart | TrueOptimization | RunSeed


def follow_ups(job: Job) -> list[Job]:
    """Jobs a finished job makes ready: an ensemble's evaluation parts, one per member."""
    if isinstance(job, TrainEnsemble):
        return [EvaluatePart(seed, reg, job.method) for seed, reg in job.keys]
    return []


def run_jobs(
    jobs: Sequence[Job],
    run: Callable[[Job], None],
    *,
    workers: int = 1,
    worker: Callable[..., None] | None = None,
    worker_args: tuple[Any, ...] = (),
) -> None:
    """Run ``jobs``, each followed by its :func:`follow_ups` (which go first in the queue).

    With ``workers`` > 1 and more than one job, jobs run in that many spawned processes, each
    calling ``worker(*worker_args, job)``; otherwise ``run(job)`` in this process.
    """
    queue = list(jobs)
    cores = available_cores()
    if workers > cores:  # a job trains networks on one core: more processes only cost memory
        print(f"amorsyn: using {cores} worker processes, not {workers} ({cores} cores available)", file=sys.stderr)
        workers = cores
    if workers <= 1 or len(queue) <= 1 or worker is None:
        while queue:
            job = queue.pop(0)
            run(job)
            queue[:0] = follow_ups(job)
        return
    import multiprocessing as mp
    import os
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    # our own queue rather than the pool's: follow-ups must overtake jobs submitted earlier
    with ProcessPoolExecutor(
        workers, mp_context=mp.get_context("spawn"), initializer=exit_with_parent, initargs=(os.getpid(),)
    ) as pool:
        running: dict[Any, Job] = {}
        while queue or running:
            while queue and len(running) < workers:
                job = queue.pop(0)
                running[pool.submit(worker, *worker_args, job)] = job
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                future.result()
                queue[:0] = follow_ups(running.pop(future))

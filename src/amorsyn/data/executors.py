"""Where simulations run: local worker processes or a Dask cluster, within the machine's means.

* Local workers are capped at the cores this process may use and at the number of tasks (one line
  says so): a process per task beyond that only costs memory (a whole process each, PyTorch included).
* A worker exits when the process that started it dies, so killing the main process alone leaves
  no idle workers behind.
* With Dask, losing the scheduler, or having no live worker for ``AMORSYN_DASK_NO_WORKERS_TIMEOUT``
  seconds (default 300), ends the run with one line; finished results are kept by the caller.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from ..errors import DataError

NO_WORKERS_TIMEOUT = "AMORSYN_DASK_NO_WORKERS_TIMEOUT"


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def check_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise DataError(f"--workers must be positive (a whole number), got {workers!r}")
    return workers


def capped_workers(workers: int, tasks: int, what: str = "shards") -> int:
    """``workers`` limited to the available cores and to ``tasks``; says so in one line if limited."""
    check_workers(workers)
    cores = available_cores()
    used = max(1, min(workers, cores, tasks))
    if used < workers:
        print(
            f"amorsyn: using {used} worker processes, not {workers} ({cores} cores available, {tasks} {what} to run)",
            file=sys.stderr,
        )
    return used


def exit_with_parent(parent: int) -> None:
    """Worker initializer: leave as soon as the parent process is gone.

    A watchdog thread rather than prctl(PR_SET_PDEATHSIG): the kernel sends that signal when the
    *thread* that forked the worker ends, and a process pool may start workers from a helper
    thread, which would kill healthy workers. A dead parent reparents the worker (getppid changes).
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="amorsyn-parent-watchdog", daemon=True).start()


@contextmanager
def open_executor(workers: int = 1, scheduler: str | None = None) -> Iterator[Executor | None]:
    """An executor for simulation: a Dask cluster if ``scheduler`` is given, else local processes.

    Yields None for ``workers <= 1`` without a scheduler: run in this process. ``workers`` is used
    as given: cap it first (:func:`capped_workers`).
    """
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise DataError("--scheduler needs Dask, the dask extra: pip install 'amorsyn[dask]'") from None
        with dask_logs_to_file() as logs:
            try:
                client = Client(scheduler, timeout="5s")
            except (OSError, TimeoutError) as e:
                raise DataError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
            try:
                yield client.get_executor()
            finally:
                try:
                    client.close(timeout=5)
                    logs.restore = client.status == "closed"
                except Exception:  # noqa: BLE001 - a lost scheduler cannot be closed cleanly; nothing is left to save
                    pass
    elif workers > 1:
        import multiprocessing as mp

        # spawn, not fork: forking a process that holds torch's thread pools can deadlock.
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            yield pool
    else:
        yield None


DASK_LOG = "AMORSYN_DASK_LOG"
"""Where the Dask client's own log goes (default: amorsyn-dask.log in the temporary directory)."""
DASK_LOGGERS = ("distributed", "tornado", "asyncio", "bokeh")


class _LogRoute:
    restore = False


@contextmanager
def dask_logs_to_file() -> Iterator[_LogRoute]:
    """Send what distributed, tornado and asyncio log while a Dask client is open to a log file,
    not to stderr: losing the scheduler makes them print dozens of lines of tracebacks before the
    one line that says what happened. The handlers are restored only after a clean close (set
    ``restore``): a client whose scheduler is lost goes on logging from its own thread."""
    import logging
    import tempfile

    path = os.environ.get(DASK_LOG) or os.path.join(tempfile.gettempdir(), "amorsyn-dask.log")
    try:
        handler: logging.Handler = logging.FileHandler(path, delay=True)
    except OSError:
        handler = logging.NullHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    saved = []
    # distributed gives some of its child loggers handlers of their own (distributed.client, ...)
    names = {n for n in logging.Logger.manager.loggerDict if n.split(".")[0] in DASK_LOGGERS} | set(DASK_LOGGERS)
    for name in sorted(names):
        logger = logging.getLogger(name)
        saved.append((logger, logger.handlers[:], logger.propagate))
        logger.handlers[:] = [handler] if name in DASK_LOGGERS else []
        logger.propagate = name not in DASK_LOGGERS
    route = _LogRoute()
    try:
        yield route
    finally:
        if route.restore:
            for logger, handlers, propagate in saved:
                logger.handlers[:] = handlers
                logger.propagate = propagate
            handler.close()


def run_all(
    executor: Executor,
    tasks: Iterable[tuple[Any, tuple[Any, ...]]],
    finish: Callable[[Any, Any], None],
    *,
    scheduler: str | None = None,
    kept: Callable[[], str] = lambda: "finished results are kept",
) -> None:
    """Submit ``fn(*args)`` for each ``(key, (fn, *args))`` and call ``finish(key, result)`` as each
    completes. With a Dask scheduler, a lost scheduler or no live worker for the timeout raises a
    one-line :class:`DataError` (``kept()`` says what was saved)."""
    futures: dict[Future, Any] = {executor.submit(fn, *args): key for key, (fn, *args) in tasks}
    pending = set(futures)
    timeout = float(os.environ.get(NO_WORKERS_TIMEOUT, "300"))
    client = _dask_client(executor) if scheduler else None
    idle_since: float | None = None
    while pending:
        try:
            done, pending = wait(pending, timeout=1.0 if client else None, return_when=FIRST_COMPLETED)
            results = [(futures[f], f.result()) for f in done]
            workers = len(client.nthreads()) if client is not None and pending else 1
        except Exception as e:
            if not scheduler:
                raise
            raise DataError(
                f"lost the Dask scheduler at {scheduler} ({type(e).__name__}); {kept()}; rerun to resume"
            ) from None
        for key, result in results:
            finish(key, result)
        if workers == 0:
            idle_since = idle_since if idle_since is not None else time.monotonic()
            if time.monotonic() - idle_since > timeout:
                raise DataError(
                    f"the Dask scheduler at {scheduler} has had no workers for {timeout:g} s "
                    f"({NO_WORKERS_TIMEOUT}); {kept()}; start workers and rerun to resume"
                )
        else:
            idle_since = None


def _dask_client(executor: Executor) -> Any:
    # distributed's ClientExecutor keeps its client as ``_client``; it has no public accessor
    return getattr(executor, "_client", None)

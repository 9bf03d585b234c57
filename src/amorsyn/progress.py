"""Progress of long jobs: a tqdm bar on a terminal, a plain line every few percent in a log.

tqdm redraws its bar with carriage returns, which a log file keeps as hundreds of frames; it has no
mode that writes whole lines, hence :class:`LineProgress`. ``TQDM_DISABLE`` (any value but empty,
``0`` or ``false``) turns every bar off, as tqdm itself reads it.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any

LOG_STEP = 10
"""Percent of the total between two lines of :class:`LineProgress`."""
MIN_INTERVAL = 2.0
"""Seconds at least between two lines of :class:`LineProgress` (a job shorter than that writes none)."""


def disabled_by_environment() -> bool:
    return os.environ.get("TQDM_DISABLE", "").strip().lower() not in ("", "0", "false")


def progress(
    iterable: Iterable[Any] | None = None,
    *,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    disable: bool = False,
    initial: int = 0,
    **tqdm_options: Any,
) -> Any:
    """A tqdm bar on a terminal (stderr a tty), else a :class:`LineProgress`; off with ``disable``
    or ``TQDM_DISABLE``. Either one is iterated, ``update``\\ d, ``set_postfix``\\ ed and closed."""
    from tqdm.auto import tqdm

    if disable or disabled_by_environment():
        return tqdm(iterable, total=total, disable=True)
    if sys.stderr.isatty():
        options = {"dynamic_ncols": True, **tqdm_options}
        return tqdm(iterable, total=total, desc=desc, unit=unit, initial=initial, **options)
    return LineProgress(iterable, total=total, desc=desc, unit=unit, initial=initial)


class LineProgress:
    """Progress written as whole lines to stderr: one each time another :data:`LOG_STEP` percent
    of the total is done (and at the end), with the rate and any postfix, at most one per
    :data:`MIN_INTERVAL` seconds (a quick job writes none)."""

    def __init__(
        self, iterable: Iterable[Any] | None, *, total: int | None, desc: str, unit: str, initial: int = 0
    ) -> None:
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total, self.desc, self.unit = total, desc, unit
        self.n = self.start = initial
        self.postfix = ""
        self.t0 = self.last = time.perf_counter()
        self.next_percent = LOG_STEP
        self.closed = False

    def __iter__(self) -> Iterator[Any]:
        assert self.iterable is not None
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_postfix(self, ordered_dict: dict[str, Any] | None = None, refresh: bool = True, **kwargs: Any) -> None:
        items = {**(ordered_dict or {}), **kwargs}
        self.postfix = ", ".join(f"{k}={v}" for k, v in items.items())

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        self.desc = desc or ""

    def refresh(self) -> None:
        pass

    def update(self, n: float = 1) -> None:
        self.n += int(n)
        if not self.total:
            return
        percent = 100 * self.n / self.total
        if percent >= self.next_percent and self.n < self.total:
            if time.perf_counter() - self.last >= MIN_INTERVAL:
                self._line()
            while self.next_percent <= percent:
                self.next_percent += LOG_STEP

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if (self.n > self.start or self.total == 0) and time.perf_counter() - self.t0 >= MIN_INTERVAL:
            self._line()

    def _line(self) -> None:
        self.last = time.perf_counter()
        seconds = self.last - self.t0
        done = self.n - self.start
        rate = f", {done / seconds:.3g} {self.unit}/s" if seconds > 0 and done else ""
        of = f"/{self.total}" if self.total is not None else ""
        percent = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        postfix = f", {self.postfix}" if self.postfix else ""
        head = f"{self.desc}: " if self.desc else ""
        print(f"{head}{self.n}{of} {self.unit}{percent} in {seconds:.1f} s{rate}{postfix}", file=sys.stderr, flush=True)

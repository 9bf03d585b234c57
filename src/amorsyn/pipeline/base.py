"""What the halves of :class:`~amorsyn.pipeline.Reproduction` share: its attributes, and (for the
type checker) the methods one half calls of another, declared once for all of them."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..config import Preset
    from ..data.dataset import Dataset
    from ..problem.base import AbstractProblem
    from ..store.rundir import RunDir
    from .jobs import Job
    from .methods import Method, MethodSpec


class ReproductionBase:
    """Attributes every half reads; :class:`~amorsyn.pipeline.Reproduction` sets them."""

    problem_name: str
    preset_name: str
    preset: Preset
    runs: RunDir
    default_reg: float
    reg_weights: tuple[float, ...]
    workers: int
    scheduler: str | None
    progress: bool
    device: str
    split: dict
    log: Callable[[str], None]

    if TYPE_CHECKING:  # defined by Reproduction or by one of its halves

        def problem(self, reg_weight: float | None = None, **extra: Any) -> AbstractProblem: ...
        def encoder_problem(self, reg_weight: float) -> AbstractProblem: ...
        def method_table(self) -> dict[str, Method]: ...
        def splits(self, seed: int | None = None) -> tuple[Dataset, Dataset, Dataset]: ...
        def surrogate(self, seed: int) -> Any: ...
        def wanted_weights(self, reg_filter: Sequence[float] | None) -> list[float]: ...
        def part_keys(
            self, seeds: Sequence[int], reg_filter: Sequence[float] | None = None
        ) -> list[tuple[int, float, str]]: ...
        def run_jobs(self, jobs: Sequence[Job]) -> None: ...
        def build(
            self,
            seed: int,
            reg: float,
            method: Method,
            surrogate: Any,
            *,
            problem: AbstractProblem | None = None,
            optimize: dict[str, Any] | None = None,
        ) -> MethodSpec: ...

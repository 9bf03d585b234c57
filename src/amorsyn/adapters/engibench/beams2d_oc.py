"""Beams2D's optimizer, continued from raw densities: EngiBench's own update, with the start it lacks.

EngiBench's ``optimize`` keeps two fields, the raw densities ``x`` its optimality-criteria update
moves and the filtered ones ``xPhys = H x / Hs`` it simulates and returns. Warm-started from a
design, it takes that design as both, so its second iterate is the design filtered once more: a
network's sharp beam is blurred by a step before the update can use it. A network that outputs
``x`` itself (:mod:`.beams2d_amortized`) hands the optimizer both fields as they are, and these
iterations are then the optimizer's: EngiBench's filter matrix, sensitivity filter, clipping and
bisection (``inner_opt``), its move limit of 0.2 and its stopping rule (the largest change below
0.025). From its own start (``x = xPhys = volfrac``) the tests check that this loop returns
EngiBench's designs.

One simulation per iteration, as EngiBench's: the design after K iterations has cost K solves.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache
from typing import Any

import numpy as np

from .beams2d_solver import solver


@lru_cache(maxsize=8)
def filter_matrix(nelx: int, nely: int, rmin: float) -> tuple[Any, np.ndarray]:
    """EngiBench's density filter ``(H, Hs)`` for a grid and radius (its own assembly)."""
    from engibench.problems.beams2d.backend import h_mat

    h: Any = h_mat(nelx, nely, rmin)  # a csc_matrix, though typed as the sparse-array base
    return h, np.asarray(h.sum(1)).reshape(-1)


def filtered(x: np.ndarray, nelx: int, nely: int, rmin: float) -> np.ndarray:
    """EngiBench's filtered densities ``H x / Hs`` of flat raw densities ``x``."""
    h, hs = filter_matrix(nelx, nely, float(rmin))
    return np.asarray(h @ x).reshape(-1) / hs


def updates(
    x: np.ndarray,
    x_phys: np.ndarray,
    condition: dict[str, float],
    *,
    nelx: int = 100,
    nely: int = 50,
    penal: float = 3.0,
) -> Iterator[tuple[np.ndarray, np.ndarray, float, float]]:
    """Optimality-criteria steps from flat raw densities ``x`` and their filtered ``x_phys``, one
    per ``next``: (raw, filtered densities after the update, the compliance the step simulated (of
    the densities before it), the update's largest change). ``condition``: volfrac, rmin, forcedist."""
    from engibench.problems.beams2d.backend import State, inner_opt

    volfrac, rmin, forcedist = (float(condition[k]) for k in ("volfrac", "rmin", "forcedist"))
    h, hs = filter_matrix(nelx, nely, rmin)
    state = State(H=h, Hs=np.asarray(h.sum(1)))  # what inner_opt reads of a state
    cfg = {"nelx": nelx, "nely": nely, "volfrac": volfrac, "overhang_constraint": False}
    fem = solver(nelx, nely, penal)
    dv = np.asarray(h @ (np.ones(nelx * nely) / hs)).reshape(-1)
    x, x_phys = np.asarray(x, dtype=np.float64), np.asarray(x_phys, dtype=np.float64)
    while True:
        c, dc = fem.compliance_and_gradient(x_phys, forcedist)
        dc = np.asarray(h @ (dc / hs)).reshape(-1)
        x_new, phys, _ = inner_opt(x, state, np.clip(dc, None, 0.0), dv, cfg)
        change = float(np.abs(x_new - x).max())
        x, x_phys = x_new, np.asarray(phys).reshape(-1)
        yield x, x_phys, c, change


MIN_CHANGE = 0.025
"""EngiBench's stopping rule: the optimizer ends once an update changes no density by more."""


def iterate(
    x: np.ndarray, x_phys: np.ndarray, condition: dict[str, float], iterations: int, *, stop: bool = True, **grid: Any
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """At most ``iterations`` steps of :func:`updates`: (raw, filtered densities after the last
    update, the compliance each step simulated). ``stop``: end early where EngiBench's loop would."""
    if iterations < 1:
        raise ValueError(f"need at least one iteration, got {iterations}")
    compliances: list[float] = []
    for raw, phys, c, change in updates(x, x_phys, condition, **grid):  # noqa: B007 (read after the loop)
        compliances.append(c)
        if len(compliances) >= iterations or (stop and change <= MIN_CHANGE):
            break
    return raw, phys, compliances

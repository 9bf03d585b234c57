"""Cross-check the two extruder-path simulators: the Bullet fiber chain against the leash.

``cross_check`` lays the same paths with both simulators and compares the fibers. The metric
is the paper's Chamfer distance (Eq. 8): the mean of the two directional mean
nearest-neighbour distances, with plain Euclidean distances. ``fit_leash_to_bullet``
grid-searches the leash's free length and bending length to minimize that distance to the
Bullet fibers, the way the leash presets were first sized against a pybullet chain.

The leash runs in milliseconds, so fitting costs little once the Bullet fibers exist. Pass
them in through ``bullet_fibers`` to avoid re-simulating.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from amorsyn.applications.printing.calibrate import zoom_search
from amorsyn.problems.extruder_path.bullet import (
    BulletParams,
    BulletSimulationError,
    lay_fiber_bullet,
)
from amorsyn.problems.extruder_path.geometry import chamfer_distance as chamfer
from amorsyn.problems.extruder_path.leash import LaidFiber, LeashParams, lay_fibers

from ...progress import progress as progress_bar

__all__ = ["chamfer", "cross_check", "fit_leash_to_bullet", "lay_bullet_fibers"]

_FREE_LENGTHS = tuple(round(0.02 * i, 10) for i in range(1, 16))  # 0.02 ... 0.30
_BENDING_RATIOS = (0.0, 1 / 12, 1 / 6, 1 / 4, 1 / 3)  # lambda_b / l, the leash allows <= 1/3
_ZOOM_ROUNDS = 2
_DENSE_STEP = 0.0025  # resampling of the path for the raw-deformation figures


def _as_path_list(paths: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    out = [np.asarray(p, dtype=float) for p in paths]
    for p in out:
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
            raise ValueError(f"each path must have shape (n >= 2, 2), got {p.shape}")
    return out


def lay_bullet_fibers(
    paths: np.ndarray | Sequence[np.ndarray], params: BulletParams, progress: bool = False
) -> list[LaidFiber | None]:
    """Bullet-laid fiber of each path; None where the run failed.

    Args:
        paths: `(b, n, 2)` or a sequence of `(n_i, 2)` extruder paths.
        params: Bullet parameters.
        progress: a progress bar over the paths (a Bullet print takes seconds to minutes).
    """

    fibers: list[LaidFiber | None] = []
    for path in progress_bar(_as_path_list(paths), desc="Bullet paths", unit="path", disable=not progress):
        try:
            fibers.append(lay_fiber_bullet(path, params))
        except BulletSimulationError:
            fibers.append(None)
    return fibers


def _printed_part(path: np.ndarray, laid: LaidFiber) -> np.ndarray:
    """The part of the commanded path the nozzle travelled until the last bond, resampled
    every ``_DENSE_STEP`` so that sparse polylines (a square's 5 corners) compare fairly."""
    arclength = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    end = float(laid.extruder_arclength[-1])
    s = np.union1d(np.arange(0.0, end, _DENSE_STEP), np.append(arclength[arclength < end], end))
    return np.stack([np.interp(s, arclength, path[:, 0]), np.interp(s, arclength, path[:, 1])], 1)


def _leash_fibers(path: np.ndarray, settings: list[LeashParams]) -> list[LaidFiber]:
    """The leash fibers of one path under many settings, as one batch."""
    return lay_fibers(np.repeat(path[None], len(settings), axis=0), settings)


def cross_check(
    paths: np.ndarray | Sequence[np.ndarray],
    bullet_params: BulletParams,
    leash_params: LeashParams,
    *,
    bullet_fibers: Sequence[LaidFiber | None] | None = None,
) -> dict:
    """Compare the Bullet and leash fibers laid along the same paths.

    Args:
        paths: `(b, n, 2)` or a sequence of `(n_i, 2)` extruder paths.
        bullet_params: Bullet parameters.
        leash_params: leash parameters.
        bullet_fibers: Bullet fibers already laid for these paths (None entries = failed);
            simulated here if omitted.

    Returns:
        A dict with, per path, arrays `(b,)`:

        - ``chamfer``: Chamfer(Bullet fiber, leash fiber);
        - ``bullet_deformation`` / ``leash_deformation``: each simulator's Chamfer between
          its fiber and the printed part of the path;

        and the summaries ``mean_chamfer``, ``mean_bullet_deformation``,
        ``mean_leash_deformation`` (over successful Bullet runs) and ``failed`` (failed
        Bullet runs). Failed paths are NaN in the arrays.
    """
    paths = _as_path_list(paths)
    if bullet_fibers is None:
        bullet_fibers = lay_bullet_fibers(paths, bullet_params)
    if len(bullet_fibers) != len(paths):
        raise ValueError(f"got {len(bullet_fibers)} Bullet fibers for {len(paths)} paths")
    between = np.full(len(paths), np.nan)
    bullet_raw = np.full(len(paths), np.nan)
    leash_raw = np.full(len(paths), np.nan)
    for i, (path, bullet) in enumerate(zip(paths, bullet_fibers, strict=True)):
        (leash,) = _leash_fibers(path, [leash_params])
        leash_raw[i] = chamfer(leash.fiber, _printed_part(path, leash))
        if bullet is None:
            continue
        between[i] = chamfer(bullet.fiber, leash.fiber)
        bullet_raw[i] = chamfer(bullet.fiber, _printed_part(path, bullet))
    ok = np.isfinite(between)

    def mean(values: np.ndarray) -> float:
        return float(values[ok].mean()) if ok.any() else float("nan")

    return {
        "chamfer": between,
        "bullet_deformation": bullet_raw,
        "leash_deformation": leash_raw,
        "mean_chamfer": mean(between),
        "mean_bullet_deformation": mean(bullet_raw),
        "mean_leash_deformation": mean(leash_raw),
        "failed": int((~ok).sum()),
    }


def fit_leash_to_bullet(
    paths: np.ndarray | Sequence[np.ndarray],
    bullet_params: BulletParams,
    *,
    bullet_fibers: Sequence[LaidFiber | None] | None = None,
    free_lengths: Sequence[float] = _FREE_LENGTHS,
    bending_ratios: Sequence[float] = _BENDING_RATIOS,
    element_length: float | None = None,
) -> LeashParams:
    """The leash parameters whose fibers are closest (mean Chamfer) to the Bullet fibers.

    A grid over free length l and bending ratio lambda_b / l, then two zoom rounds. Each
    round is a 7 x 7 grid spanning one spacing of the previous grid around the best setting.

    Args:
        paths: `(b, n, 2)` or a sequence of `(n_i, 2)` extruder paths.
        bullet_params: Bullet parameters (their ``fiber_limit`` is also the leash's).
        bullet_fibers: Bullet fibers already laid for these paths; simulated if omitted.
        free_lengths: grid of l, all > 0.
        bending_ratios: grid of lambda_b / l, in [0, 1/3].
        element_length: the leash's d; the Bullet link length if None.

    Returns:
        The best-fitting ``LeashParams``.

    Raises:
        ValueError: if every Bullet run failed or a grid value is invalid.
    """
    paths = _as_path_list(paths)
    if bullet_fibers is None:
        bullet_fibers = lay_bullet_fibers(paths, bullet_params)
    pairs = [(p, f) for p, f in zip(paths, bullet_fibers, strict=True) if f is not None]
    if not pairs:
        raise ValueError("every Bullet run failed; nothing to fit")
    d = bullet_params.link_length if element_length is None else element_length

    def params(free: float, ratio: float) -> LeashParams:
        return LeashParams(free, min(ratio, 1 / 3) * free, d, bullet_params.fiber_limit)

    def objective(settings: list[tuple[float, float]]) -> np.ndarray:
        """Mean Chamfer to the Bullet fibers of each (l, ratio), `(s,)`."""
        leash_settings = [params(*s) for s in settings]
        total = np.zeros(len(settings))
        for path, bullet in pairs:
            for j, leash in enumerate(_leash_fibers(path, leash_settings)):
                total[j] += chamfer(bullet.fiber, leash.fiber)
        return total / len(pairs)

    axes = [np.array(sorted(free_lengths), dtype=float), np.array(sorted(bending_ratios))]
    if axes[0][0] <= 0 or axes[1][0] < 0 or axes[1][-1] > 1 / 3 + 1e-9:
        raise ValueError("free_lengths must be > 0 and bending_ratios in [0, 1/3]")
    best, _, _ = zoom_search(objective, (axes[0], axes[1]), _ZOOM_ROUNDS)
    return params(*best)

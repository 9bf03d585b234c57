"""Random extruder paths: Gaussian-process loops kept simple by elliptical slice sampling.

Recipe of the authors' generator (paper appendix "Data generation", and the authors' released generator):

* ``n_points`` angles t_j = 2 pi j / n_points on the circle; the x and y coordinates of a loop are
  independent zero-mean, unit-variance Gaussian processes over them, with the periodic kernel
  K(t, t') = exp(-2 sin^2((t - t') / 2) / l^2) + 1e-6 [t = t'], l = 0.1.
* Start at the unit circle and run ``iterations`` elliptical slice sampling updates (Murray, Adams
  and MacKay 2010) with log-likelihood 0 for a simple closed polyline and -inf otherwise, i.e.
  sample the prior restricted to non-self-intersecting loops.
* Warp each coordinate into (0, 1.5): z = 0.75 (1 + erf(y / sqrt 2)) = 1.5 Phi(y).
* Turn the loop into an extruder path: repeat vertex 0 at the end (``n_points + 1`` vertices,
  first = last) and translate it so that it starts at the origin, as the simulator requires. The
  path is not cut: the simulator itself stops after laying 4.35 units of fiber, which happens
  about halfway round a loop.

Kernel convention. The paper prints exp(-sin^2((t - t') / 2) / (2 l^2)); the released code uses
exp(-2 sin^2((t - t') / 2) / l^2), four times the exponent (the paper's formula with l = 0.05).
We use the **code's** kernel: it generated the authors' dataset, so the loop lengths, vertex
spacings and curvatures for which the simulator calibration, the 4.35 fiber cap and the 0.03 window
step were chosen come from it.

Deliberate differences from the released code:

* The authors' intersection test skipped the closing segment and tested a spurious segment to the
  latent origin (in the authors' code); we test the true closed polygon.
* The constraint is checked on the latent loop (as the authors do) *and* on the warped loop, so
  the returned paths are simple in the coordinates that are printed. A coordinate-wise warp is a
  homeomorphism, so this only removes near-contacts that the warp's bending of straight segments
  would close; the second check runs only for proposals that pass the first.
* Each update evaluates at most ``_MAX_PROPOSALS`` proposals; if all are rejected the state stays
  put. This is still a valid (reversible) step, since the reverse of a move retraces the same
  proposals, and it essentially never happens: 63 shrinks leave a bracket ~1e-10 of its width.
* Everything is seeded from one ``np.random.Generator``; the authors reseeded from OS entropy.

Prior draws use the circulant structure of the kernel matrix: its eigenvalues are the FFT of its
first row, so a draw is ``irfft(sqrt(eigenvalues) * rfft(white noise))``, O(n log n).

The slice-sampling loop is compiled with numba and cached on disk (``__pycache__``). numba's cache
does not notice edits to other modules, so after changing ``intersect.py`` delete the cached
``sampling.*.nbi``/``.nbc`` files (a fresh checkout has none).
"""

from __future__ import annotations

import functools
import math
from typing import Literal, overload

import numpy as np

try:
    import numba
except ModuleNotFoundError:  # an optional engine: the extruder extra
    raise ModuleNotFoundError("extruder-path needs numba: pip install 'amorsyn[extruder]'") from None

from .intersect import loop_is_simple_strict

DEFAULT_N_POINTS = 1000
DEFAULT_ITERATIONS = 1000
DEFAULT_LENGTHSCALE = 0.1
JITTER = 1e-6  # added to the kernel diagonal, as in the authors' code
WARP_SCALE = 1.5  # warped coordinates lie in (0, WARP_SCALE)

_MAX_PROPOSALS = 64  # proposals per slice-sampling update before giving up the move
_CHUNK = 100  # updates whose random numbers are drawn together (fixed: it orders the stream)

__all__ = [
    "kernel_row",
    "sample_prior",
    "sample_latent_curve",
    "warp",
    "sample_closed_curve",
    "to_extruder_path",
    "sample_paths",
]


def kernel_row(n_points: int = DEFAULT_N_POINTS, lengthscale: float = DEFAULT_LENGTHSCALE) -> np.ndarray:
    """First row of the periodic kernel matrix on ``n_points`` equispaced angles (no jitter).

    Returns:
        ``(n_points,)`` array: K(t_0, t_j) = exp(-2 sin^2(t_j / 2) / lengthscale^2).
    """
    angles = 2.0 * np.pi * np.arange(n_points) / n_points
    return np.exp(-2.0 * np.sin(angles / 2.0) ** 2 / lengthscale**2)


@functools.lru_cache(maxsize=8)
def _spectral_sqrt(n_points: int, lengthscale: float) -> np.ndarray:
    """Square roots of the (jittered) kernel matrix's eigenvalues in rfft order, ``(n//2+1,)``."""
    eigenvalues = np.fft.rfft(kernel_row(n_points, lengthscale)).real
    # The exact eigenvalues are >= 0; round-off can make the smallest slightly negative.
    root = np.sqrt(np.clip(eigenvalues, 0.0, None) + JITTER)
    root.setflags(write=False)
    return root


def _prior_from_noise(white: np.ndarray, lengthscale: float) -> np.ndarray:
    """Map white noise ``(..., n)`` to GP draws ``(..., n)`` with the symmetric square root of K."""
    n_points = white.shape[-1]
    root = _spectral_sqrt(n_points, float(lengthscale))
    return np.fft.irfft(root * np.fft.rfft(white, axis=-1), n=n_points, axis=-1)


def sample_prior(
    n_draws: int,
    rng: np.random.Generator,
    *,
    n_points: int = DEFAULT_N_POINTS,
    lengthscale: float = DEFAULT_LENGTHSCALE,
) -> np.ndarray:
    """Unconstrained draws of the latent loop (x and y independent GPs).

    Returns:
        ``(n_draws, n_points, 2)`` latent coordinates.
    """
    white = rng.standard_normal((n_draws, 2, n_points))
    return np.swapaxes(_prior_from_noise(white, lengthscale), 1, 2)


@numba.njit(cache=True)
def _warp_inplace(values, out):
    for i in range(values.shape[0]):
        out[i] = 0.5 * WARP_SCALE * (1.0 + math.erf(values[i] / math.sqrt(2.0)))


@numba.njit(cache=True)
def _loop_is_acceptable(x, y, warped_x, warped_y):
    """Likelihood indicator: the latent and the warped closed polylines are both simple.

    All arrays are ``(n + 1,)``, the last entry repeating the first (the closing vertex).
    """
    if not loop_is_simple_strict(x, y):
        return False
    _warp_inplace(x, warped_x)
    _warp_inplace(y, warped_y)
    return loop_is_simple_strict(warped_x, warped_y)


@numba.njit(cache=True)
def _slice_sampling_updates(x, y, nu, uniforms):
    """Elliptical slice sampling updates with an indicator likelihood, in place on ``x, y``.

    With log-likelihood 0 on the current (simple) state and -inf elsewhere, the slice threshold
    log(u) + 0 is passed by every simple proposal, so the slice height need not be drawn.

    Args:
        x, y: current latent loop ``(n,)`` each, simple; overwritten with the final state.
        nu: prior draws ``(updates, 2, n)`` (x then y), one auxiliary point per update.
        uniforms: ``(updates, proposals)`` uniform(0, 1) numbers; column 0 sets the initial angle,
            the others shrink the bracket.

    Returns:
        ``(evaluations, stuck)``: likelihood evaluations made, and updates that exhausted their
        proposals and kept the state.
    """
    n = x.shape[0]
    candidate_x = np.empty(n + 1)  # + the closing vertex
    candidate_y = np.empty(n + 1)
    warped_x = np.empty(n + 1)
    warped_y = np.empty(n + 1)
    evaluations = 0
    stuck = 0
    for t in range(nu.shape[0]):
        angle = 2.0 * math.pi * uniforms[t, 0]
        low = angle - 2.0 * math.pi
        high = angle
        accepted = False
        for k in range(1, uniforms.shape[1] + 1):
            c = math.cos(angle)
            s = math.sin(angle)
            for i in range(n):
                candidate_x[i] = c * x[i] + s * nu[t, 0, i]
                candidate_y[i] = c * y[i] + s * nu[t, 1, i]
            candidate_x[n] = candidate_x[0]
            candidate_y[n] = candidate_y[0]
            evaluations += 1
            if _loop_is_acceptable(candidate_x, candidate_y, warped_x, warped_y):
                x[:] = candidate_x[:n]
                y[:] = candidate_y[:n]
                accepted = True
                break
            if k == uniforms.shape[1]:
                break
            if angle < 0.0:
                low = angle
            else:
                high = angle
            angle = low + (high - low) * uniforms[t, k]
        if not accepted:
            stuck += 1
    return evaluations, stuck


@overload
def sample_latent_curve(
    rng: np.random.Generator,
    *,
    n_points: int = ...,
    iterations: int = ...,
    lengthscale: float = ...,
    return_stats: Literal[False] = False,
) -> np.ndarray: ...
@overload
def sample_latent_curve(
    rng: np.random.Generator,
    *,
    n_points: int = ...,
    iterations: int = ...,
    lengthscale: float = ...,
    return_stats: Literal[True],
) -> tuple[np.ndarray, dict[str, int]]: ...
def sample_latent_curve(
    rng: np.random.Generator,
    *,
    n_points: int = DEFAULT_N_POINTS,
    iterations: int = DEFAULT_ITERATIONS,
    lengthscale: float = DEFAULT_LENGTHSCALE,
    return_stats: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, int]]:
    """One latent loop: the GP prior restricted to simple loops, by elliptical slice sampling.

    Args:
        rng: source of all randomness.
        n_points: vertices of the loop (GP input points on the circle).
        iterations: slice-sampling updates, starting from the unit circle.
        lengthscale: kernel lengthscale l (code convention, see the module docstring).
        return_stats: also return ``{"evaluations": ..., "stuck": ...}``.

    Returns:
        ``(n_points, 2)`` latent vertices of a simple closed polyline (closing vertex not repeated),
        optionally with the statistics dict.
    """
    if n_points < 3:
        raise ValueError(f"n_points must be at least 3, got {n_points}")
    if iterations < 0:
        raise ValueError(f"iterations must be non-negative, got {iterations}")
    angles = 2.0 * np.pi * np.arange(n_points) / n_points
    x = np.cos(angles)
    y = np.sin(angles)
    evaluations = stuck = 0
    for first in range(0, iterations, _CHUNK):
        updates = min(_CHUNK, iterations - first)
        nu = _prior_from_noise(rng.standard_normal((updates, 2, n_points)), lengthscale)
        uniforms = rng.random((updates, _MAX_PROPOSALS))
        done, failed = _slice_sampling_updates(x, y, nu, uniforms)
        evaluations += done
        stuck += failed
    curve = np.stack([x, y], axis=1)
    if return_stats:
        return curve, {"evaluations": evaluations, "stuck": stuck}
    return curve


def warp(latent: np.ndarray) -> np.ndarray:
    """Map latent coordinates into (0, 1.5) elementwise: 1.5 * Phi(y), Phi the normal CDF.

    Uses the same compiled formula as the sampler's likelihood, so :func:`sample_closed_curve`
    returns bit for bit the warped polygon that was checked (the translation in
    :func:`to_extruder_path` then rounds at the 1e-16 level).
    """
    latent = np.asarray(latent, dtype=np.float64)
    flat = np.ascontiguousarray(latent).ravel()
    out = np.empty_like(flat)
    _warp_inplace(flat, out)
    return out.reshape(latent.shape)


def sample_closed_curve(
    rng: np.random.Generator,
    *,
    n_points: int = DEFAULT_N_POINTS,
    iterations: int = DEFAULT_ITERATIONS,
    lengthscale: float = DEFAULT_LENGTHSCALE,
) -> np.ndarray:
    """One random simple loop in (0, 1.5)^2: :func:`sample_latent_curve` then :func:`warp`.

    Returns:
        ``(n_points, 2)`` vertices; the loop closes from the last vertex back to the first.
    """
    latent = sample_latent_curve(rng, n_points=n_points, iterations=iterations, lengthscale=lengthscale)
    return warp(latent)


def to_extruder_path(curve: np.ndarray) -> np.ndarray:
    """Close a loop and translate it to start at the origin, as the simulator requires.

    Args:
        curve: ``(n, 2)`` loop vertices without a repeated closing vertex.

    Returns:
        ``(n + 1, 2)`` path with ``path[0] = path[-1] = (0, 0)``.
    """
    closed = np.concatenate([curve, curve[:1]], axis=0)
    return closed - closed[0]


def sample_paths(
    n: int,
    rng: np.random.Generator,
    *,
    n_points: int = DEFAULT_N_POINTS,
    iterations: int = DEFAULT_ITERATIONS,
    lengthscale: float = DEFAULT_LENGTHSCALE,
) -> np.ndarray:
    """Random extruder paths (designs) as the authors generate them.

    Paths are drawn one after the other from ``rng``, so the first k paths of a call with n > k
    equal a call with n = k on an identically seeded generator. For parallel generation give each
    worker its own generator (e.g. ``rng.spawn``).

    Args:
        n: number of paths.
        rng: source of all randomness.
        n_points: vertices of each loop before closing.
        iterations: slice-sampling updates per path (the authors used 1,000).
        lengthscale: kernel lengthscale (code convention).

    Returns:
        ``(n, n_points + 1, 2)`` float64 paths: closed simple loops starting and ending at the
        origin, each coordinate within (-1.5, 1.5) (the warped loop lies in (0, 1.5)^2).
    """
    paths = np.empty((n, n_points + 1, 2))
    for k in range(n):
        curve = sample_closed_curve(rng, n_points=n_points, iterations=iterations, lengthscale=lengthscale)
        paths[k] = to_extruder_path(curve)
    return paths

"""Differentiable polyline geometry of the extruder-path problem (torch, batched).

A path is a polyline of points ``(n, 2)``; a batch is ``(b, n, 2)``. f(s) is the point reached
after walking arc length s from the first point (paper appendix "Mapping from a path to another"),
with f(s) = f(0) for s < 0 and f(s) = f(S) for s > S, S the path length.

Everything here is differentiable in the point coordinates and safe on repeated points: segment
lengths use a norm whose gradient at a zero vector is 0 (a subgradient of |v|), and interpolation
on a zero-length segment returns its start point, so no NaN reaches a gradient.

Contents: arc lengths and resampling; the sliding windows fed to the path-to-path MLPs; the
Chamfer distance of the evaluation (Eq. 8); the smoothing regularizer of the encoder and
direct-learning (Eq. 7, at the authors' scale); and the arc-length distance d_do and regularizer
R_do of direct-optimization (appendix "Methods").
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import KDTree
from torch import Tensor

WINDOW_HALF_LENGTH = 30  # m: a window holds 2m + 1 = 61 points
WINDOW_STEP = 0.03  # s0: arc length between window points, also the resampling step of goals
SMOOTH_EPS = 0.01  # the authors' clamp in the smoothing regularizer (in units of s0)
_SPACING_TOLERANCE = 1e-5  # the authors' resampler emits a point up to 1e-5 past the end

__all__ = [
    "WINDOW_HALF_LENGTH",
    "WINDOW_STEP",
    "segment_lengths",
    "arc_lengths",
    "resample_by_arc_length",
    "resample_at_spacing",
    "sliding_windows",
    "directional_chamfer",
    "chamfer_distance",
    "batched_chamfer_distance",
    "smoothness",
    "direct_optimization_regularizer",
    "arc_length_distance",
]


def _safe_norm(vectors: Tensor) -> Tensor:
    """Euclidean norm over the last axis, exact, with zero gradient at the zero vector."""
    squared = (vectors * vectors).sum(-1)
    positive = squared > 0
    root = torch.sqrt(torch.where(positive, squared, torch.ones_like(squared)))
    return torch.where(positive, root, torch.zeros_like(squared))


def _check_paths(paths: Tensor, name: str = "paths") -> None:
    if paths.dim() != 3 or paths.shape[-1] != 2 or paths.shape[1] < 1:
        raise ValueError(f"{name} must have shape (b, n, 2) with n >= 1, got {tuple(paths.shape)}")


def segment_lengths(paths: Tensor) -> Tensor:
    """Lengths of the segments of each path.

    Args:
        paths: ``(b, n, 2)``.

    Returns:
        ``(b, n - 1)``: |P_{i+1} - P_i|.
    """
    _check_paths(paths)
    return _safe_norm(paths[:, 1:] - paths[:, :-1])


def arc_lengths(paths: Tensor) -> Tensor:
    """Cumulative arc length at every point.

    Args:
        paths: ``(b, n, 2)``.

    Returns:
        ``(b, n)``: s_0 = 0, s_i = s_{i-1} + |P_i - P_{i-1}|; ``[:, -1]`` is the path length S.
    """
    lengths = segment_lengths(paths)
    return torch.cat([lengths.new_zeros(lengths.shape[0], 1), lengths.cumsum(1)], dim=1)


def _interpolate(paths: Tensor, cumulative: Tensor, lengths: Tensor, s: Tensor) -> Tensor:
    """f(s) for every query of every path, ``(b, k, 2)``; see :func:`resample_by_arc_length`."""
    n = paths.shape[1]
    s = torch.minimum(s.clamp(min=0), cumulative[:, -1:])
    # Last vertex whose arc length is <= s: on a run of repeated points this is the last copy,
    # so the chosen segment has positive length unless s sits at the very end.
    index = torch.searchsorted(cumulative.detach().contiguous(), s.detach().contiguous(), right=True)
    index = (index - 1).clamp(0, n - 1)
    # Segment lengths padded with 0 after the last vertex: queries at S return P_{n-1} exactly.
    padded = torch.cat([lengths, lengths.new_zeros(lengths.shape[0], 1)], dim=1)
    start_s = cumulative.gather(1, index)
    length = padded.gather(1, index)
    positive = length > 0
    fraction = torch.where(positive, (s - start_s) / torch.where(positive, length, torch.ones_like(length)), 0.0)
    start = paths.gather(1, index.unsqueeze(-1).expand(-1, -1, 2))
    end = paths.gather(1, (index + 1).clamp(max=n - 1).unsqueeze(-1).expand(-1, -1, 2))
    return start + fraction.unsqueeze(-1) * (end - start)


def resample_by_arc_length(paths: Tensor, s: Tensor) -> Tensor:
    """Points at given arc lengths along each path, by linear interpolation.

    Args:
        paths: ``(b, n, 2)``.
        s: arc lengths ``(b, k)``, or ``(k,)`` shared by all paths; values outside [0, S] are
            clamped (f(s) = P_0 before the start, P_{n-1} past the end).

    Returns:
        ``(b, k, 2)``: f(s). Differentiable in ``paths`` and ``s`` (piecewise linear in s).
    """
    _check_paths(paths)
    s = torch.as_tensor(s, dtype=paths.dtype, device=paths.device)
    if s.dim() == 1:
        s = s.expand(paths.shape[0], -1)
    if s.dim() != 2 or s.shape[0] != paths.shape[0]:
        raise ValueError(f"s must have shape (b, k) or (k,), got {tuple(s.shape)}")
    lengths = segment_lengths(paths)
    cumulative = torch.cat([lengths.new_zeros(lengths.shape[0], 1), lengths.cumsum(1)], dim=1)
    return _interpolate(paths, cumulative, lengths, s)


def resample_at_spacing(path: Tensor, step: float = WINDOW_STEP) -> Tensor:
    """Resample one path at uniform arc-length spacing, as the authors' ``resample(P, step)``.

    Points are emitted at arc lengths 0, step, 2 step, ... up to S (plus the authors' 1e-5
    tolerance), so the final vertex is usually not included. This makes the goals of the encoder
    dataset and of the evaluation (about 146 points for a 4.35-long fiber).

    Args:
        path: ``(n, 2)``.
        step: arc length between consecutive output points.

    Returns:
        ``(floor((S + 1e-5) / step) + 1, 2)`` points.
    """
    if path.dim() != 2 or path.shape[-1] != 2:
        raise ValueError(f"path must have shape (n, 2), got {tuple(path.shape)}")
    if not step > 0:
        raise ValueError(f"step must be positive, got {step}")
    total = float(arc_lengths(path.detach()[None])[0, -1])
    count = int(np.floor((total + _SPACING_TOLERANCE) / step)) + 1
    s = torch.arange(count, dtype=path.dtype, device=path.device) * step
    return resample_by_arc_length(path[None], s)[0]


def sliding_windows(paths: Tensor, m: int = WINDOW_HALF_LENGTH, step: float = WINDOW_STEP) -> Tensor:
    """The 2m + 1 point window around every point of every path, as offsets from that point.

    Window i holds f(clip(s_i + k step, 0, S)) - P_i for k = -m..m (the paper's equations for f_i):
    walk the path forward and backward from vertex i, repeating the end point once the walk
    leaves the path. This is the authors' window on a raw polyline (arc-length queries) and inside
    the autoencoder and direct-optimization (per-vertex forward and backward ``resample``). Their
    encoder dataset instead takes index windows clamped to [0, n - 1] on the goal resampled at s0;
    those agree with these wherever consecutive points are exactly ``step`` apart (chords of s0),
    and otherwise differ by O(|k| step^3 curvature^2) because chords are shorter than arcs. The
    centre (k = 0) is exactly zero, with zero gradient. Built for all points at once (one
    ``searchsorted``), no per-point loop.

    Args:
        paths: ``(b, n, 2)``.
        m: half window length.
        step: arc-length step s0 between window points.

    Returns:
        ``(b, n, 2m + 1, 2)``; ``.reshape(b, n, 4m + 2)`` is the MLP input, point-major
        (x_-m, y_-m, x_-m+1, ...).
    """
    _check_paths(paths)
    b, n, _ = paths.shape
    lengths = segment_lengths(paths)
    cumulative = torch.cat([lengths.new_zeros(b, 1), lengths.cumsum(1)], dim=1)
    k = torch.cat([torch.arange(-m, 0), torch.arange(1, m + 1)]).to(paths)
    queries = (cumulative.unsqueeze(-1) + k * step).reshape(b, n * 2 * m)
    points = _interpolate(paths, cumulative, lengths, queries).reshape(b, n, 2 * m, 2)
    offsets = points - paths.unsqueeze(2)
    # The centre is P_i itself; building it by interpolation would, on a repeated point, pick up
    # the gradient of the copy.
    centre = paths.new_zeros(b, n, 1, 2)
    return torch.cat([offsets[:, :, :m], centre, offsets[:, :, m:]], dim=2)


def directional_chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Mean over the points of ``a`` of the Euclidean distance to the nearest point of ``b``.

    Args:
        a: ``(n, 2)`` points.
        b: ``(k, 2)`` points.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or len(a) == 0 or len(b) == 0:
        raise ValueError(f"need non-empty (n, d) point sets, got {a.shape} and {b.shape}")
    distances, _ = KDTree(b).query(a)
    return float(distances.mean())


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Chamfer distance of Eq. (8): the *average* of the two directional means.

    d_CD(a, b) = 1/2 (mean_{p in a} min_{q in b} |p - q| + mean_{q in b} min_{p in a} |p - q|),
    with plain (not squared) Euclidean distances; ``a`` and ``b`` may differ in size. Both the
    paper and the authors' code halve the sum of the two means; the results file also lists the
    two halves (:func:`directional_chamfer`).

    Args:
        a: ``(n, 2)`` points, e.g. the simulated fiber.
        b: ``(k, 2)`` points, e.g. the target fiber.

    Returns:
        The distance, symmetric in ``a`` and ``b``.
    """
    return 0.5 * (directional_chamfer(a, b) + directional_chamfer(b, a))


def batched_chamfer_distance(
    a: Tensor, b: Tensor, a_mask: Tensor | None = None, b_mask: Tensor | None = None
) -> Tensor:
    """Chamfer distance of Eq. (8) for a batch of point-set pairs, differentiable.

    Args:
        a: ``(B, n, 2)``.
        b: ``(B, k, 2)``.
        a_mask, b_mask: optional ``(B, n)`` / ``(B, k)`` bool, True for real points (to pad ragged
            sets); every set needs at least one real point.

    Returns:
        ``(B,)`` distances.
    """
    _check_paths(a, "a")
    _check_paths(b, "b")
    distances = _safe_norm(a.unsqueeze(2) - b.unsqueeze(1))  # (B, n, k)
    if a_mask is None:
        a_mask = torch.ones(a.shape[:2], dtype=torch.bool, device=a.device)
    if b_mask is None:
        b_mask = torch.ones(b.shape[:2], dtype=torch.bool, device=b.device)
    pair_mask = a_mask.unsqueeze(2) & b_mask.unsqueeze(1)
    far = torch.where(pair_mask, distances, torch.full_like(distances, torch.inf))
    nearest_in_b = far.min(2).values.masked_fill(~a_mask, 0.0)  # (B, n)
    nearest_in_a = far.min(1).values.masked_fill(~b_mask, 0.0)  # (B, k)
    mean_ab = nearest_in_b.sum(1) / a_mask.sum(1)
    mean_ba = nearest_in_a.sum(1) / b_mask.sum(1)
    return 0.5 * (mean_ab + mean_ba)


def _merge_repeated_points(theta: Tensor, threshold: float) -> tuple[Tensor, Tensor]:
    """Replace each run of points closer than ``threshold`` to their predecessor by its mean.

    Returns:
        ``(merged, count)``: ``(b, n, 2)`` with the merged points first (the rest are zero) and
        ``(b,)`` the number of merged points of each path.
    """
    b, n, _ = theta.shape
    gaps = _safe_norm(theta[:, 1:] - theta[:, :-1]).detach()
    group = torch.cat(
        [gaps.new_zeros(b, 1, dtype=torch.long), (gaps >= threshold).long().cumsum(1)], dim=1
    )  # (b, n): group of each point
    sums = theta.new_zeros(b, n, 2).scatter_add(1, group.unsqueeze(-1).expand(-1, -1, 2), theta)
    sizes = theta.new_zeros(b, n).scatter_add(1, group, torch.ones_like(theta[..., 0]))
    merged = sums / sizes.clamp(min=1).unsqueeze(-1)
    return merged, group[:, -1] + 1


def smoothness(theta: Tensor, step: float = WINDOW_STEP, eps: float = SMOOTH_EPS) -> Tensor:
    """Smoothing regularizer R of Eq. (7), at the scale of the authors' code.

    Eq. (7): R = sum_i |(tau_{i+1} - tau_i) / ((l_i + l_{i+1}) / 2)|^2, with l_i = |theta_{i+1} -
    theta_i| and unit tangents tau_i, the squared discrete curvature. The authors'
    ``stable_smooth_regularizer`` measures lengths in units of s0 = ``step`` only in the
    denominators, which makes it **s0^4 (= 8.1e-7) times Eq. (7)**; the paper's regularizer weights
    lambda in {0.1, ..., 1.5} refer to that scale, so that is what this returns (divide by
    ``step**4`` for Eq. (7) itself). As in their code, runs of points less than eps * s0^2
    (9e-6) apart are first merged into their mean, and the normalized segment length
    d_i = l_i / s0 is clamped below by ``eps`` both in the tangent t_i = (theta_{i+1} -
    theta_i) / max(d_i, eps) and in the denominator max((d_i + d_{i+1}) / 2, eps); segments longer
    than eps * s0 (3e-4) are unaffected.

    Args:
        theta: ``(b, n, 2)`` extruder paths.
        step: s0.
        eps: the clamp, in units of s0.

    Returns:
        ``(b,)``: sum_i |a_i|^2, a_i = (t_{i+1} - t_i) / max((d_i + d_{i+1}) / 2, eps).
    """
    _check_paths(theta, "theta")
    merged, count = _merge_repeated_points(theta, eps * step * step)
    b, n, _ = merged.shape
    if n < 3:
        return merged.new_zeros(b)
    difference = merged[:, 1:] - merged[:, :-1]  # (b, n - 1, 2)
    normalized_length = _safe_norm(difference) / step
    tangent = difference / normalized_length.clamp(min=eps).unsqueeze(-1)
    mean_length = 0.5 * (normalized_length[:, 1:] + normalized_length[:, :-1])
    second = (tangent[:, 1:] - tangent[:, :-1]) / mean_length.clamp(min=eps).unsqueeze(-1)
    # Triples i, i+1, i+2 must all be merged points: i + 2 < count.
    valid = torch.arange(n - 2, device=theta.device) < (count - 2).unsqueeze(1)
    return torch.where(valid, (second * second).sum(-1), 0.0).sum(1)


def direct_optimization_regularizer(theta: Tensor, normalization: str = "code") -> Tensor:
    """R_do of direct-optimization: squared second differences over a length scale.

    R_do = sum_{i=1}^{n-2} |theta_i - (theta_{i-1} + theta_{i+1}) / 2|^2 / D, which also pulls the
    points towards even spacing. The appendix divides by the path length,
    D = sum_i |theta_i - theta_{i-1}|; the authors' code (whose lambda_do = 6e-4 was tuned) divides
    by D = sqrt(sum_i |theta_i - theta_{i-1}|^2).

    Args:
        theta: ``(b, n, 2)``.
        normalization: ``"code"`` (default) or ``"paper"``.

    Returns:
        ``(b,)``.
    """
    _check_paths(theta, "theta")
    difference = theta[:, 1:] - theta[:, :-1]
    if normalization == "code":
        scale = _safe_norm(difference.reshape(theta.shape[0], -1))
    elif normalization == "paper":
        scale = _safe_norm(difference).sum(1)
    else:
        raise ValueError(f"normalization must be 'code' or 'paper', got {normalization!r}")
    bend = theta[:, 1:-1] - 0.5 * (theta[:, :-2] + theta[:, 2:])
    return (bend * bend).sum((1, 2)) / scale.clamp(min=torch.finfo(theta.dtype).tiny)


def arc_length_distance(g: Tensor, u: Tensor) -> Tensor:
    """d_do(g, u) = integral_0^1 |f_g(x S_g) - f_u(x S_u)|^2 dx, computed exactly.

    Both paths are walked in normalized arc length x. Between consecutive vertices of either path
    both points move linearly, so on a piece of width delta, with offset o = f_g - f_u at its start
    and change v of the offset across it, the integrand is exactly quadratic and the piece
    contributes delta (|v|^2 / 3 + o . v + |o|^2).

    Args:
        g: ``(b, n, 2)`` target paths, positive length.
        u: ``(b, k, 2)`` realized paths, positive length.

    Returns:
        ``(b,)``. Differentiable in both paths.
    """
    _check_paths(g, "g")
    _check_paths(u, "u")
    tiny = torch.finfo(g.dtype).tiny
    s_g = arc_lengths(g)
    s_u = arc_lengths(u)
    total_g = s_g[:, -1:].clamp(min=tiny)
    total_u = s_u[:, -1:].clamp(min=tiny)
    breakpoints, _ = torch.sort(torch.cat([s_g / total_g, s_u / total_u], dim=1), dim=1)
    offset = resample_by_arc_length(g, breakpoints * total_g) - resample_by_arc_length(
        u, breakpoints * total_u
    )  # (b, n + k, 2)
    width = breakpoints[:, 1:] - breakpoints[:, :-1]
    start = offset[:, :-1]
    change = offset[:, 1:] - start
    piece = (change * change).sum(-1) / 3 + (start * change).sum(-1) + (start * start).sum(-1)
    return (width * piece).sum(1)

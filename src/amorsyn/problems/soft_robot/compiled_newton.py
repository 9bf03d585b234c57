"""The soft robot's Newton solver compiled with numba: the algorithm of :func:`.fem.newton`, one
design at a time, without PyTorch's cost per operation, and with the Hessian's structure used.

Same energy, same reduced coordinates ``q = (alpha (40), interior positions (120))``, same start,
same damped Newton (Levenberg shifts of the whole Hessian, Armijo backtracking, the same
convergence test), so the iterates are :func:`.fem.newton`'s up to rounding
(``tests/problems/test_soft_robot_compiled.py`` checks the realizations to 1e-10). What differs is
how each step is computed:

* **Assembly** element by element into dense blocks of the free vertex dofs, then to reduced
  coordinates by prefix sums along each chain (``Q^T K Q`` without ``Q``).
* **The linear solve** by static condensation. The 80 dofs of the 40 cell centres couple only to
  their own cell, so their block is 40 independent 2 x 2 blocks: eliminating them leaves an 80 x 80
  Schur complement on the angles and the middle column, factored by an envelope (profile)
  Cholesky with the middle column first, whose band keeps the fill-in small. ``H`` is positive
  definite exactly when every centre block and the Schur complement are, which is the test the
  convergence check needs.

numba compiles on first use and caches the machine code on disk (``__pycache__``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

try:
    import numba
except ModuleNotFoundError:  # an optional engine: the soft-robot extra
    raise ModuleNotFoundError("the compiled soft-robot solver needs numba: pip install 'amorsyn[soft-robot]'") from None

MAX_SHIFTS = 12
ARMIJO = 1e-4
MAX_HALVINGS = 30
ENERGY_ROUNDOFF = 1e-12


def mesh_arrays(model: Any) -> tuple[Any, ...]:
    """The mesh as the compiled code reads it: NumPy arrays from ``fem``'s mesh operators ``model``."""
    n_vertices = model.rest.shape[0]
    kind = np.full(n_vertices, 2, dtype=np.int64)  # 0 chain, 1 interior, 2 clamped
    index = np.zeros(n_vertices, dtype=np.int64)  # chain: side * 20 + k; interior: j
    chain = model.chain_vertices.numpy()
    for s in range(chain.shape[0]):
        for k, v in enumerate(chain[s]):
            kind[v], index[v] = 0, s * chain.shape[1] + k
    interior = model.interior.numpy()
    kind[interior], index[interior] = 1, np.arange(len(interior))
    n_middle = model.middle.numel()
    # the condensation needs the middle column first among the interior vertices, centres after
    assert (interior[:n_middle] == model.middle.numpy()).all() and (interior[n_middle:] == model.centres.numpy()).all()
    return (
        model.triangles.numpy().astype(np.int64),
        model.areas.numpy(),
        model.shape_gradients.numpy(),
        kind,
        index,
        chain.astype(np.int64),
        model.anchors.numpy(),
        model.rest.numpy(),
        np.int64(n_middle),
    )


@numba.njit(cache=True)
def _positions(q, lengths, tri_kind, chain, anchors, rest, interior_vertices, x):
    """Vertex positions ``x (103, 2)`` of reduced coordinates ``q``."""
    n_sides, n_rows = chain.shape
    for s in range(n_sides):
        px, py = anchors[s, 0], anchors[s, 1]
        for k in range(n_rows - 1, -1, -1):  # from the clamped bottom up
            a = q[s * n_rows + k]
            px += lengths[s * n_rows + k] * math.cos(a)
            py += lengths[s * n_rows + k] * math.sin(a)
            x[chain[s, k], 0], x[chain[s, k], 1] = px, py
    n_angles = n_sides * n_rows
    for j in range(interior_vertices.shape[0]):
        v = interior_vertices[j]
        x[v, 0], x[v, 1] = q[n_angles + 2 * j], q[n_angles + 2 * j + 1]
    for v in range(x.shape[0]):
        if tri_kind[v] == 2:
            x[v, 0], x[v, 1] = rest[v, 0], rest[v, 1]


@numba.njit(cache=True)
def _energy(x, triangles, areas, gradients, mu, kappa):
    """Total strain energy; ``inf`` when a triangle is inverted or degenerate."""
    total = 0.0
    for e in range(triangles.shape[0]):
        f00 = f01 = f10 = f11 = 0.0
        for i in range(3):
            v = triangles[e, i]
            f00 += x[v, 0] * gradients[e, i, 0]
            f01 += x[v, 0] * gradients[e, i, 1]
            f10 += x[v, 1] * gradients[e, i, 0]
            f11 += x[v, 1] * gradients[e, i, 1]
        J = f00 * f11 - f01 * f10
        if not J > 0:
            return np.inf
        first_invariant = f00 * f00 + f01 * f01 + f10 * f10 + f11 * f11 + 1.0
        psi = mu / 2 * (J ** (-2.0 / 3.0) * first_invariant - 3.0) + kappa / 2 * (J - 1.0) ** 2
        total += areas[e] * psi
    return total


@numba.njit(cache=True)
def _assemble(x, triangles, areas, gradients, kind, index, mu, kappa, f_chain, f_interior, K_cc, K_ci, K_ii):
    """Forces and stiffness in free vertex dofs: chain ``(s * 20 + k) * 2 + a``, interior ``2 j + a``."""
    f_chain[:] = 0.0
    f_interior[:] = 0.0
    K_cc[:] = 0.0
    K_ci[:] = 0.0
    K_ii[:] = 0.0
    f = np.empty(4)
    jv = np.empty(4)
    C = np.empty((4, 4))
    fe = np.empty(6)
    Ke = np.empty((6, 6))
    dof = np.empty(6, dtype=np.int64)
    dkind = np.empty(6, dtype=np.int64)
    for e in range(triangles.shape[0]):
        G = gradients[e]
        f[:] = 0.0
        for i in range(3):
            v = triangles[e, i]
            for a in range(2):
                for b in range(2):
                    f[2 * a + b] += x[v, a] * G[i, b]
            for a in range(2):
                dkind[2 * i + a] = kind[v]
                dof[2 * i + a] = 2 * index[v] + a
        # stress and tangent of the plane-strain neo-Hookean energy (fem._stress_and_tangent)
        jv[0], jv[1], jv[2], jv[3] = f[3], -f[2], -f[1], f[0]
        J = f[0] * f[3] - f[1] * f[2]
        first_invariant = f[0] * f[0] + f[1] * f[1] + f[2] * f[2] + f[3] * f[3] + 1.0
        h = J ** (-2.0 / 3.0)
        dh = -2.0 / 3.0 * h / J
        d2h = 10.0 / 9.0 * h / J**2
        j_coef = mu / 2 * dh * first_invariant + kappa * (J - 1.0)
        c_jj = mu / 2 * d2h * first_invariant + kappa
        for p in range(4):
            for r in range(4):
                C[p, r] = c_jj * jv[p] * jv[r] + mu * dh * (jv[p] * f[r] + f[p] * jv[r])
            C[p, p] += mu * h
        C[0, 3] += j_coef
        C[3, 0] += j_coef
        C[1, 2] -= j_coef
        C[2, 1] -= j_coef
        area = areas[e]
        for i in range(3):  # local dof (i, c): dF_(c, b) / dx_(i, c) = G[i, b]
            for c in range(2):
                fe[2 * i + c] = area * (
                    (j_coef * jv[2 * c] + mu * h * f[2 * c]) * G[i, 0]
                    + (j_coef * jv[2 * c + 1] + mu * h * f[2 * c + 1]) * G[i, 1]
                )
        for i in range(3):
            for c in range(2):
                for j in range(3):
                    for d in range(2):
                        s = 0.0
                        for b in range(2):
                            for bb in range(2):
                                s += G[i, b] * C[2 * c + b, 2 * d + bb] * G[j, bb]
                        Ke[2 * i + c, 2 * j + d] = area * s
        for p in range(6):
            if dkind[p] == 0:
                f_chain[dof[p]] += fe[p]
            elif dkind[p] == 1:
                f_interior[dof[p]] += fe[p]
            for r in range(6):
                if dkind[p] == 0 and dkind[r] == 0:
                    K_cc[dof[p], dof[r]] += Ke[p, r]
                elif dkind[p] == 0 and dkind[r] == 1:
                    K_ci[dof[p], dof[r]] += Ke[p, r]
                elif dkind[p] == 1 and dkind[r] == 1:
                    K_ii[dof[p], dof[r]] += Ke[p, r]


@numba.njit(cache=True)
def _reduce(q, lengths, n_sides, n_rows, f_chain, f_interior, K_cc, K_ci, K_ii, grad, H):
    """Gradient and Hessian in reduced coordinates (fem._reduced_system): ``Q^T f`` and ``Q^T K Q``
    by prefix sums along each chain from its top, plus the chain's curvature term."""
    n_angles = n_sides * n_rows
    n_chain = 2 * n_angles
    n_interior = f_interior.shape[0]
    t = np.empty((n_angles, 2))
    e = np.empty((n_angles, 2))
    for k in range(n_angles):
        c, s = math.cos(q[k]), math.sin(q[k])
        t[k, 0], t[k, 1] = -lengths[k] * s, lengths[k] * c
        e[k, 0], e[k, 1] = lengths[k] * c, lengths[k] * s
    # prefix sums over the chain vertices m <= k of each side: rows of f, K_cc and K_ci
    for s in range(n_sides):
        for k in range(1, n_rows):
            row, above = 2 * (s * n_rows + k), 2 * (s * n_rows + k - 1)
            for a in range(2):
                f_chain[row + a] += f_chain[above + a]
                for col in range(n_chain):
                    K_cc[row + a, col] += K_cc[above + a, col]
                for col in range(n_interior):
                    K_ci[row + a, col] += K_ci[above + a, col]
    n_q = n_angles + n_interior
    H[:] = 0.0
    for k in range(n_angles):
        grad[k] = t[k, 0] * f_chain[2 * k] + t[k, 1] * f_chain[2 * k + 1]
        for col in range(n_interior):
            H[k, n_angles + col] = t[k, 0] * K_ci[2 * k, col] + t[k, 1] * K_ci[2 * k + 1, col]
            H[n_angles + col, k] = H[k, n_angles + col]
    for col in range(n_interior):
        grad[n_angles + col] = f_interior[col]
        for row in range(n_interior):
            H[n_angles + row, n_angles + col] = K_ii[row, col]
    # then over the columns: P[k, (l, b)] = t_k . K_cc[(k, :), (l, b)] summed over l' <= l
    P = np.empty((n_angles, n_chain))
    for k in range(n_angles):
        for col in range(n_chain):
            P[k, col] = t[k, 0] * K_cc[2 * k, col] + t[k, 1] * K_cc[2 * k + 1, col]
    for k in range(n_angles):
        for s in range(n_sides):
            for m in range(1, n_rows):
                col, above = 2 * (s * n_rows + m), 2 * (s * n_rows + m - 1)
                P[k, col] += P[k, above]
                P[k, col + 1] += P[k, above + 1]
        for m in range(n_angles):
            H[k, m] = t[m, 0] * P[k, 2 * m] + t[m, 1] * P[k, 2 * m + 1]
        H[k, k] -= e[k, 0] * f_chain[2 * k] + e[k, 1] * f_chain[2 * k + 1]
    return n_q


@numba.njit(cache=True)
def _factor(H, tau, n_keep, order, D_inv, S, L, first):
    """Condense the centre blocks of ``H + tau I`` and factor the Schur complement on the first
    ``n_keep`` dofs, permuted by ``order`` (middle column first), with an envelope Cholesky.
    Returns whether ``H + tau I`` is positive definite."""
    n_q = H.shape[0]
    n_blocks = (n_q - n_keep) // 2
    for p in range(n_blocks):
        r = n_keep + 2 * p
        a, b, d = H[r, r] + tau, H[r, r + 1], H[r + 1, r + 1] + tau
        det = a * d - b * b
        if not (a > 0 and det > 0):
            return False
        D_inv[p, 0, 0], D_inv[p, 0, 1], D_inv[p, 1, 0], D_inv[p, 1, 1] = d / det, -b / det, -b / det, a / det
    for i in range(n_keep):
        for j in range(n_keep):
            S[i, j] = H[order[i], order[j]]
        S[i, i] += tau
    rows = np.empty(n_keep, dtype=np.int64)
    for p in range(n_blocks):  # S -= B_p D_p^-1 B_p^T over the rows that touch centre p
        c = n_keep + 2 * p
        n_rows = 0
        for i in range(n_keep):
            if H[order[i], c] != 0.0 or H[order[i], c + 1] != 0.0:
                rows[n_rows] = i
                n_rows += 1
        for ii in range(n_rows):
            i = rows[ii]
            b0, b1 = H[order[i], c], H[order[i], c + 1]
            w0 = b0 * D_inv[p, 0, 0] + b1 * D_inv[p, 1, 0]
            w1 = b0 * D_inv[p, 0, 1] + b1 * D_inv[p, 1, 1]
            for jj in range(n_rows):
                j = rows[jj]
                S[i, j] -= w0 * H[order[j], c] + w1 * H[order[j], c + 1]
    for i in range(n_keep):  # envelope: the first nonzero of each row
        first[i] = i
        for j in range(i):
            if S[i, j] != 0.0:
                first[i] = j
                break
    for i in range(n_keep):
        for j in range(first[i], i + 1):
            start = max(first[i], first[j])
            s = S[i, j]
            for k in range(start, j):
                s -= L[i, k] * L[j, k]
            if j < i:
                L[i, j] = s / L[j, j]
            elif not s > 0:
                return False
            else:
                L[i, i] = math.sqrt(s)
        for j in range(first[i]):
            L[i, j] = 0.0
    return True


@numba.njit(cache=True)
def _solve(H, grad, n_keep, order, D_inv, L, first, step):
    """``step = -(H + tau I)^-1 grad`` from :func:`_factor`'s condensation and factor."""
    n_q = H.shape[0]
    n_blocks = (n_q - n_keep) // 2
    y = np.empty(n_keep)
    for i in range(n_keep):  # right-hand side of the condensed system: -g_r + B D^-1 g_c
        y[i] = -grad[order[i]]
    for p in range(n_blocks):
        c = n_keep + 2 * p
        u0 = D_inv[p, 0, 0] * grad[c] + D_inv[p, 0, 1] * grad[c + 1]
        u1 = D_inv[p, 1, 0] * grad[c] + D_inv[p, 1, 1] * grad[c + 1]
        for i in range(n_keep):
            y[i] += H[order[i], c] * u0 + H[order[i], c + 1] * u1
    for i in range(n_keep):  # L z = y
        s = y[i]
        for k in range(first[i], i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n_keep - 1, -1, -1):  # L^T x = z
        s = y[i]
        for k in range(i + 1, n_keep):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    for i in range(n_keep):
        step[order[i]] = y[i]
    for p in range(n_blocks):  # x_c = D^-1 (-g_c - B^T x_r)
        c = n_keep + 2 * p
        r0, r1 = -grad[c], -grad[c + 1]
        for i in range(n_keep):
            r0 -= H[order[i], c] * y[i]
            r1 -= H[order[i], c + 1] * y[i]
        step[c] = D_inv[p, 0, 0] * r0 + D_inv[p, 0, 1] * r1
        step[c + 1] = D_inv[p, 1, 0] * r0 + D_inv[p, 1, 1] * r1


@numba.njit(cache=True)
def newton_designs(
    theta, q0, tol, max_iter, rest_edge_length, mu, kappa,
    triangles, areas, gradients, kind, index, chain, anchors, rest, n_middle,
):  # fmt: skip
    """Newton for each design ``theta[i]`` from ``q0[i]``: ``(q, converged, iterations, residual, history)``."""
    n, n_q = q0.shape
    n_sides, n_rows = chain.shape
    n_angles = n_sides * n_rows
    n_keep = n_angles + 2 * n_middle
    interior_vertices = np.empty((n_q - n_angles) // 2, dtype=np.int64)
    for v in range(kind.shape[0]):
        if kind[v] == 1:
            interior_vertices[index[v]] = v
    # condensed dofs, middle column first (banded), then the angles
    order = np.empty(n_keep, dtype=np.int64)
    for i in range(2 * n_middle):
        order[i] = n_angles + i
    for k in range(n_angles):
        order[2 * n_middle + k] = k
    q_out = q0.copy()
    converged = np.zeros(n, dtype=np.bool_)
    iterations = np.zeros(n, dtype=np.int64)
    residual = np.full(n, np.nan)
    history = np.full((max_iter + 1, n), np.nan)
    x = np.empty((kind.shape[0], 2))
    f_chain, f_interior = np.empty(2 * n_angles), np.empty(n_q - n_angles)
    K_cc, K_ci = np.empty((2 * n_angles, 2 * n_angles)), np.empty((2 * n_angles, n_q - n_angles))
    K_ii = np.empty((n_q - n_angles, n_q - n_angles))
    grad, H, step, trial = np.empty(n_q), np.empty((n_q, n_q)), np.empty(n_q), np.empty(n_q)
    D_inv = np.empty(((n_q - n_keep) // 2, 2, 2))
    S, L = np.empty((n_keep, n_keep)), np.zeros((n_keep, n_keep))
    first = np.empty(n_keep, dtype=np.int64)
    for i in range(n):
        lengths = rest_edge_length * theta[i]
        q = q_out[i]
        _positions(q, lengths, kind, chain, anchors, rest, interior_vertices, x)
        energy = _energy(x, triangles, areas, gradients, mu, kappa)
        if not np.isfinite(energy):
            continue  # an inverted start is hopeless
        for iteration in range(max_iter + 1):
            _positions(q, lengths, kind, chain, anchors, rest, interior_vertices, x)
            _assemble(x, triangles, areas, gradients, kind, index, mu, kappa, f_chain, f_interior, K_cc, K_ci, K_ii)
            _reduce(q, lengths, n_sides, n_rows, f_chain, f_interior, K_cc, K_ci, K_ii, grad, H)
            res = np.abs(grad).max()
            residual[i] = res
            history[iteration, i] = res
            positive_definite = _factor(H, 0.0, n_keep, order, D_inv, S, L, first)
            factored = positive_definite
            if not factored:  # Levenberg: H + tau I with the smallest tried tau that works
                scale = 0.0
                for k in range(n_q):
                    scale = max(scale, abs(H[k, k]))
                shift = 1e-8
                for _ in range(MAX_SHIFTS):
                    if _factor(H, shift * scale, n_keep, order, D_inv, S, L, first):
                        factored = True
                        break
                    shift *= 10.0
            if res < tol and positive_definite:
                converged[i] = True
            # an unstable equilibrium (res < tol, H indefinite) is a failure, not a result
            if not (res >= tol and np.isfinite(res) and factored) or iteration == max_iter:
                break
            _solve(H, grad, n_keep, order, D_inv, L, first, step)
            slope = 0.0
            for k in range(n_q):
                slope += grad[k] * step[k]
            slack = ENERGY_ROUNDOFF * max(abs(energy), 1.0)
            t = 1.0
            accepted = False
            for _ in range(MAX_HALVINGS):  # Armijo backtracking
                for k in range(n_q):
                    trial[k] = q[k] + t * step[k]
                _positions(trial, lengths, kind, chain, anchors, rest, interior_vertices, x)
                trial_energy = _energy(x, triangles, areas, gradients, mu, kappa)
                if np.isfinite(trial_energy) and trial_energy <= energy + ARMIJO * t * slope + slack:
                    accepted = True
                    break
                t *= 0.5
            iterations[i] += 1
            if not accepted:
                break
            q[:] = trial
            energy = trial_energy
    return q_out, converged, iterations, residual, history

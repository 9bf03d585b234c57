"""The soft robot's true simulator U: plane-strain neo-Hookean statics, batched Newton, adjoint.

**Energy.** The realization is the static equilibrium, the minimiser of the total potential energy
(no body force, no traction). With P1 triangles the deformation gradient ``F = dx/dX`` is constant
on each triangle ``c`` of rest area ``A_c``::

    E(x) = sum_c A_c psi(F_c),
    psi(F) = mu/2 (J^(-2/3) (I1 + 1) - 3) + kappa/2 (J - 1)^2,   J = det F,  I1 = tr(F^T F),

with the in-plane 2 x 2 ``F``; the ``+1`` and the exponent ``-2/3`` are the out-of-plane stretch
``F33 = 1`` of plane strain. ``mu = E/(2(1 + nu))`` and ``kappa = E/(3(1 - 2 nu))`` with
``E = 100``, ``nu = 0.3`` (the original code's constants). ``x`` are vertex *positions*.

**How the controls enter.** As in the original code, each side (``x = 0`` and ``x = 0.5``) is a
chain of 20 boundary edges whose lengths are prescribed exactly, ``s_k = 0.5 theta_k``, and whose
directions ``alpha_k`` are free unknowns (a holonomic constraint built into the coordinates, not a
penalty). With ``k`` counted from the top edge down, the side vertex at the upper end of edge ``k``
sits at::

    p_k = a + sum_{j >= k} s_j e(alpha_j),   e(alpha) = (cos alpha, sin alpha),

``a`` being the clamped bottom corner of that side. ``theta_0..19`` are the left side and
``theta_20..39`` the right side. The three bottom vertices are clamped; the unknowns are
``q = (alpha (40), positions of the 60 interior vertices (120))``.

**Newton.** With ``f = dE/dx`` and ``K = d2E/dx2`` assembled from the hand-derived
``P = dpsi/dF`` and ``C = d2psi/dF2``, the chain rule gives, for ``Q = dx/dq``::

    g_alpha_k = t_k . sum_{m <= k} f_m,                  t_k = dp/dalpha_k = s_k e'(alpha_k),
    H = Q^T K Q + diag(-s_k e(alpha_k) . sum_{m <= k} f_m)   (the chain's curvature term),

where ``Q^T K Q`` over the chains is computed with cumulative sums instead of a dense ``Q``. Each
step solves ``H dq = -g`` by Cholesky (with a Levenberg shift where ``H`` is not positive
definite) and backtracks (Armijo) on ``E``, rejecting steps that invert a triangle (``J <= 0``
counts as ``E = inf``). The start is a kinematic guess: rigid cross-sections, each segment bending
at the constant curvature its two edge lengths imply, so that Newton needs few steps
(``benchmarks/soft_robot_solver.py`` prints how many). (Load stepping on
``theta`` was tried and dropped: with fixed angles, changing the edge lengths tears the elements,
so each stage starts worse than the kinematic guess does.) A sample has converged when
``max |g| < tol`` and ``H`` is positive definite (a stable equilibrium); otherwise it is reported
as failed and its realization is NaN.

**Adjoint.** At equilibrium ``g(q*, theta) = 0``, so ``dq*/dtheta = -H^-1 dg/dtheta`` and, for
``u = x(q*, theta)``::

    du/dtheta = Q dq*/dtheta + dx/dtheta,
    theta_bar = (dx/dtheta)^T u_bar - (dg/dtheta)^T lam,   H lam = Q^T u_bar,

using the Cholesky factor of ``H`` at ``q*``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, overload

import numpy as np
import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from amorsyn.problems.soft_robot.mesh import HEIGHT, N_GRID_VERTICES, N_ROWS, WIDTH, make_mesh

__all__ = [
    "BULK_MODULUS",
    "N_CONTROLS",
    "POISSON_RATIO",
    "SHEAR_MODULUS",
    "YOUNG_MODULUS",
    "NewtonResult",
    "SoftRobotSolve",
    "SolveResult",
    "coordinates",
    "deformation_gradients",
    "element_forces_and_stiffness",
    "kinematic_guess",
    "newton",
    "positions",
    "reduced_gradient_and_hessian",
    "reduced_mixed_derivative",
    "sensitivities",
    "simulate_torch",
    "solve",
    "strain_energy_density",
    "total_energy",
]

YOUNG_MODULUS = 100.0
POISSON_RATIO = 0.3
SHEAR_MODULUS = YOUNG_MODULUS / (2 * (1 + POISSON_RATIO))  # mu = 38.46
BULK_MODULUS = YOUNG_MODULUS / (3 * (1 - 2 * POISSON_RATIO))  # kappa = 83.33

N_SIDES = 2
N_CONTROLS = N_SIDES * N_ROWS
REST_EDGE_LENGTH = HEIGHT / N_ROWS  # edge k has length REST_EDGE_LENGTH * theta_k

DEFAULT_TOL = 1e-10  # on max |dE/dq|; forces are O(1..10), so this is ~1e-11 relative
DEFAULT_MAX_ITER = 50
DEFAULT_BATCH_SIZE = 32  # fastest on one core: larger batches fall out of cache
SOLVERS = ("pytorch", "compiled")
_ARMIJO = 1e-4
_MAX_HALVINGS = 30
_ENERGY_ROUNDOFF = 1e-12  # relative; lets a full step through when E only changes by roundoff
_DTYPE = torch.float64

# Hessian of J = F00 F11 - F01 F10 with respect to vec(F) = (F00, F01, F10, F11).
_DET_HESSIAN = torch.tensor([[0.0, 0, 0, 1], [0, 0, -1, 0], [0, -1, 0, 0], [1, 0, 0, 0]], dtype=_DTYPE)


# ---- discretisation, built once -----------------------------------------------------------------
@dataclass(frozen=True)
class _Scatter:
    """Assembly map: ``out.flat[target] += element_values.flat[source]``."""

    source: Tensor
    target: Tensor

    def __call__(self, values: Tensor, size: int) -> Tensor:
        n = values.shape[0]
        out = values.new_zeros(n, size)
        return out.index_add_(1, self.target, values.flatten(1)[:, self.source])


@dataclass(frozen=True)
class _Model:
    rest: Tensor  # (103, 2)
    triangles: Tensor  # (160, 3)
    areas: Tensor  # (160,)
    shape_gradients: Tensor  # (160, 3, 2): d phi_i / dX of each triangle's vertices
    strain_operator: Tensor  # (160, 4, 6): d vec(F) / d(x_0, y_0, x_1, ..., y_2)
    chain_vertices: Tensor  # (2, 20): upper vertex of edge k on each side
    anchors: Tensor  # (2, 2): clamped bottom corner of each chain
    interior: Tensor  # (60,): vertices whose positions are unknowns
    clamped: Tensor  # (3,)
    to_vertex_order: Tensor  # (103,): gathers [chain, interior, clamped] into vertex order
    force: _Scatter  # element forces -> free dofs [chain x/y (80), interior x/y (120)]
    chain_chain: _Scatter  # element stiffness -> (80, 80) chain block
    chain_interior: _Scatter  # -> (80, 120) block
    interior_interior: _Scatter  # -> the interior block of the (160, 160) reduced Hessian
    middle: Tensor  # interior grid vertices (the middle column above the bottom)
    middle_neighbours: Tensor  # (len(middle), 2): the side vertices at the same height
    centres: Tensor  # (40,) cell centres
    centre_corners: Tensor  # (40, 4)

    @property
    def n_chain_dofs(self) -> int:
        return 2 * self.chain_vertices.numel()

    @property
    def n_interior_dofs(self) -> int:
        return 2 * self.interior.numel()


def _shape_gradients(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    corners = vertices[triangles]  # (n_tri, 3, 2)
    edges = np.stack([corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]], axis=2)
    inverse = np.linalg.inv(edges)  # row i = gradient of barycentric coordinate i + 1
    gradients = np.concatenate([-inverse.sum(axis=1, keepdims=True), inverse], axis=1)
    return gradients, 0.5 * np.abs(np.linalg.det(edges))


def _strain_operator(shape_gradients: np.ndarray) -> np.ndarray:
    # F_ab = sum_i x_ia dphi_i/dX_b, so dF_ab/dx_ic = delta_ac dphi_i/dX_b
    operator = np.zeros((len(shape_gradients), 2, 2, 3, 2))
    for a in range(2):
        operator[:, a, :, :, a] = shape_gradients.transpose(0, 2, 1)
    return operator.reshape(len(shape_gradients), 4, 6)


def _assembly_maps(triangles: np.ndarray, slot: np.ndarray, n_chain: int) -> dict[str, _Scatter]:
    """Element-to-global maps; ``slot[v]`` is vertex ``v``'s free-vertex index, -1 if clamped.

    Chain dofs ``0..n_chain-1`` precede the interior dofs. The reduced Hessian keeps the interior
    block in place after the ``n_chain / 2`` chain angles, so K_ii is scattered straight into it;
    the interior-chain block is the transpose of the chain-interior one and is skipped.
    """
    local_slot = slot[triangles][..., None]  # (n_tri, 3, 1)
    dof = np.where(local_slot >= 0, 2 * local_slot + np.arange(2), -1).reshape(len(triangles), 6)
    n_dofs = 2 * (slot.max() + 1)
    n_interior, n_angles = n_dofs - n_chain, n_chain // 2
    row, col = np.broadcast_arrays(dof[:, :, None], dof[:, None, :])  # (n_tri, 6, 6) each
    chain_row, chain_col = (row >= 0) & (row < n_chain), (col >= 0) & (col < n_chain)
    interior_row, interior_col = row >= n_chain, col >= n_chain
    shift = n_angles - n_chain  # interior dof -> its index in q

    def scatter(mask: np.ndarray, target: np.ndarray) -> _Scatter:
        return _Scatter(torch.tensor(np.flatnonzero(mask)), torch.tensor(target[mask]))

    n_q = n_angles + n_interior
    return {
        "force": scatter(dof >= 0, dof),
        "chain_chain": scatter(chain_row & chain_col, row * n_chain + col),
        "chain_interior": scatter(chain_row & interior_col, row * n_interior + col - n_chain),
        "interior_interior": scatter(interior_row & interior_col, (row + shift) * n_q + col + shift),
    }


@functools.cache
def _model() -> _Model:
    # ordinary tensors even when first called under torch.inference_mode (the studio's solves):
    # cached inference tensors could never take part in autograd later in the process
    with torch.inference_mode(False):
        return _build_model()


def _build_model() -> _Model:
    mesh = make_mesh()
    vertices, triangles = mesh.vertices, mesh.triangles
    gradients, areas = _shape_gradients(vertices, triangles)
    chain = np.stack([mesh.left_edges[:, 1], mesh.right_edges[:, 1]])
    anchors = np.array([mesh.left_edges[-1, 0], mesh.right_edges[-1, 0]])
    assert set(anchors) <= set(mesh.clamped)
    interior = np.setdiff1d(np.arange(len(vertices)), np.concatenate([chain.ravel(), mesh.clamped]))
    free_order = np.concatenate([chain.ravel(), interior, mesh.clamped])
    slot = np.full(len(vertices), -1)
    slot[free_order[: chain.size + interior.size]] = np.arange(chain.size + interior.size)
    middle = interior[interior < N_GRID_VERTICES]
    middle_neighbours = np.stack([middle - 1, middle + 1], axis=1)  # grid is row-major
    centres = interior[interior >= N_GRID_VERTICES]
    centre_corners = np.stack([np.setdiff1d(triangles[(triangles == c).any(axis=1)], [c]) for c in centres])
    assert np.allclose(vertices[middle_neighbours].mean(axis=1), vertices[middle])
    assert np.allclose(vertices[centre_corners].mean(axis=1), vertices[centres])

    def tensor(array: np.ndarray) -> Tensor:
        dtype = _DTYPE if array.dtype.kind == "f" else torch.long
        return torch.tensor(array, dtype=dtype)  # a copy: the mesh arrays are read-only

    return _Model(
        rest=tensor(vertices),
        triangles=tensor(triangles),
        areas=tensor(areas),
        shape_gradients=tensor(gradients),
        strain_operator=tensor(_strain_operator(gradients)),
        chain_vertices=tensor(chain),
        anchors=tensor(vertices[anchors]),
        interior=tensor(interior),
        clamped=tensor(np.asarray(mesh.clamped)),
        to_vertex_order=tensor(np.argsort(free_order)),
        **_assembly_maps(triangles, slot, n_chain=2 * chain.size),
        middle=tensor(middle),
        middle_neighbours=tensor(middle_neighbours),
        centres=tensor(centres),
        centre_corners=tensor(centre_corners),
    )


# ---- material -----------------------------------------------------------------------------------
def _det(F: Tensor) -> Tensor:
    # explicit formula: torch.linalg.det's derivatives are unreliable at F = I
    return F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]


def strain_energy_density(F: Tensor) -> Tensor:
    """Plane-strain compressible neo-Hookean energy density psi(F).

    Args:
        F: in-plane deformation gradients, ``(..., 2, 2)``.

    Returns:
        ``psi``, ``(...)``; NaN or inf where ``det F <= 0``.
    """
    J = _det(F)
    first_invariant = (F * F).sum(dim=(-2, -1)) + 1.0  # + F33^2 = 1 (plane strain)
    isochoric = SHEAR_MODULUS / 2 * (J.pow(-2.0 / 3.0) * first_invariant - 3.0)
    return isochoric + BULK_MODULUS / 2 * (J - 1.0) ** 2


def _stress_and_tangent(F: Tensor) -> tuple[Tensor, Tensor]:
    """First Piola stress dpsi/dvec(F) ``(..., 4)`` and tangent d2psi/dvec(F)2 ``(..., 4, 4)``."""
    f = F.reshape(*F.shape[:-2], 4)  # (F00, F01, F10, F11)
    j = torch.stack([f[..., 3], -f[..., 2], -f[..., 1], f[..., 0]], dim=-1)  # dJ/df
    J = f[..., 0] * f[..., 3] - f[..., 1] * f[..., 2]
    first_invariant = (f * f).sum(-1) + 1.0
    h = J.pow(-2.0 / 3.0)
    dh = -2.0 / 3.0 * h / J
    d2h = 10.0 / 9.0 * h / J**2
    mu, kappa = SHEAR_MODULUS, BULK_MODULUS
    j_coef = mu / 2 * dh * first_invariant + kappa * (J - 1.0)
    stress = j_coef[..., None] * j + (mu * h)[..., None] * f
    jj = j[..., :, None] * j[..., None, :]
    jf = j[..., :, None] * f[..., None, :]
    eye = torch.eye(4, dtype=F.dtype)
    tangent = (
        (mu / 2 * d2h * first_invariant + kappa)[..., None, None] * jj
        + j_coef[..., None, None] * _DET_HESSIAN.to(F.dtype)
        + (mu * dh)[..., None, None] * (jf + jf.mT)
        + (mu * h)[..., None, None] * eye
    )
    return stress, tangent


# ---- energy in vertex positions -----------------------------------------------------------------
def deformation_gradients(x: Tensor) -> Tensor:
    """Per-triangle deformation gradients of a deformed mesh.

    Args:
        x: vertex positions, ``(n, 103, 2)``.

    Returns:
        ``F = dx/dX``, ``(n, 160, 2, 2)``.
    """
    model = _model()
    corners = x[:, model.triangles]  # (n, 160, 3, 2)
    return torch.einsum("neia,eib->neab", corners, model.shape_gradients)


def total_energy(x: Tensor) -> Tensor:
    """Total strain energy of deformed meshes.

    Args:
        x: vertex positions, ``(n, 103, 2)``.

    Returns:
        ``E(x)``, ``(n,)``; ``inf`` where a triangle is inverted or degenerate.
    """
    F = deformation_gradients(x)
    energy = (_model().areas * strain_energy_density(F)).sum(-1)
    return torch.where((_det(F) > 0).all(-1), energy, torch.inf)


def element_forces_and_stiffness(x: Tensor) -> tuple[Tensor, Tensor]:
    """Element internal forces and stiffness matrices in vertex positions.

    The six local dofs of a triangle are ``(x_0, y_0, x_1, y_1, x_2, y_2)`` of its three vertices in
    the order of ``mesh.triangles``.

    Args:
        x: vertex positions, ``(n, 103, 2)``.

    Returns:
        ``(forces, stiffness)``: ``dE_c/dx_e``, ``(n, 160, 6)``, and ``d2E_c/dx_e2``,
        ``(n, 160, 6, 6)``.
    """
    model = _model()
    stress, tangent = _stress_and_tangent(deformation_gradients(x))
    B = model.strain_operator  # (160, 4, 6)
    area = model.areas[:, None]
    forces = area * (stress.unsqueeze(-2) @ B).squeeze(-2)
    stiffness = torch.einsum("eai,neab,ebj->neij", B, area[..., None] * tangent, B)
    return forces, stiffness


# ---- reduced coordinates q = (alpha, interior positions) ----------------------------------------
def _directions(alpha: Tensor) -> tuple[Tensor, Tensor]:
    """Unit edge directions e(alpha) and their derivatives e'(alpha), each ``(*alpha.shape, 2)``."""
    cos, sin = torch.cos(alpha), torch.sin(alpha)
    return torch.stack([cos, sin], -1), torch.stack([-sin, cos], -1)


def _edge_lengths(theta: Tensor) -> Tensor:
    return REST_EDGE_LENGTH * theta.reshape(-1, N_SIDES, N_ROWS)


def _chain_positions(alpha: Tensor, lengths: Tensor) -> Tensor:
    """Side vertices ``(n, 2, 20, 2)`` from edge angles and lengths ``(n, 2, 20)``, top first."""
    edges = lengths[..., None] * _directions(alpha)[0]
    above_anchor = edges.flip(2).cumsum(2).flip(2)  # vertex k is reached through edges k..19
    return _model().anchors[:, None, :] + above_anchor


def positions(q: Tensor, theta: Tensor) -> Tensor:
    """Vertex positions from reduced coordinates.

    Args:
        q: edge angles then interior positions, ``(n, 160)``.
        theta: stretch ratios, ``(n, 40)``.

    Returns:
        ``x``, ``(n, 103, 2)`` in mesh vertex order.
    """
    model = _model()
    n = q.shape[0]
    alpha = q[:, :N_CONTROLS].reshape(n, N_SIDES, N_ROWS)
    chain = _chain_positions(alpha, _edge_lengths(theta)).reshape(n, N_CONTROLS, 2)
    interior = q[:, N_CONTROLS:].reshape(n, model.interior.numel(), 2)
    clamped = model.rest[model.clamped].expand(n, -1, -1)
    return torch.cat([chain, interior, clamped], dim=1)[:, model.to_vertex_order]


def coordinates(x: Tensor) -> Tensor:
    """Reduced coordinates of vertex positions whose boundary edges satisfy the chain constraint.

    The inverse of :func:`positions` (angles are returned in ``(-pi, pi]``).

    Args:
        x: vertex positions, ``(n, 103, 2)``.

    Returns:
        ``q``, ``(n, 160)``.
    """
    model = _model()
    n = x.shape[0]
    chain = x[:, model.chain_vertices]  # (n, 2, 20, 2)
    below = torch.cat([chain[:, :, 1:], model.anchors[None, :, None].expand(n, -1, -1, -1)], dim=2)
    edges = chain - below
    alpha = torch.atan2(edges[..., 1], edges[..., 0]).reshape(n, N_CONTROLS)
    return torch.cat([alpha, x[:, model.interior].reshape(n, model.n_interior_dofs)], dim=1)


def _energy(q: Tensor, theta: Tensor) -> Tensor:
    return total_energy(positions(q, theta))


@overload
def _reduced_system(
    q: Tensor, theta: Tensor, *, design_block: Literal[False] = False
) -> tuple[Tensor, Tensor, None]: ...
@overload
def _reduced_system(q: Tensor, theta: Tensor, *, design_block: Literal[True]) -> tuple[Tensor, Tensor, Tensor]: ...
def _reduced_system(q: Tensor, theta: Tensor, *, design_block: bool = False) -> tuple[Tensor, Tensor, Tensor | None]:
    """Gradient ``(n, 160)``, Hessian ``(n, 160, 160)``, optionally dg/dtheta ``(n, 160, 40)``."""
    model = _model()
    n = q.shape[0]
    n_chain, n_interior = model.n_chain_dofs, model.n_interior_dofs
    n_q = N_CONTROLS + n_interior
    forces, stiffness = element_forces_and_stiffness(positions(q, theta))
    f = model.force(forces, n_chain + n_interior)
    K_cc = model.chain_chain(stiffness, n_chain * n_chain)
    K_ci = model.chain_interior(stiffness, n_chain * n_interior)
    hess = model.interior_interior(stiffness, n_q * n_q).view(n, n_q, n_q)

    lengths = _edge_lengths(theta)
    direction, normal = _directions(q[:, :N_CONTROLS].reshape(n, N_SIDES, N_ROWS))
    d_alpha = lengths[..., None] * normal  # dp/dalpha, (n, 2, 20, 2)
    # Every chain vertex m <= k moves with edge k: Q^T acts as a cumulative sum from the top.
    chain_force = f[:, :n_chain].reshape(n, N_SIDES, N_ROWS, 2).cumsum(2)
    grad = torch.cat([(d_alpha * chain_force).sum(-1).flatten(1), f[:, n_chain:]], dim=1)

    shape = (n, N_SIDES, N_ROWS, 2)
    K_cc = K_cc.view(*shape, *shape[1:]).cumsum(2).cumsum(5)
    K_ci = K_ci.view(*shape, n_interior).cumsum(2)
    curvature = -(lengths[..., None] * direction * chain_force).sum(-1).flatten(1)
    H_aa = torch.einsum("nska,nskatlb,ntlb->nsktl", d_alpha, K_cc, d_alpha)
    H_aa = H_aa.reshape(n, N_CONTROLS, N_CONTROLS) + torch.diag_embed(curvature)
    H_ai = torch.einsum("nska,nskai->nski", d_alpha, K_ci).reshape(n, N_CONTROLS, n_interior)
    hess[:, :N_CONTROLS, :N_CONTROLS] = H_aa
    hess[:, :N_CONTROLS, N_CONTROLS:] = H_ai
    hess[:, N_CONTROLS:, :N_CONTROLS] = H_ai.mT
    if not design_block:
        return grad, hess, None
    # d/ds of the same expressions; dp/ds = e(alpha), d2p/dalpha ds = e'(alpha)
    H_as = torch.einsum("nska,nskatlb,ntlb->nsktl", d_alpha, K_cc, direction)
    H_as = H_as.reshape(n, N_CONTROLS, N_CONTROLS)
    H_as = H_as + torch.diag_embed((normal * chain_force).sum(-1).flatten(1))
    H_is = torch.einsum("nska,nskai->nisk", direction, K_ci).reshape(n, n_interior, N_CONTROLS)
    return grad, hess, REST_EDGE_LENGTH * torch.cat([H_as, H_is], dim=1)


def reduced_gradient_and_hessian(q: Tensor, theta: Tensor) -> tuple[Tensor, Tensor]:
    """Gradient and Hessian of the energy in reduced coordinates (hand-derived, exact).

    Args:
        q: edge angles then interior positions, ``(n, 160)``.
        theta: stretch ratios, ``(n, 40)``.

    Returns:
        ``(dE/dq (n, 160), d2E/dq2 (n, 160, 160))``.
    """
    grad, hess, _ = _reduced_system(q, theta)
    return grad, hess


def reduced_mixed_derivative(q: Tensor, theta: Tensor) -> Tensor:
    """Mixed second derivative of the energy, ``d2E/dq dtheta`` (hand-derived, exact).

    Args:
        q: edge angles then interior positions, ``(n, 160)``.
        theta: stretch ratios, ``(n, 40)``.

    Returns:
        ``dg/dtheta`` with ``g = dE/dq``, ``(n, 160, 40)``.
    """
    return _reduced_system(q, theta, design_block=True)[2]


# ---- initial guess ------------------------------------------------------------------------------
def kinematic_guess(theta: Tensor) -> Tensor:
    """Reduced coordinates of rigid cross-sections bent at each segment's own constant curvature.

    Segment ``k`` (left/right edge lengths ``s_L, s_R``) turns the cross-section by
    ``(s_R - s_L) / width`` and advances its centre by ``(s_L + s_R) / 2`` along the mid-segment
    direction. The chains take the directions of the guessed side edges; interior vertices are
    averages of their neighbours.

    Args:
        theta: stretch ratios, ``(n, 40)``.

    Returns:
        ``q0``, ``(n, 160)``.
    """
    model = _model()
    n = theta.shape[0]
    s_left, s_right = _edge_lengths(theta).flip(2).unbind(1)  # (n, 20) each, bottom segment first
    turn = (s_right - s_left) / WIDTH
    zero = theta.new_zeros(n, 1)
    section_angle = torch.cat([zero, turn.cumsum(1)], dim=1)  # (n, 21), 0 at the clamped bottom
    heading = math.pi / 2 + section_angle[:, :-1] + turn / 2
    advance = ((s_left + s_right) / 2)[..., None] * _directions(heading)[0]
    base = theta.new_tensor([WIDTH / 2, 0.0])
    centre = base + torch.cat([theta.new_zeros(n, 1, 2), advance.cumsum(1)], dim=1)  # (n, 21, 2)
    half_section = WIDTH / 2 * _directions(section_angle)[0]  # (n, 21, 2), pointing right
    sides = torch.stack([centre - half_section, centre + half_section], dim=1)  # (n, 2, 21, 2)
    edges = sides.diff(dim=2).flip(2)  # top edge first
    alpha = torch.atan2(edges[..., 1], edges[..., 0]).reshape(n, N_CONTROLS)

    rest_interior = model.rest[model.interior].reshape(1, -1).expand(n, -1)
    x = positions(torch.cat([alpha, rest_interior], dim=1), theta).clone()
    x[:, model.middle] = x[:, model.middle_neighbours].mean(dim=2)
    x[:, model.centres] = x[:, model.centre_corners].mean(dim=2)
    return torch.cat([alpha, x[:, model.interior].reshape(n, model.n_interior_dofs)], dim=1)


# ---- Newton -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NewtonResult:
    """Outcome of :func:`newton` for ``n`` samples.

    Attributes:
        q: final iterates, ``(n, 160)`` (meaningful only where ``converged``).
        converged: ``max |g| < tol`` at a positive definite Hessian, ``(n,)`` bool.
        iterations: Newton steps taken, ``(n,)`` int64.
        residual: ``max |g|`` at the final iterate, ``(n,)`` (NaN if the start was inverted).
        history: ``max |g|`` at every iterate, ``(max_iter + 1, n)``, NaN after a sample stopped.
    """

    q: Tensor
    converged: Tensor
    iterations: Tensor
    residual: Tensor
    history: Tensor


def _factor_with_shift(hess: Tensor, max_shifts: int = 12) -> tuple[Tensor, Tensor, Tensor]:
    """Cholesky factors of ``H + tau I`` with the smallest tried ``tau >= 0`` that works.

    Returns:
        ``(factor (n, m, m), positive_definite (n,), factored (n,))``.
    """
    factor, info = torch.linalg.cholesky_ex(hess)
    positive_definite = info == 0
    failed = ~positive_definite
    scale = hess.diagonal(dim1=-2, dim2=-1).abs().amax(-1)
    eye = torch.eye(hess.shape[-1], dtype=hess.dtype)
    shift = 1e-8
    for _ in range(max_shifts):
        if not failed.any():
            break
        index = failed.nonzero().squeeze(1)
        tau = (shift * scale[index])[:, None, None]
        retry, info = torch.linalg.cholesky_ex(hess[index] + tau * eye)
        ok = info == 0
        factor[index[ok]] = retry[ok]
        failed[index[ok]] = False
        shift *= 10.0
    return factor, positive_definite, ~failed


def _cholesky_solve(factor: Tensor, rhs: Tensor) -> Tensor:
    """``(L L^T)^-1 rhs``; two batched triangular solves, several times faster than potrs here."""
    half = torch.linalg.solve_triangular(factor, rhs, upper=False)
    return torch.linalg.solve_triangular(factor.mT, half, upper=True)


def _line_search(
    q: Tensor, step: Tensor, theta: Tensor, energy: Tensor, slope: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Armijo backtracking; returns ``(new q, new energy, accepted (n,))``."""
    q_new, energy_new = q.clone(), energy.clone()
    accepted = torch.zeros(len(q), dtype=torch.bool)
    t = torch.ones(len(q), dtype=q.dtype)
    slack = _ENERGY_ROUNDOFF * energy.abs().clamp(min=1.0)
    pending = torch.arange(len(q))
    for _ in range(_MAX_HALVINGS):
        trial = q[pending] + t[pending, None] * step[pending]
        trial_energy = _energy(trial, theta[pending])
        bound = energy[pending] + _ARMIJO * t[pending] * slope[pending] + slack[pending]
        ok = torch.isfinite(trial_energy) & (trial_energy <= bound)
        done = pending[ok]
        q_new[done], energy_new[done], accepted[done] = trial[ok], trial_energy[ok], True
        pending = pending[~ok]
        if pending.numel() == 0:
            break
        t[pending] *= 0.5
    return q_new, energy_new, accepted


def newton(theta: Tensor, q0: Tensor, *, tol: float = DEFAULT_TOL, max_iter: int = DEFAULT_MAX_ITER) -> NewtonResult:
    """Minimise the energy by damped Newton from ``q0``; converged samples leave the batch.

    Args:
        theta: stretch ratios, ``(n, 40)`` float64.
        q0: starting reduced coordinates, ``(n, 160)`` float64.
        tol: convergence threshold on ``max |dE/dq|``.
        max_iter: maximum number of Newton steps.

    Returns:
        The :class:`NewtonResult`.
    """
    n = len(theta)
    q = q0.clone()
    converged = torch.zeros(n, dtype=torch.bool)
    iterations = torch.zeros(n, dtype=torch.long)
    residual = torch.full((n,), torch.nan, dtype=_DTYPE)
    history = torch.full((max_iter + 1, n), torch.nan, dtype=_DTYPE)
    energy = _energy(q, theta)
    active = torch.isfinite(energy).nonzero().squeeze(1)  # an inverted start is hopeless
    for iteration in range(max_iter + 1):
        if active.numel() == 0:
            break
        grad, hess, _ = _reduced_system(q[active], theta[active])
        res = grad.abs().amax(1)
        residual[active] = res
        history[iteration, active] = res
        factor, positive_definite, factored = _factor_with_shift(hess)
        converged[active[(res < tol) & positive_definite]] = True
        # an unstable equilibrium (res < tol, H indefinite) is a failure, not a result
        keep = (res >= tol) & torch.isfinite(res) & factored
        if iteration == max_iter:
            break
        active, grad, factor = active[keep], grad[keep], factor[keep]
        if active.numel() == 0:
            break
        step = -_cholesky_solve(factor, grad.unsqueeze(-1)).squeeze(-1)
        slope = (grad * step).sum(1)
        q_new, energy_new, accepted = _line_search(q[active], step, theta[active], energy[active], slope)
        iterations[active] += 1
        active = active[accepted]
        q[active], energy[active] = q_new[accepted], energy_new[accepted]
    return NewtonResult(q, converged, iterations, residual, history)


def _solve_designs(theta: Tensor, tol: float, max_iter: int, batch_size: int, solver: str = "pytorch") -> NewtonResult:
    """Newton from the kinematic guess, ``batch_size`` designs at a time: :func:`newton`, or with
    ``solver="compiled"`` the same algorithm compiled (:mod:`.compiled_newton`)."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be positive, got {batch_size}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    chunks = theta.split(batch_size) if len(theta) else [theta]
    if solver == "compiled":
        return _solve_compiled(chunks, tol, max_iter)
    parts = [newton(chunk, kinematic_guess(chunk), tol=tol, max_iter=max_iter) for chunk in chunks]
    return NewtonResult(
        q=torch.cat([p.q for p in parts]),
        converged=torch.cat([p.converged for p in parts]),
        iterations=torch.cat([p.iterations for p in parts]),
        residual=torch.cat([p.residual for p in parts]),
        history=torch.cat([p.history for p in parts], dim=1),
    )


@functools.cache
def _compiled_mesh() -> tuple[Any, ...]:
    from .compiled_newton import mesh_arrays

    return mesh_arrays(_model())


def _solve_compiled(chunks: Sequence[Tensor], tol: float, max_iter: int) -> NewtonResult:
    from .compiled_newton import newton_designs

    constants = (REST_EDGE_LENGTH, SHEAR_MODULUS, BULK_MODULUS, *_compiled_mesh())
    parts = []
    for chunk in chunks:  # the kinematic guess is batched tensor work: a chunk at a time
        with torch.no_grad():
            q0 = kinematic_guess(chunk)
        theta, q0 = (np.ascontiguousarray(t.detach().numpy()) for t in (chunk, q0))
        arrays = newton_designs(theta, q0, float(tol), int(max_iter), *constants)
        parts.append([torch.from_numpy(a) for a in arrays])
    q, converged, iterations, residual, history = (
        torch.cat(p, dim=1 if k == 4 else 0) for k, p in enumerate(zip(*parts, strict=True))
    )
    return NewtonResult(q=q, converged=converged, iterations=iterations, residual=residual, history=history)


def _as_designs(theta: np.ndarray | Tensor) -> Tensor:
    if not isinstance(theta, Tensor):
        theta = torch.as_tensor(np.asarray(theta, dtype=np.float64))
    if theta.ndim != 2 or theta.shape[1] != N_CONTROLS:
        raise ValueError(f"theta must have shape (n, {N_CONTROLS}), got {tuple(theta.shape)}")
    theta = theta.detach().to(_DTYPE)
    if not torch.isfinite(theta).all():
        raise ValueError("theta contains NaN or infinite values")
    return theta


# ---- public solver API --------------------------------------------------------------------------
@dataclass(frozen=True)
class SolveResult:
    """Realizations of ``n`` designs.

    Attributes:
        u: deformed vertex positions (not displacements), ``(n, 103, 2)`` float64, in mesh vertex
            order; rows of NaN where the solve failed.
        converged: ``(n,)`` bool.
        iterations: Newton steps taken, ``(n,)`` int.
        residual: ``max |dE/dq|`` at the last iterate, ``(n,)`` float.
    """

    u: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray

    @property
    def n_failed(self) -> int:
        return int((~self.converged).sum())


def solve(
    theta: np.ndarray,
    *,
    tol: float = DEFAULT_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    batch_size: int = DEFAULT_BATCH_SIZE,
    solver: str = "pytorch",
) -> SolveResult:
    """Simulate designs: static equilibria of the robot for given stretch ratios.

    Args:
        theta: stretch ratios, ``(n, 40)``: left side top edge down, then right side.
        tol: convergence threshold on ``max |dE/dq|``.
        max_iter: maximum number of Newton steps per design.
        batch_size: designs solved together.
        solver: ``"pytorch"``, :func:`newton` on batches of tensors, whose numbers the committed
            results were made with; or ``"compiled"``, the same algorithm compiled with numba
            (:mod:`.compiled_newton`): the same realizations to 1e-10, several times faster, but
            not bit for bit (a long optimization downstream can amplify the last digits).

    Returns:
        The :class:`SolveResult`; failed samples are NaN rows, never unconverged states.

    Raises:
        ValueError: if ``theta`` has the wrong shape or non-finite entries.
    """
    theta_t = _as_designs(theta)
    with torch.no_grad():
        solution = _solve_designs(theta_t, tol, max_iter, batch_size, solver)
        u = positions(solution.q, theta_t)
        u[~solution.converged] = torch.nan
    return SolveResult(
        u=u.numpy(),
        converged=solution.converged.numpy(),
        iterations=solution.iterations.numpy(),
        residual=solution.residual.numpy(),
    )


# ---- derivatives of the realization -------------------------------------------------------------
@dataclass(frozen=True)
class _Linearization:
    """The implicit-function data at converged equilibria (all float64)."""

    factor: Tensor  # (n, 160, 160) Cholesky factor of d2E/dq2
    design_block: Tensor  # (n, 160, 40) dg/dtheta
    d_alpha: Tensor  # (n, 2, 20, 2) dp/dalpha
    d_length: Tensor  # (n, 2, 20, 2) dp/ds = e(alpha)


def _linearize(q: Tensor, theta: Tensor, batch_size: int) -> _Linearization:
    """Linearize at converged (hence positive definite) minima ``q``, in batches."""
    factors, design_blocks = [], []
    for q_part, theta_part in zip(q.split(batch_size), theta.split(batch_size), strict=True):
        _, hess, design_block = _reduced_system(q_part, theta_part, design_block=True)
        factors.append(torch.linalg.cholesky(hess))
        design_blocks.append(design_block)
    n_q = q.shape[1]
    factor = torch.cat(factors) if factors else q.new_zeros(0, n_q, n_q)
    design_block = torch.cat(design_blocks) if design_blocks else q.new_zeros(0, n_q, N_CONTROLS)
    direction, normal = _directions(q[:, :N_CONTROLS].reshape(len(q), N_SIDES, N_ROWS))
    return _Linearization(factor, design_block, _edge_lengths(theta)[..., None] * normal, direction)


def _pull_back(u_bar: Tensor, lin: _Linearization) -> tuple[Tensor, Tensor]:
    """``(Q^T u_bar (n, 160), (dx/dtheta)^T u_bar (n, 40))`` for ``u_bar (n, 103, 2)``."""
    model = _model()
    n = u_bar.shape[0]
    chain_bar = u_bar[:, model.chain_vertices].cumsum(2)  # (n, 2, 20, 2)
    alpha_bar = (lin.d_alpha * chain_bar).sum(-1).reshape(n, N_CONTROLS)
    q_bar = torch.cat([alpha_bar, u_bar[:, model.interior].reshape(n, model.n_interior_dofs)], 1)
    theta_bar = REST_EDGE_LENGTH * (lin.d_length * chain_bar).sum(-1).flatten(1)
    return q_bar, theta_bar


def _push_forward(dq: Tensor, dtheta: Tensor, lin: _Linearization) -> Tensor:
    """Tangent map ``Q dq + (dx/dtheta) dtheta``, ``(n, 103, 2, p)``.

    ``dq`` is ``(n, 160, p)`` and ``dtheta`` is ``(n, 40, p)``.
    """
    model = _model()
    n, p = dq.shape[0], dq.shape[-1]
    d_alpha = dq[:, :N_CONTROLS].reshape(n, N_SIDES, N_ROWS, 1, p)
    d_length = REST_EDGE_LENGTH * dtheta.reshape(n, N_SIDES, N_ROWS, 1, p)
    d_edge = lin.d_alpha[..., None] * d_alpha + lin.d_length[..., None] * d_length
    d_chain = d_edge.flip(2).cumsum(2).flip(2).reshape(n, N_CONTROLS, 2, p)
    d_interior = dq[:, N_CONTROLS:].reshape(n, model.interior.numel(), 2, p)
    d_clamped = dq.new_zeros(n, model.clamped.numel(), 2, p)
    return torch.cat([d_chain, d_interior, d_clamped], dim=1)[:, model.to_vertex_order]


def sensitivities(
    theta: np.ndarray,
    *,
    tol: float = DEFAULT_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    batch_size: int = DEFAULT_BATCH_SIZE,
) -> np.ndarray:
    """Exact Jacobians du/dtheta of the realizations by the implicit-function theorem.

    Args:
        theta: stretch ratios, ``(n, 40)``.
        tol, max_iter, batch_size: as in :func:`solve`.

    Returns:
        ``du_{v,a}/dtheta_k``, ``(n, 103, 2, 40)``; NaN for designs whose solve failed.
    """
    theta_t = _as_designs(theta)
    n_vertices = _model().rest.shape[0]
    jacobian = torch.full((len(theta_t), n_vertices, 2, N_CONTROLS), torch.nan, dtype=_DTYPE)
    with torch.no_grad():
        solution = _solve_designs(theta_t, tol, max_iter, batch_size)
        for index in solution.converged.nonzero().squeeze(1).split(batch_size):
            lin = _linearize(solution.q[index], theta_t[index], batch_size)
            dq = -_cholesky_solve(lin.factor, lin.design_block)  # (b, 160, 40)
            eye = torch.eye(N_CONTROLS, dtype=_DTYPE).expand(len(index), -1, -1)
            jacobian[index] = _push_forward(dq, eye, lin)
    return jacobian.numpy()


class SoftRobotSolve(torch.autograd.Function):
    """Realizations u(theta) with an exact adjoint backward (vector-Jacobian product).

    ``forward(theta (n, 40) float64, tol, max_iter, batch_size) -> u (n, 103, 2)`` runs the Newton
    solver and keeps the Cholesky factor of the Hessian at each equilibrium; ``backward`` costs one
    pair of triangular solves. Rows of failed solves are NaN in both directions.
    """

    @staticmethod
    def forward(ctx, theta: Tensor, tol: float, max_iter: int, batch_size: int) -> Tensor:
        theta_t = _as_designs(theta)
        solution = _solve_designs(theta_t, tol, max_iter, batch_size)
        u = positions(solution.q, theta_t)
        u[~solution.converged] = torch.nan
        ok = solution.converged.nonzero().squeeze(1)
        lin = _linearize(solution.q[ok], theta_t[ok], batch_size)
        ctx.save_for_backward(ok, lin.factor, lin.design_block, lin.d_alpha, lin.d_length)
        ctx.n_designs = len(theta_t)
        return u

    @staticmethod
    @once_differentiable
    def backward(ctx, u_bar: Tensor) -> tuple[Tensor, None, None, None]:
        ok, factor, design_block, d_alpha, d_length = ctx.saved_tensors
        lin = _Linearization(factor, design_block, d_alpha, d_length)
        q_bar, theta_bar = _pull_back(u_bar[ok].to(_DTYPE), lin)
        adjoint = _cholesky_solve(factor, q_bar.unsqueeze(-1))  # H lam = Q^T u_bar
        theta_bar = theta_bar - (design_block.mT @ adjoint).squeeze(-1)
        grad = torch.full((ctx.n_designs, N_CONTROLS), torch.nan, dtype=_DTYPE)
        grad[ok] = theta_bar
        return grad, None, None, None


def simulate_torch(
    theta: Tensor,
    *,
    tol: float = DEFAULT_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    batch_size: int = DEFAULT_BATCH_SIZE,
) -> Tensor:
    """Differentiable true simulator: vertex positions of the equilibria of designs ``theta``.

    Args:
        theta: stretch ratios, ``(n, 40)`` float64 (other float dtypes are cast).
        tol, max_iter, batch_size: as in :func:`solve`.

    Returns:
        ``u``, ``(n, 103, 2)`` float64; NaN rows (and NaN gradients) for failed solves.
    """
    return SoftRobotSolve.apply(theta.to(_DTYPE), tol, max_iter, batch_size)

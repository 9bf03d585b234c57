"""Verification of the soft robot's true simulator: mesh, physics, Newton, adjoint."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
import torch

from amorsyn.problems.soft_robot import fem
from amorsyn.problems.soft_robot.mesh import make_mesh

MESH = make_mesh()
LEFT, RIGHT = slice(0, 20), slice(20, 40)


def _sides(left: float, right: float) -> np.ndarray:
    return np.concatenate([np.full(20, left), np.full(20, right)])[None]


def _random_designs(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.8, 1.2, (n, 40))


def _mirror_permutation() -> np.ndarray:
    """Vertex index of each vertex's mirror image under x -> 0.5 - x."""
    mirrored = MESH.vertices * [-1, 1] + [0.5, 0]
    distance = np.linalg.norm(mirrored[:, None] - MESH.vertices[None], axis=-1)
    return distance.argmin(axis=1)


# ---- mesh ---------------------------------------------------------------------------------------
def test_mesh_counts_and_vertex_order():
    assert MESH.vertices.shape == (103, 2) and MESH.triangles.shape == (160, 3)
    for r in range(21):
        for c in range(3):
            np.testing.assert_allclose(MESH.vertices[3 * r + c], (0.25 * c, 0.5 * r))
    for r in range(20):
        for c in range(2):
            centre = (0.125 + 0.25 * c, 0.25 + 0.5 * r)
            np.testing.assert_allclose(MESH.vertices[63 + 2 * r + c], centre)
    np.testing.assert_allclose(MESH.vertices[MESH.top_midpoint], (0.25, 10.0))
    np.testing.assert_allclose(MESH.vertices[MESH.bottom_midpoint], (0.25, 0.0))
    assert MESH.top_midpoint == 61 and MESH.bottom_midpoint == 1
    np.testing.assert_array_equal(MESH.clamped, [0, 1, 2])
    assert make_mesh() is MESH and not MESH.vertices.flags.writeable


def test_triangles_cover_the_rectangle_counter_clockwise():
    a, b, c = (MESH.vertices[MESH.triangles[:, i]] for i in range(3))
    (ux, uy), (vx, vy) = (b - a).T, (c - a).T
    signed_area = 0.5 * (ux * vy - uy * vx)
    np.testing.assert_allclose(signed_area, 1 / 32)
    assert len({tuple(sorted(t)) for t in MESH.triangles}) == 160
    # every triangle has exactly one cell centre among its vertices
    np.testing.assert_array_equal((MESH.triangles >= 63).sum(axis=1), 1)


def test_side_edges_run_from_the_top_down():
    for edges, x in ((MESH.left_edges, 0.0), (MESH.right_edges, 0.5)):
        lower, upper = MESH.vertices[edges[:, 0]], MESH.vertices[edges[:, 1]]
        np.testing.assert_allclose(lower[:, 0], x)
        np.testing.assert_allclose(upper[:, 0], x)
        np.testing.assert_allclose(upper[:, 1], 10.0 - 0.5 * np.arange(20))
        np.testing.assert_allclose(upper[:, 1] - lower[:, 1], 0.5)
    np.testing.assert_array_equal(MESH.left_edges[[0, -1]], [[57, 60], [0, 3]])
    np.testing.assert_array_equal(MESH.right_edges[[0, -1]], [[59, 62], [2, 5]])


# ---- physics ------------------------------------------------------------------------------------
def test_unit_stretch_leaves_the_robot_at_rest():
    result = fem.solve(np.ones((1, 40)))
    assert result.converged.all()
    np.testing.assert_allclose(result.u[0], MESH.vertices, atol=1e-12)


def test_uniform_bending_matches_the_authors_fenics_answer():
    result = fem.solve(_sides(0.9, 1.1))
    displacement = result.u[0, MESH.top_midpoint] - MESH.vertices[MESH.top_midpoint]
    np.testing.assert_allclose(displacement, (-4.1824, -11.8863), atol=1e-3)


def test_edge_lengths_are_the_controls_and_the_bottom_is_clamped():
    theta = _random_designs(4)
    u = fem.solve(theta).u
    for edges, side in ((MESH.left_edges, LEFT), (MESH.right_edges, RIGHT)):
        length = np.linalg.norm(u[:, edges[:, 1]] - u[:, edges[:, 0]], axis=-1)
        np.testing.assert_allclose(length, 0.5 * theta[:, side], rtol=1e-13)
    for sample in u:
        np.testing.assert_array_equal(sample[MESH.clamped], MESH.vertices[MESH.clamped])


def test_swapping_the_sides_mirrors_the_robot():
    theta = _random_designs(3, seed=1)
    swapped = np.concatenate([theta[:, RIGHT], theta[:, LEFT]], axis=1)
    u, u_swapped = fem.solve(theta).u, fem.solve(swapped).u
    mirrored = u * [-1, 1] + [0.5, 0]
    np.testing.assert_allclose(u_swapped[:, _mirror_permutation()], mirrored, atol=1e-9)


def test_equilibrium_residual_is_at_roundoff():
    theta = _random_designs(4, seed=2)
    result = fem.solve(theta)
    theta_t = torch.tensor(theta)
    q = fem.coordinates(torch.tensor(result.u)).requires_grad_()
    energy = fem.total_energy(fem.positions(q, theta_t)).sum()
    (grad,) = torch.autograd.grad(energy, q)  # independent of the hand-derived gradient
    forces, _ = fem.element_forces_and_stiffness(torch.tensor(result.u))
    assert grad.abs().max() < 1e-10
    assert grad.abs().max() / forces.abs().max() < 1e-11
    assert (result.residual < 1e-10).all()


def test_hand_derived_gradient_and_hessian_match_autograd():
    theta = torch.tensor(_random_designs(1, seed=3))
    q = fem.kinematic_guess(theta)  # away from equilibrium, so every term matters
    grad, hess = fem.reduced_gradient_and_hessian(q, theta)
    mixed = fem.reduced_mixed_derivative(q, theta)

    def energy(q_flat, theta_flat):
        return fem.total_energy(fem.positions(q_flat[None], theta_flat[None]))[0]

    energy_gradient = torch.func.grad(energy)  # reverse mode only: jacrev over grad below
    tight = {"rtol": 1e-10, "atol": 1e-10}
    torch.testing.assert_close(grad[0], energy_gradient(q[0], theta[0]), **tight)
    torch.testing.assert_close(hess[0], torch.func.jacrev(energy_gradient)(q[0], theta[0]), **tight)
    auto_mixed = torch.func.jacrev(energy_gradient, argnums=1)(q[0], theta[0])
    torch.testing.assert_close(mixed[0], auto_mixed, **tight)


def test_element_energy_force_and_stiffness_match_scikit_fem():
    skfem = pytest.importorskip("skfem")
    from skfem.helpers import ddot, det, grad, inv, mul, trace, transpose

    mu, kappa = fem.SHEAR_MODULUS, fem.BULK_MODULUS

    def kinematics(w):
        F = grad(w["disp"]) + np.eye(2)[:, :, None, None]
        return F, det(F), transpose(inv(F)), ddot(F, F) + 1.0

    @skfem.Functional
    def energy(w):
        F, J, _, I1 = kinematics(w)
        return mu / 2 * (J ** (-2 / 3) * I1 - 3) + kappa / 2 * (J - 1) ** 2

    @skfem.LinearForm
    def residual(v, w):
        # the classical tensor form of P, independent of the code's vec(F) derivation
        F, J, F_inv_T, I1 = kinematics(w)
        P = mu * J ** (-2 / 3) * (F - I1 / 3 * F_inv_T) + kappa * (J - 1) * J * F_inv_T
        return ddot(P, grad(v))

    @skfem.BilinearForm
    def tangent(u, v, w):
        F, J, F_inv_T, I1 = kinematics(w)
        G = grad(u)
        dJ = J * trace(mul(transpose(F_inv_T), G))
        dF_inv_T = -mul(mul(F_inv_T, transpose(G)), F_inv_T)
        h = J ** (-2 / 3)
        dP = mu * (
            -2 / 3 * h / J * dJ * (F - I1 / 3 * F_inv_T) + h * (G - 2 * ddot(F, G) / 3 * F_inv_T - I1 / 3 * dF_inv_T)
        ) + kappa * ((2 * J - 1) * dJ * F_inv_T + (J - 1) * J * dF_inv_T)
        return ddot(dP, grad(v))

    theta = torch.tensor(_random_designs(1, seed=4))
    x = fem.positions(fem.kinematic_guess(theta), theta)  # deformed, not in equilibrium
    mesh = skfem.MeshTri(MESH.vertices.T.copy(), MESH.triangles.T.copy())
    basis = skfem.Basis(mesh, skfem.ElementVector(skfem.ElementTriP1()), intorder=1)
    dofs = basis.nodal_dofs  # (2, 103): global dof of (component, vertex)
    displacement = np.zeros(basis.N)
    displacement[dofs.T] = (x[0] - torch.tensor(MESH.vertices)).numpy()
    state = basis.interpolate(displacement)
    sk_energy = skfem.asm(energy, basis, disp=state)
    sk_force = skfem.asm(residual, basis, disp=state)
    sk_stiffness = skfem.asm(tangent, basis, disp=state).toarray()

    forces, stiffness = fem.element_forces_and_stiffness(x)
    element_dofs = dofs.T[MESH.triangles].reshape(160, 6)  # local dof 2i + c
    force = np.zeros(basis.N)
    np.add.at(force, element_dofs, forces[0].numpy())
    K = np.zeros((basis.N, basis.N))
    np.add.at(K, (element_dofs[:, :, None], element_dofs[:, None, :]), stiffness[0].numpy())

    np.testing.assert_allclose(fem.total_energy(x)[0].item(), sk_energy, rtol=1e-12)
    np.testing.assert_allclose(force, sk_force, atol=1e-11 * np.abs(sk_force).max())
    np.testing.assert_allclose(K, sk_stiffness, atol=1e-11 * np.abs(sk_stiffness).max())


# ---- Newton -------------------------------------------------------------------------------------
def test_newton_converges_quadratically():
    theta = torch.tensor(_random_designs(8, seed=5))
    result = fem.newton(theta, fem.kinematic_guess(theta))
    assert result.converged.all()
    checked = 0
    for history in result.history.T.numpy():
        history = history[np.isfinite(history)]
        for before, after in pairwise(history):
            if before < 1e-2 and after > 1e-11:  # in the quadratic basin, above roundoff
                assert after < 10 * before**2
                checked += 1
    assert checked >= 8


def test_batching_does_not_change_the_result():
    theta = _random_designs(5, seed=6)
    together = fem.solve(theta, batch_size=5)
    one_by_one = fem.solve(theta, batch_size=1)
    np.testing.assert_allclose(together.u, one_by_one.u, atol=1e-10)
    np.testing.assert_array_equal(together.iterations, one_by_one.iterations)


def test_failures_are_reported_as_nan_rows():
    theta = np.concatenate([_random_designs(1, seed=7), np.zeros((1, 40))])  # zero-length edges
    result = fem.solve(theta)
    np.testing.assert_array_equal(result.converged, [True, False])
    assert np.isfinite(result.u[0]).all() and np.isnan(result.u[1]).all()
    assert result.n_failed == 1

    starved = fem.solve(_random_designs(2, seed=8), max_iter=1)
    assert not starved.converged.any() and np.isnan(starved.u).all()

    jacobian = fem.sensitivities(theta)
    assert np.isfinite(jacobian[0]).all() and np.isnan(jacobian[1]).all()
    theta_t = torch.tensor(theta, requires_grad=True)
    fem.simulate_torch(theta_t).nan_to_num().sum().backward()
    assert torch.isfinite(theta_t.grad[0]).all() and torch.isnan(theta_t.grad[1]).all()


def test_bad_designs_raise():
    with pytest.raises(ValueError, match="shape"):
        fem.solve(np.ones((2, 39)))
    with pytest.raises(ValueError, match="NaN"):
        fem.solve(np.full((1, 40), np.nan))


# ---- derivatives --------------------------------------------------------------------------------
FD_STEP = 1e-5


def _central_difference(theta: np.ndarray, direction: np.ndarray) -> np.ndarray:
    result = fem.solve(np.concatenate([theta + FD_STEP * direction, theta - FD_STEP * direction]))
    assert result.converged.all()
    return (result.u[0] - result.u[1]) / (2 * FD_STEP)


def test_sensitivities_match_finite_differences():
    theta = _random_designs(1, seed=9)
    jacobian = fem.sensitivities(theta)[0]  # (103, 2, 40)
    rng = np.random.default_rng(9)
    directions = [np.eye(40)[k] for k in (0, 19, 20, 39)] + [rng.normal(size=40)]
    for direction in directions:
        expected = _central_difference(theta, direction[None])
        actual = jacobian @ direction
        np.testing.assert_allclose(actual, expected, atol=1e-8 * np.abs(expected).max())


def test_simulate_torch_backward_matches_finite_differences_and_the_jacobian():
    theta = _random_designs(2, seed=10)
    rng = np.random.default_rng(10)
    u_bar = torch.tensor(rng.normal(size=(2, 103, 2)))
    theta_t = torch.tensor(theta, requires_grad=True)
    (fem.simulate_torch(theta_t) * u_bar).sum().backward()

    jacobian = fem.sensitivities(theta)
    expected = np.einsum("nvak,nva->nk", jacobian, u_bar.numpy())
    np.testing.assert_allclose(theta_t.grad.numpy(), expected, rtol=1e-10, atol=1e-10)

    direction = rng.normal(size=40)
    directional = _central_difference(theta[:1], direction[None])
    np.testing.assert_allclose(theta_t.grad[0].numpy() @ direction, (directional * u_bar[0].numpy()).sum(), rtol=1e-7)


def test_simulate_torch_forward_equals_solve():
    theta = _random_designs(2, seed=11)
    u = fem.simulate_torch(torch.tensor(theta))
    np.testing.assert_array_equal(u.numpy(), fem.solve(theta).u)

"""The compiled Newton solver of the soft robot against the PyTorch one it replaces: the same
gradient and Hessian, the same Newton step through the static condensation, the same positive
definiteness verdict, and the same realizations to 1e-10 with the same iteration counts."""

import numpy as np
import pytest
import torch

from amorsyn.problems.soft_robot import compiled_newton as cn
from amorsyn.problems.soft_robot import fem


def compiled_system(q: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    triangles, areas, gradients, kind, index, chain, anchors, rest, _ = fem._compiled_mesh()
    interior = np.empty((len(q) - fem.N_CONTROLS) // 2, dtype=np.int64)
    interior[index[kind == 1]] = np.flatnonzero(kind == 1)
    lengths = fem.REST_EDGE_LENGTH * theta
    x = np.empty((len(kind), 2))
    cn._positions(q, lengths, kind, chain, anchors, rest, interior, x)
    n_chain, n_interior = 2 * fem.N_CONTROLS, len(q) - fem.N_CONTROLS
    f_c, f_i = np.empty(n_chain), np.empty(n_interior)
    K_cc, K_ci, K_ii = np.empty((n_chain, n_chain)), np.empty((n_chain, n_interior)), np.empty((n_interior,) * 2)
    cn._assemble(
        x, triangles, areas, gradients, kind, index, fem.SHEAR_MODULUS, fem.BULK_MODULUS, f_c, f_i, K_cc, K_ci, K_ii
    )
    grad, H = np.empty(len(q)), np.empty((len(q), len(q)))
    cn._reduce(q, lengths, *chain.shape, f_c, f_i, K_cc, K_ci, K_ii, grad, H)
    return grad, H


def states(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Designs and states along the way to their equilibria (starts, after 1 and 3 Newton steps)."""
    theta = torch.as_tensor(np.random.default_rng(seed).uniform(0.7, 1.3, (n, fem.N_CONTROLS)))
    q0 = fem.kinematic_guess(theta)
    qs = [q0, fem.newton(theta, q0, max_iter=1).q, fem.newton(theta, q0, max_iter=3).q]
    return theta.repeat(3, 1), torch.cat(qs)


def test_gradient_and_hessian_are_the_reduced_system_s():
    theta, q = states(4)
    grad_ref, hess_ref, _ = fem._reduced_system(q, theta)
    for k in range(len(q)):
        grad, H = compiled_system(q[k].numpy().copy(), theta[k].numpy())
        # forces of order 10 cancel at equilibrium: their roundoff is the scale of the gradient's
        np.testing.assert_allclose(grad, grad_ref[k].numpy(), rtol=0, atol=1e-11)
        np.testing.assert_allclose(H, hess_ref[k].numpy(), rtol=0, atol=1e-12 * np.abs(hess_ref[k].numpy()).max())


def test_the_centres_couple_only_to_their_own_cell():
    theta, q = states(2)
    _, H, _ = fem._reduced_system(q, theta)
    n_keep = fem.N_CONTROLS + 2 * fem._model().middle.numel()
    centres = H[:, n_keep:, n_keep:].reshape(len(q), 40, 2, 40, 2).clone()
    own = torch.arange(40)
    assert centres[:, own, :, own, :].abs().amax() > 1  # the 2 x 2 blocks carry stiffness
    centres[:, own, :, own, :] = 0
    assert centres.abs().amax() == 0  # and nothing couples two centres


@pytest.mark.parametrize("tau", [0.0, 1e-3])
def test_the_condensed_step_and_definiteness_are_the_dense_ones(tau):
    theta, q = states(6, seed=1)
    _, hess, _ = fem._reduced_system(q, theta)
    grad = torch.as_tensor(np.random.default_rng(2).normal(size=q.shape))
    n_q = q.shape[1]
    n_keep = fem.N_CONTROLS + 2 * fem._model().middle.numel()
    order = np.r_[np.arange(fem.N_CONTROLS, n_keep), np.arange(fem.N_CONTROLS)]
    verdicts = []
    for k in range(len(q)):
        H = hess[k].numpy().copy()
        D_inv, S, L = np.empty(((n_q - n_keep) // 2, 2, 2)), np.empty((n_keep, n_keep)), np.zeros((n_keep, n_keep))
        first = np.empty(n_keep, dtype=np.int64)
        shifted = torch.as_tensor(H) + tau * torch.eye(n_q, dtype=torch.float64)
        factor, info = torch.linalg.cholesky_ex(shifted)
        ok = cn._factor(H, tau, n_keep, order, D_inv, S, L, first)
        assert ok == (info.item() == 0)
        verdicts.append(ok)
        if ok:
            step = np.empty(n_q)
            cn._solve(H, grad[k].numpy(), n_keep, order, D_inv, L, first, step)
            dense = -torch.cholesky_solve(grad[k, :, None], factor)[:, 0].numpy()
            np.testing.assert_allclose(step, dense, rtol=0, atol=1e-10 * np.abs(dense).max())
    if tau == 0.0:
        assert True in verdicts and False in verdicts  # both verdicts were exercised (the starts are indefinite)


@pytest.mark.parametrize(("low", "high"), [(0.8, 1.2), (0.3, 1.7)])
def test_realizations_are_the_reference_solver_s_to_1e_10(low, high):
    theta = np.random.default_rng(3).uniform(low, high, (48, fem.N_CONTROLS))
    compiled = fem.solve(theta, solver="compiled")
    reference = fem.solve(theta)
    np.testing.assert_array_equal(compiled.converged, reference.converged)
    assert compiled.converged.mean() > 0.5
    np.testing.assert_allclose(compiled.u, reference.u, rtol=0, atol=1e-10)  # NaN rows in the same places
    assert (compiled.iterations == reference.iterations).mean() >= 0.95
    assert (compiled.residual[compiled.converged] < fem.DEFAULT_TOL).all()


def test_an_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="solver must be one of pytorch, compiled"):
        fem.solve(np.ones((1, fem.N_CONTROLS)), solver="fast")


@pytest.mark.parametrize("max_iter", [0, 1, 3])
def test_a_newton_stopped_early_stops_where_the_reference_does(max_iter):
    theta = np.random.default_rng(6).uniform(0.8, 1.2, (8, fem.N_CONTROLS))
    compiled, reference = fem.solve(theta, solver="compiled", max_iter=max_iter), fem.solve(theta, max_iter=max_iter)
    np.testing.assert_array_equal(compiled.converged, reference.converged)
    np.testing.assert_array_equal(compiled.iterations, reference.iterations)
    np.testing.assert_allclose(compiled.residual, reference.residual, rtol=1e-6)


def test_no_designs_is_an_empty_answer():
    result = fem.solve(np.zeros((0, fem.N_CONTROLS)), solver="compiled")
    assert result.u.shape == (0, 103, 2) and result.converged.shape == (0,)

"""Beams2D's finite-element solve for many designs on one grid: EngiBench's stiffness matrix, assembled
and factorized without rebuilding its structure each time.

EngiBench's ``calc_sensitivity`` builds the sparse matrix from triplets, converts and slices it, and
factorizes it from scratch (about 54 ms a design here). The matrix's pattern depends on the grid
alone, so this solver keeps it: the element stiffnesses are summed into the stored pattern by one
``bincount``, CHOLMOD's symbolic factorization (its ordering) is made once, and each design pays a
supernodal numeric factorization and a solve (about 9 ms). Same matrix, same load, same
compliance expression: the tests hold it to EngiBench's compliance within 1e-10 relative. The judge
stays EngiBench's own ``simulate`` (:mod:`.beams2d_fem`); this solver serves training and polishing,
where each call still counts as one true simulation.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


class Beams2DSolver:
    """Compliance and its adjoint sensitivity of SIMP densities on an ``nelx`` x ``nely`` grid,
    EngiBench's flat (column-major) element order, under the unit load at ``forcedist``."""

    def __init__(self, nelx: int, nely: int, penal: float = 3.0):
        import cvxopt
        import cvxopt.cholmod
        from engibench.problems.beams2d.backend import State

        self._cvxopt, self._cholmod = cvxopt, cvxopt.cholmod
        self.nelx, self.nely, self.penal = int(nelx), int(nely), float(penal)
        st = State.new(self.nelx, self.nely, 1.0, 0.0)  # rmin 1: the filter is not used here
        self.state = st
        self.free = st.free
        reduced = -np.ones(st.ndof, dtype=np.int64)
        reduced[st.free] = np.arange(len(st.free))
        rows, cols = reduced[st.iK.astype(np.int64)], reduced[st.jK.astype(np.int64)]
        keep = (rows >= 0) & (cols >= 0) & (rows >= cols)  # CHOLMOD reads the lower triangle
        n = len(st.free)
        unique, self._slot = np.unique(cols[keep] * n + rows[keep], return_inverse=True)
        entries = np.flatnonzero(keep)  # EngiBench's triplet order: element-major, 64 entries each
        self._element, self._ke = entries // 64, st.KE.flatten()[entries % 64]
        self._nnz = len(unique)
        values = np.ones(self._nnz)
        self._matrix = cvxopt.spmatrix(values, (unique % n).astype(int), (unique // n).astype(int), (n, n))
        saved = dict(cvxopt.cholmod.options)
        cvxopt.cholmod.options["supernodal"] = 2
        try:
            self._factor = cvxopt.cholmod.symbolic(self._matrix)
        finally:
            cvxopt.cholmod.options.clear()
            cvxopt.cholmod.options.update(saved)

    def load(self, forcedist: float) -> np.ndarray:
        """The load vector on the free degrees of freedom, where ``State.new`` puts it."""
        f = np.zeros(self.state.ndof)
        f[int(1 + (2 * forcedist * self.nelx) * (self.nely + 1))] = -1.0
        return f[self.free]

    def solve(self, x: np.ndarray, forcedist: float) -> tuple[float, np.ndarray]:
        """(compliance, ce) of flat densities ``x`` (EngiBench's order), ce_e = u_e^T K_e u_e."""
        st = self.state
        stiffness = st.Emin + x**self.penal * (st.Emax - st.Emin)
        values = np.bincount(self._slot, weights=self._ke * stiffness[self._element], minlength=self._nnz)
        self._matrix.V = self._cvxopt.matrix(values)
        self._cholmod.numeric(self._matrix, self._factor)
        rhs = self._cvxopt.matrix(self.load(forcedist))
        self._cholmod.solve(self._factor, rhs)
        u = np.zeros(st.ndof)
        u[self.free] = np.asarray(rhs)[:, 0]
        ue = u[st.edofMat]
        ce = (ue @ st.KE * ue).sum(1)
        return float((stiffness * ce).sum()), ce

    def compliance_and_gradient(self, x: np.ndarray, forcedist: float) -> tuple[float, np.ndarray]:
        """The compliance of flat densities ``x`` and dc/dx = -p x^(p-1) (E_max - E_min) ce."""
        c, ce = self.solve(x, forcedist)
        st = self.state
        return c, -self.penal * x ** (self.penal - 1) * (st.Emax - st.Emin) * ce


@lru_cache(maxsize=2)
def solver(nelx: int, nely: int, penal: float = 3.0) -> Beams2DSolver:
    """One solver per grid and process (its pattern and ordering take a fraction of a second)."""
    return Beams2DSolver(nelx, nely, penal)

"""Beams2D's compliance and its exact gradient, through EngiBench's own finite-element solve.

EngiBench's ``simulate`` rebuilds its optimizer's density filter (a Python loop over every element
pair within ``rmin``) whenever the engine was reset, which the adapter must do
before each design; the compliance never reads that filter. Here the same backend solve
(``calc_sensitivity``: assembly and a CHOLMOD solve) runs against a state built once per load
position, with the filter of radius 1 (one entry per element), so each compliance is EngiBench's
to the last bit (the tests compare them) at the cost of the solve alone.

The gradient is the adjoint one SIMP compliance allows without a second solve (the problem is
self-adjoint): dc/dx_e = -p x_e^(p-1) (E_max - E_min) u_e^T K_e u_e, the sensitivity EngiBench's
optimizer itself uses.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from torch import Tensor


@lru_cache(maxsize=4)
def _grid_state(nelx: int, nely: int) -> Any:
    from engibench.problems.beams2d.backend import State

    return State.new(nelx, nely, 1.0, 0.0)  # rmin 1: a one-entry filter, unused by the solve


def _load_state(nelx: int, nely: int, forcedist: float) -> Any:
    """The grid's state with the unit downward load where ``State.new`` puts it for ``forcedist``
    (its own expression; the tests check every compliance against EngiBench's ``simulate``)."""
    st = _grid_state(nelx, nely)
    f = np.zeros_like(st.f)
    f[int(1 + (2 * forcedist * nelx) * (nely + 1)), 0] = -1
    return dataclasses.replace(st, f=f, u=np.zeros_like(st.u))


def compliance_and_gradient(design: np.ndarray, forcedist: float, config: Any) -> tuple[float, np.ndarray]:
    """EngiBench's compliance of one design image ``(nely, nelx)`` under a load at ``forcedist``,
    and its gradient in the image's shape. ``config``: the engine's ``simulate_config``."""
    from engibench.problems.beams2d.backend import calc_sensitivity, design_to_image, image_to_design

    cfg = dataclasses.asdict(config)
    st = _load_state(int(cfg["nelx"]), int(cfg["nely"]), float(forcedist))
    x = image_to_design(np.asarray(design, dtype=np.float64))
    ce = calc_sensitivity(x, st=st, cfg=cfg)
    penal, stiff = float(cfg["penal"]), st.Emax - st.Emin
    c = ((st.Emin + x**penal * stiff) * ce).sum()  # EngiBench's simulate, term for term
    dc = -penal * x ** (penal - 1) * stiff * ce
    return float(c), design_to_image(dc, int(cfg["nelx"]), int(cfg["nely"]))


def fast_compliance_and_gradient(design: np.ndarray, forcedist: float, config: Any) -> tuple[float, np.ndarray]:
    """:func:`compliance_and_gradient` through :class:`.beams2d_solver.Beams2DSolver` (the same
    matrix with its pattern and ordering kept: equal to 1e-10 relative, about 6x faster)."""
    from engibench.problems.beams2d.backend import design_to_image, image_to_design

    from .beams2d_solver import solver

    nelx, nely = int(config.nelx), int(config.nely)
    c, dc = solver(nelx, nely, float(config.penal)).compliance_and_gradient(
        image_to_design(np.asarray(design, dtype=np.float64)), float(forcedist)
    )
    return c, design_to_image(dc, nelx, nely)


class _Compliance(torch.autograd.Function):
    """``(n, nely, nelx)`` designs in [0, 1] and ``(n,)`` load positions -> compliances ``(n, 1)``."""

    @staticmethod
    def forward(ctx: Any, theta: Tensor, forcedist: Tensor, config: Any) -> Tensor:
        designs = theta.detach().cpu().numpy().astype(np.float64)
        out, grads = np.empty(len(designs)), np.empty_like(designs)
        for i, (d, f) in enumerate(zip(designs, forcedist.detach().cpu().numpy(), strict=True)):
            out[i], grads[i] = fast_compliance_and_gradient(d, float(f), config)
        ctx.save_for_backward(torch.as_tensor(grads, dtype=theta.dtype, device=theta.device))
        return torch.as_tensor(out, dtype=theta.dtype, device=theta.device)[:, None]

    @staticmethod
    def backward(ctx: Any, grad_out: Tensor) -> tuple[Tensor, None, None]:
        (grads,) = ctx.saved_tensors
        return grad_out[:, :, None] * grads, None, None


def compliance(theta: Tensor, forcedist: Tensor, config: Any) -> Tensor:
    """Differentiable compliance ``(n, 1)`` of designs ``(n, nely, nelx)``, evaluated at the designs
    clipped into [0, 1] as evaluation clips them (the stiffness x^p is meaningless outside)."""
    return _Compliance.apply(theta.clamp(0.0, 1.0), forcedist, config)

"""The soft robot's cost L_g with a hand-written backward, for per-goal BFGS through the surrogate.

Autograd records some thirty nodes for the reach, barrier and smoothness terms of one design
and replays them on every gradient; at a batch of one that bookkeeping costs more than the
arithmetic. :func:`cost_vjp` computes the same forward operations unrecorded and a backward
written out with autograd's own formulas, summed in its order (``pow``'s ``grad * (2 * x)``,
``norm``'s ``grad * (x / norm)``, ``mean``'s ``grad / n``, slices' zero-padded sums), so value and
gradients equal autograd's through :meth:`SoftRobot.cost` bit for bit
(``tests/problems/test_soft_robot_cost_gradient.py`` checks them).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch
from torch import Tensor
from torch.nn.functional import pad

from .mesh import TOP_MIDPOINT

if TYPE_CHECKING:
    from .problem import SoftRobot

CostBackward = Callable[[Tensor], tuple[Tensor | None, Tensor]]
"""The gradients with respect to (theta, u), given the gradient with respect to the cost."""


def cost_vjp(problem: SoftRobot, theta: Tensor, u: Tensor, g: Tensor) -> tuple[Tensor, CostBackward]:
    """``problem.cost(theta, u, g)`` (unrecorded) and its backward to (theta, u); theta's gradient
    is None without the smoothness term."""
    with torch.no_grad():
        reach_offset = u[:, TOP_MIDPOINT] - g[:, :2]
        reach = 0.5 * reach_offset.pow(2).sum(1)
        offset = u - g[:, None, 2:4]
        distance = offset.norm(dim=-1)
        inside = torch.relu(problem.obstacle_radius + problem.barrier_margin - distance)
        cost = reach + problem.barrier_weight * inside.pow(2).mean(1)
        n = problem.design_shape[0]
        second = None
        if problem.reg_weight:
            sides = theta.reshape(theta.shape[0], 2, n // 2)
            second = sides[:, :, 1:-1] - 0.5 * (sides[:, :, :-2] + sides[:, :, 2:])
            cost = cost + problem.reg_weight * (second.pow(2).flatten(1).sum(1) / (n - 4))

    def backward(grad: Tensor) -> tuple[Tensor | None, Tensor]:
        # unrecorded without no_grad: neither the gradient nor anything saved requires one
        m, vertices = inside.shape
        # the reach, 0.5 |u_tm - g1|^2, on the tip's row only
        tip = (grad * 0.5).unsqueeze(1).expand(m, 2) * (2.0 * reach_offset)
        at_tip = pad(tip[:, None], (0, 0, TOP_MIDPOINT, vertices - TOP_MIDPOINT - 1))
        # the barrier, the mean over vertices of relu(r + dr - |u_i - g2|)^2
        barrier = (grad * problem.barrier_weight).unsqueeze(1).expand(m, vertices) / vertices
        barrier = torch.ops.aten.threshold_backward(barrier * (2.0 * inside), inside, 0)
        norm = distance.unsqueeze(-1)
        grad_u = at_tip + (-barrier).unsqueeze(-1) * (offset / norm).masked_fill_(norm == 0, 0)
        if second is None:
            return None, grad_u
        # the smoothness, squared second differences within each side / (n - 4)
        smooth = ((grad * problem.reg_weight) / (n - 4)).unsqueeze(1).expand(m, second[0].numel())
        smooth = smooth.reshape(second.shape) * (2.0 * second)
        neighbours = -smooth * 0.5
        # the three slices' zero-padded gradients, summed in autograd's order (the slice made last first)
        sides = (pad(neighbours, (2, 0)) + pad(neighbours, (0, 2))) + pad(smooth, (1, 1))
        return sides.reshape(theta.shape), grad_u

    return cost, backward

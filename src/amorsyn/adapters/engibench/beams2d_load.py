"""Where EngiBench's Beams2D puts its load, as features a network can use.

``State.new`` sets the unit load at degree of freedom ``int(1 + 2 forcedist nelx (nely + 1))``.
Only for ``forcedist nelx`` an integer is that the top node's vertical freedom the docs describe;
otherwise the fractional part moves the load down into the domain (by ``2 frac (nely + 1)`` half
nodes) and, when the index comes out even, turns it horizontal. So the load's place and direction
jump with the third digit of ``forcedist``: about half the conditions of a uniform draw pull
horizontally at a node inside the beam. A network given ``forcedist`` alone cannot follow those
jumps; given the node and direction the index names, it need not.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ...nn.convnets import ConditionMaps, GoalFeatures


def load_dof(forcedist: np.ndarray | Tensor, nelx: int, nely: int) -> Tensor:
    """The loaded degree of freedom for each ``forcedist``, computed in float64 in ``State.new``'s
    order of operations, so it rounds as EngiBench's does."""
    f = torch.as_tensor(forcedist).to(torch.float64)
    return torch.floor(1 + (2 * f * nelx) * (nely + 1)).to(torch.int64)


def load_place(forcedist: np.ndarray | Tensor, nelx: int, nely: int) -> tuple[Tensor, Tensor, Tensor]:
    """(column, row, vertical) of the loaded node: column 0..nelx from the left, row 0..nely from
    the top, ``vertical`` True for a load along y (its degree of freedom is odd)."""
    dof = load_dof(forcedist, nelx, nely)
    node = dof // 2
    return node // (nely + 1), node % (nely + 1), dof % 2 == 1


class LoadFeatures(GoalFeatures):
    """Conditions ``(n, k)`` -> the conditions beside the load's place and direction: its column
    and row as fractions of the grid, a 0/1 for a vertical load, and a Gaussian bump at the load
    on a coarse ``grid`` of the domain, one map per direction (an MLP turns a bump into a local
    pattern far more readily than two coordinates). No parameters: a checkpoint is unchanged."""

    def __init__(self, condition_dim: int, forcedist_index: int, nelx: int, nely: int, grid: tuple[int, int] = (7, 13)):
        super().__init__()
        self.forcedist_index, self.nelx, self.nely = int(forcedist_index), int(nelx), int(nely)
        rows, cols = np.meshgrid(np.linspace(0, 1, grid[0]), np.linspace(0, 1, grid[1]), indexing="ij")
        self.centres = torch.as_tensor(np.stack([cols.ravel(), rows.ravel()], axis=1))
        self.width = 1.0 / max(grid)
        self.out_dim = int(condition_dim) + 3 + 2 * grid[0] * grid[1]

    def forward(self, g: Tensor) -> Tensor:
        column, row, vertical = load_place(g[:, self.forcedist_index].detach(), self.nelx, self.nely)
        place = torch.stack([column / self.nelx, row / self.nely], dim=1)
        bump = torch.exp(-((place[:, None, :] - self.centres) ** 2).sum(-1) / (2 * self.width**2))
        v = vertical.to(torch.float64)[:, None]
        features = torch.cat([place, v, bump * v, bump * (1 - v)], dim=1).to(g.dtype)
        return torch.cat([g, features], dim=1)


class LoadMaps(ConditionMaps):
    """Conditions ``(n, k)`` -> images ``(n, 2, nely, nelx)`` of the elements touching the loaded
    node (the up to four whose corner it is: what a design must fill to carry the load), 1 there
    and 0 elsewhere, in channel 0 for a vertical load and channel 1 for a horizontal one: a
    surrogate's first convolution then reads a void under the load beside the design itself.
    No parameters: a checkpoint is unchanged."""

    out_channels = 2

    def __init__(self, forcedist_index: int, nelx: int, nely: int):
        super().__init__()
        self.forcedist_index, self.nelx, self.nely = int(forcedist_index), int(nelx), int(nely)

    def forward(self, g: Tensor) -> Tensor:
        column, row, vertical = load_place(g[:, self.forcedist_index].detach(), self.nelx, self.nely)
        # element (y, x) has the nodes x..x+1 by y..y+1: it touches node (column, row) for x in
        # column-1..column and y in row-1..row
        x, y = torch.arange(self.nelx), torch.arange(self.nely)
        near_x = (x[None, :] >= column[:, None] - 1) & (x[None, :] <= column[:, None])
        near_y = (y[None, :] >= row[:, None] - 1) & (y[None, :] <= row[:, None])
        touching = near_y[:, :, None] & near_x[:, None, :]
        channels = torch.stack([touching & vertical[:, None, None], touching & ~vertical[:, None, None]], dim=1)
        return channels.to(g.dtype)


def load_key(conditions: np.ndarray, forcedist_index: int, nelx: int, nely: int) -> np.ndarray:
    """Conditions ``(n, k)`` with ``forcedist`` replaced by the load's column and row (fractions of
    the grid) and its direction (1 vertical): where a lookup of near conditions finds near designs,
    as ``forcedist`` itself, whose third digit can move the load into the beam and turn it, does not."""
    c = np.asarray(conditions, dtype=np.float64)
    column, row, vertical = load_place(c[:, forcedist_index], nelx, nely)
    place = np.stack([column.numpy() / nelx, row.numpy() / nely, vertical.numpy().astype(np.float64)], axis=1)
    return np.concatenate([np.delete(c, forcedist_index, axis=1), place], axis=1)

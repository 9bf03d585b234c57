"""Rest geometry of the soft robot: a 0.5 x 10 rectangle, 2 x 20 "crossed" cells, P1 triangles."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = [
    "BOTTOM_MIDPOINT",
    "HEIGHT",
    "N_COLS",
    "N_GRID_VERTICES",
    "N_ROWS",
    "TOP_MIDPOINT",
    "WIDTH",
    "Mesh",
    "make_mesh",
]

WIDTH = 0.5
HEIGHT = 10.0
N_COLS = 2  # cells across the width
N_ROWS = 20  # cells along the height; also the number of controlled edges per side

_GRID_COLS = N_COLS + 1
N_GRID_VERTICES = _GRID_COLS * (N_ROWS + 1)  # 63; the cell centres follow them

TOP_MIDPOINT = _GRID_COLS * N_ROWS + 1  # vertex 61 at (0.25, 10)
BOTTOM_MIDPOINT = 1  # vertex 1 at (0.25, 0), the centre of the obstacle sector


@dataclass(frozen=True, eq=False)  # arrays: compare meshes by identity
class Mesh:
    """The robot's rest mesh, in the vertex order of the original data set.

    Attributes:
        vertices: rest positions ``(103, 2)``. First the 63 grid vertices row by row from the
            bottom, left to right (vertex ``3r + c`` at ``(0.25c, 0.5r)``), then the 40 cell
            centres row by row (vertex ``63 + 2r + c`` at ``(0.125 + 0.25c, 0.25 + 0.5r)``).
        triangles: vertex indices ``(160, 3)``, counter-clockwise; four per cell around its centre.
        left_edges: the boundary edges on ``x = 0``, ``(20, 2)``. Row ``k`` is edge ``k`` counted
            from the top edge down (the edge of control ``theta_k``); its columns are
            ``(lower vertex, upper vertex)``, the direction in which the chain is built from the
            clamped bottom.
        right_edges: the same on ``x = 0.5``, ``(20, 2)`` (controls ``theta_20..39``).
        clamped: the three bottom vertices, held at their rest positions, ``(3,)``.
        top_midpoint: index of the top midpoint (61), whose displacement is the reach goal.
        bottom_midpoint: index of the bottom midpoint (1).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    left_edges: np.ndarray
    right_edges: np.ndarray
    clamped: np.ndarray
    top_midpoint: int = TOP_MIDPOINT
    bottom_midpoint: int = BOTTOM_MIDPOINT


def _grid_vertex(row: int, col: int) -> int:
    return _GRID_COLS * row + col


def _centre_vertex(row: int, col: int) -> int:
    return N_GRID_VERTICES + N_COLS * row + col


def _vertices() -> np.ndarray:
    dx, dy = WIDTH / N_COLS, HEIGHT / N_ROWS
    rows, cols = np.meshgrid(np.arange(N_ROWS + 1), np.arange(_GRID_COLS), indexing="ij")
    grid = np.stack([dx * cols.ravel(), dy * rows.ravel()], axis=1)
    rows, cols = np.meshgrid(np.arange(N_ROWS), np.arange(N_COLS), indexing="ij")
    centres = np.stack([dx * (cols.ravel() + 0.5), dy * (rows.ravel() + 0.5)], axis=1)
    return np.concatenate([grid, centres])


def _triangles() -> np.ndarray:
    triangles = []
    for row in range(N_ROWS):
        for col in range(N_COLS):
            lower_left, lower_right = _grid_vertex(row, col), _grid_vertex(row, col + 1)
            upper_left, upper_right = _grid_vertex(row + 1, col), _grid_vertex(row + 1, col + 1)
            centre = _centre_vertex(row, col)
            # bottom, right, top, left triangle; each listed counter-clockwise
            triangles += [
                (lower_left, lower_right, centre),
                (lower_right, upper_right, centre),
                (upper_right, upper_left, centre),
                (upper_left, lower_left, centre),
            ]
    return np.array(triangles, dtype=np.int64)


def _side_edges(col: int) -> np.ndarray:
    upper_rows = np.arange(N_ROWS, 0, -1)  # top edge first
    return np.stack([_GRID_COLS * (upper_rows - 1) + col, _GRID_COLS * upper_rows + col], axis=1)


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@functools.cache
def make_mesh() -> Mesh:
    """Build the robot's rest mesh (cached; the arrays are read-only).

    Returns:
        The :class:`Mesh` with 103 vertices and 160 triangles.
    """
    return Mesh(
        vertices=_read_only(_vertices()),
        triangles=_read_only(_triangles()),
        left_edges=_read_only(_side_edges(0)),
        right_edges=_read_only(_side_edges(N_COLS)),
        clamped=_read_only(np.array([_grid_vertex(0, c) for c in range(_GRID_COLS)])),
    )

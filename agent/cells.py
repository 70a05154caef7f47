"""Pose cells: the square grid that turns perception ranges into subscriptions.

Cells are at least the sense range wide, so the 3 x 3 block around a guardian's cell covers its
whole perception disk: an agent subscribes to that block only (the range-limited subscription).
Pure: numpy and the standard library.
"""

from __future__ import annotations

import math

import numpy as np

Cell = tuple[int, int]


def cell_of(pos: np.ndarray, size: float) -> Cell:
    """The pose cell (cx, cy) that contains a position [m]."""
    return (math.floor(float(pos[0]) / size), math.floor(float(pos[1]) / size))


def cells_of(pos: np.ndarray, size: float) -> np.ndarray:
    """(..., 2) int cell indices of (..., 2) positions."""
    return np.floor(np.asarray(pos, dtype=float) / size).astype(np.int64)


def neighbourhood(cell: Cell) -> frozenset[Cell]:
    """The 3 x 3 block of cells around `cell`: it covers any disk of radius <= the cell width
    centred in `cell` (the range-limited subscription of an agent)."""
    cx, cy = cell
    return frozenset((cx + dx, cy + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1))


def cells_for_disk(center: np.ndarray, radius: float, size: float) -> frozenset[Cell]:
    """Every cell that intersects the disk of `radius` around `center`."""
    x, y = float(center[0]), float(center[1])
    r2 = radius * radius
    # squared distance from the centre to the nearest point of each column and each row of
    # cells (the nearest point of a cell is the nearest of its column in x, of its row in y)
    gx = [(cx, (min(max(x, cx * size), (cx + 1) * size) - x) ** 2)
          for cx in range(math.floor((x - radius) / size), math.floor((x + radius) / size) + 1)]
    gy = [(cy, (min(max(y, cy * size), (cy + 1) * size) - y) ** 2)
          for cy in range(math.floor((y - radius) / size), math.floor((y + radius) / size) + 1)]
    return frozenset((cx, cy) for cx, dx2 in gx for cy, dy2 in gy if dx2 + dy2 <= r2)



"""agent/cells.py: the pose-cell grid, and the cover of a disk by cells (the subscriptions)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from agent.cells import cell_of, cells_for_disk, cells_of, neighbourhood


@given(st.floats(0, 1, exclude_max=True), st.floats(0, 1, exclude_max=True),
       st.floats(0.01, 1.0), st.integers(-5, 5), st.integers(-5, 5))
def test_the_3x3_block_covers_every_disk_up_to_the_cell_width(fx, fy, frac, cx, cy):
    size = 1.25
    center = np.array([(cx + fx) * size, (cy + fy) * size])
    disk = cells_for_disk(center, frac * size, size)
    cell = cell_of(center, size)  # (cx, cy) up to rounding at the far border
    assert abs(cell[0] - cx) <= 1 and abs(cell[1] - cy) <= 1
    assert cell in disk and disk <= neighbourhood(cell)


def test_cells_for_disk_is_exact_at_corners():
    # the disk reaches across the border in x but not the diagonal corner cell
    disk = cells_for_disk(np.array([0.9, 0.5]), 0.2, 1.0)
    assert disk == {(0, 0), (1, 0)}
    assert cells_for_disk(np.array([0.95, 0.95]), 0.1, 1.0) == {
        (0, 0), (1, 0), (0, 1), (1, 1)}


def test_cells_of_agrees_with_cell_of_on_every_row():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-10, 10, size=(200, 2))
    cells = cells_of(pos, 1.25)
    assert cells.dtype == np.int64
    assert [tuple(c) for c in cells.tolist()] == [cell_of(p, 1.25) for p in pos]

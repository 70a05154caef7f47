"""agent/assembly.py: a tick is complete when every occupied subscribed cell has arrived."""

from __future__ import annotations

import numpy as np

from agent.assembly import TickAssembler, usable_bodies
from agent.cells import neighbourhood
from agent.messages import Clock, PoseCell


def _cell(tick, cell, ids=(0,), valid=()):
    n = len(ids)
    return PoseCell.build("world", tick, tick * 0.02, cell, ids, [0] * n,
                               np.arange(2 * n, dtype=float).reshape(n, 2), np.zeros((n, 2)),
                               valid)


def test_assembler_waits_for_late_cells_and_skips_to_the_newest_complete_tick():
    a = TickAssembler()
    sub = neighbourhood((0, 0))
    clock = Clock("world", 0, 0.0, ((0, 0), (1, 0), (5, 5)))  # (5, 5) not subscribed
    assert a.add_clock(clock, 0.0)
    assert a.ready(sub) is None and a.missing(0, sub) == {(0, 0), (1, 0)}
    a.add_cell(_cell(0, (0, 0)))
    assert a.ready(sub) is None
    a.add_cell(_cell(0, (1, 0)))
    assert a.ready(sub) == clock
    assert set(a.take(0)) == {(0, 0), (1, 0)}
    assert not a.add_cell(_cell(0, (0, 0)))  # stale now
    for k in (1, 2):
        a.add_clock(Clock("world", k, 0.0, ((0, 0),)), 0.0)
        a.add_cell(_cell(k, (0, 0)))
    assert a.ready(sub).tick == 2
    a.take(2)
    assert a.skipped == 1 and not a.clocks and not a.frames


def test_untracked_bodies_are_left_out():
    bodies, dropped = usable_bodies([_cell(0, (0, 0), ids=(0, 1, 2), valid=(True, False, True)),
                                     _cell(0, (1, 0), ids=(3,))])
    assert list(bodies.ids) == [0, 2, 3] and dropped == {1}
    assert np.array_equal(bodies.pos[1], [4.0, 5.0])

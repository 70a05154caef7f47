"""Frame assembly (logs/frames.py): cells and clocks in any order, phases from reports and truth."""

from __future__ import annotations

import numpy as np

from agent.messages import Clock, Command, Event, Param, PoseCell, Status
from agent.perception import Phase
from logs.frames import Frame, FrameAssembler, Note


def cell(tick: int, c: tuple[int, int], ids: list[int], x0: float = 0.0) -> PoseCell:
    n = len(ids)
    pos = np.column_stack([x0 + np.arange(n, dtype=float), np.full(n, float(tick))])
    kinds = [1 if i >= 1000 else 0 for i in ids]
    return PoseCell.build("world", tick, tick * 0.02, c, ids, kinds, pos, np.zeros((n, 2)))


def clock(tick: int, cells) -> Clock:
    return Clock("world", tick, tick * 0.02, tuple(cells))


def frames(items) -> list[Frame]:
    return [f for f in items if isinstance(f, Frame)]


def test_a_frame_is_emitted_when_its_clock_and_cells_are_in_any_order():
    a = FrameAssembler()
    assert a.feed(10, clock(0, [(0, 0), (1, 0)])) == []  # the clock first
    assert a.feed(11, cell(0, (1, 0), [2, 1000])) == []
    out = frames(a.feed(12, cell(0, (0, 0), [1, 0])))
    assert len(out) == 1
    f = out[0]
    assert f.complete and f.log_time == 12 and f.tick == 0
    assert f.ids.tolist() == [0, 1, 2, 1000]  # sorted by id
    assert f.phase.tolist() == [0, 0, 0, -1] and f.target.tolist() == [-1] * 4


def test_a_dropped_cell_leaves_an_incomplete_frame_emitted_at_the_next_tick():
    a = FrameAssembler()
    a.feed(1, cell(0, (0, 0), [0]))
    assert a.feed(2, clock(0, [(0, 0), (5, 5)])) == []  # (5, 5) never arrives
    out = frames(a.feed(3, cell(1, (0, 0), [0])))
    assert [f.tick for f in out] == [0] and not out[0].complete
    assert a.frames_incomplete == 1
    assert a.feed(4, cell(0, (5, 5), [1])) == [] and a.frames_late == 1  # too late: dropped
    out = frames(a.feed(5, clock(1, [(0, 0)])))
    assert [f.tick for f in out] == [1] and out[0].complete


def test_phases_targets_lost_failsafe_and_h_des():
    a = FrameAssembler(h_des=0.5)
    cmd = Command(0, 0, 0.0, (0.0, 0.0), int(Phase.PURSUIT), 1000, (), (), None, 0, 0.5)
    a.feed(1, cmd)
    a.feed(2, Status(1, 0, int(Phase.SWARMING), None, (), {}))
    a.feed(3, Event("agent_lost", 0, 0.0, "world", {"guardian": 1, "reason": "silent"}))
    a.feed(4, Event("failsafe", 0, 0.0, "gs", {"vid": 2, "on": True, "reason": "stale"}))
    notes = a.feed(5, Param("h_des", -0.8, 3))  # a request, not yet applied
    assert isinstance(notes[0], Note) and notes[0].kind == "param" and a.h_des == 0.5
    a.feed(6, Command(0, 1, 0.02, (0.0, 0.0), int(Phase.PURSUIT), 1000, (), (), None, 3,
                           -0.8))  # applied by guardian 0
    a.feed(6, Command(1, 1, 0.02, (0.0, 0.0), 0, None, (), (), None, 2, 0.5))
    # an older param_seq (guardian 1 has not applied it yet) does not undo the change
    a.feed(7, cell(1, (0, 0), [0, 1, 2, 1000]))
    f = frames(a.feed(8, clock(1, [(0, 0)])))[0]
    assert f.phase.tolist() == [Phase.PURSUIT, Phase.LOST, Phase.FAILSAFE, -1]
    assert f.target.tolist() == [1000, -1, -1, -1]
    assert f.h_des == -0.8
    a.feed(9, Event("agent_rejoined", 2, 0.04, "world", {"guardian": 1}))
    a.feed(10, Event("failsafe", 2, 0.04, "gs", {"vid": 2, "on": False, "reason": "ok"}))
    a.feed(11, cell(2, (0, 0), [0, 1, 2]))
    f = frames(a.feed(12, clock(2, [(0, 0)])))[0]
    assert f.phase.tolist() == [Phase.PURSUIT, Phase.SWARMING, Phase.SWARMING]

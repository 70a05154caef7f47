"""The station's fault drill (`ground_station.drill`): frames as a faulty Motive sends them, and
the schedule announced at mission time as the world announces it."""

from __future__ import annotations

import pytest

from ground_station.drill import Drill, FrameFaults
from ground_station.natnet.parse import FrameOfData, RigidBody


def drill(faults: list[dict]):
    """A ground-station fault plan for a three-vehicle testbed flight."""
    from agent.config import load_scenario
    from agent.faults import GROUND_STATION, plan_from_dict

    scenario = load_scenario("testbed", {"swarm.n": 3})
    return plan_from_dict({"fault": faults}, scenario, GROUND_STATION)


def frame_at(k: int) -> FrameOfData:
    return FrameOfData(frame=k, timestamp=0.01 * k, rigid_bodies=tuple(
        RigidBody(rb, (0.001 * k, 1.0, float(rb)), (0.0, 0.0, 0.0, 1.0), 0.0, 1)
        for rb in (11, 12, 13)))


def test_frame_faults_make_what_a_faulty_motive_sends():
    plan = drill([
        {"kind": "freeze", "bodies": [0], "at_s": 1.0, "until_s": 2.0},
        {"kind": "body_missing", "bodies": [1], "at_s": 1.5, "until_s": 2.5},
        {"kind": "body_untracked", "bodies": [2], "at_s": 1.5, "until_s": 2.0},
        {"kind": "frames_lost", "fraction": 1.0, "at_s": 3.0, "until_s": 3.5},
        {"kind": "frames_burst", "burst": 4, "at_s": 4.0, "until_s": 4.5}])
    ff = FrameFaults(plan.ground(), {0: 11, 1: 12, 2: 13})

    def run(k, t):
        return ff.apply(frame_at(k), t)

    assert run(1, None) == [(frame_at(1), False)]  # no mission: nothing applies
    assert run(2, 0.5) == [(frame_at(2), False)]
    (f, _), = run(3, 1.0)  # the freeze holds body 11's sample of its start
    assert f.rigid_bodies == frame_at(3).rigid_bodies
    (f, _), = run(4, 1.6)
    by = {rb.id: rb for rb in f.rigid_bodies}
    assert by[11] == frame_at(3).rigid_bodies[0]  # repeated to the bit
    assert 12 not in by  # missing
    assert not by[13].valid and by[13].pos == frame_at(4).rigid_bodies[2].pos  # untracked
    (f, _), = run(5, 2.2)
    assert [rb.id for rb in f.rigid_bodies] == [11, 13]
    assert f.rigid_bodies[0] == frame_at(5).rigid_bodies[0]  # the freeze is over: live again
    (f, _), = run(6, 2.6)
    assert f == frame_at(6)
    assert run(7, 3.2) == []  # lost
    assert ff.counts["frames_lost"] == 1
    # a burst: held, then handed on four at once, marked as released together
    assert run(8, 4.0) == [] and run(9, 4.1) == [] and run(10, 4.2) == []
    out = run(11, 4.3)
    assert [(f.frame, released) for f, released in out] == [(8, True), (9, True), (10, True),
                                                            (11, True)]
    assert run(12, 4.4) == []
    assert [(f.frame, r) for f, r in run(13, 4.6)] == [(12, True), (13, False)]  # window over


def test_the_schedule_is_announced_in_mission_time_and_ended_with_the_mission():
    """At the source (HIL) the drill only announces: each start and end once, at its mission
    time, ends before starts at one time; a window still open when the mission ends gets an
    early "end"; nothing is injected (no link is asked for, frames pass untouched)."""
    plan = drill([
        {"kind": "serial_unplug", "vehicles": [1], "at_s": 1.0, "until_s": 2.0},
        {"kind": "body_missing", "bodies": [0], "at_s": 2.0, "until_s": 9.0},
        {"kind": "arduino_reset", "vehicles": [2], "at_s": 3.0}])
    events = []

    def no_link(vid):
        raise AssertionError(f"the drill asked for vehicle {vid}'s link at the source")

    d = Drill(plan, {0: 11, 1: 12, 2: 13}, True, lambda kind, data: events.append((kind, data)),
              no_link)
    d.step(None, False)  # before the mission: nothing
    for mt in (0.5, 1.5, 2.5, 3.5):
        d.step(mt, True)
    said = [(e["index"], e["phase"], e["t"], e["mission_t"]) for _, e in events]
    assert said == [(0, "start", 1.0, 1.5), (0, "end", 2.0, 2.5), (1, "start", 2.0, 2.5),
                    (2, "start", 3.0, 3.5)]
    assert {kind for kind, _ in events} == {"fault"}
    assert d.frames(frame_at(1), 2.5) == [(frame_at(1), False)]  # the fake Motive's job
    d.step(4.0, False)  # the mission is over: the open window ends early, once
    d.step(5.0, False)
    assert [(e["index"], e["phase"], e.get("early")) for _, e in events[4:]] == [
        (1, "end", True)]
    assert d.summary() == {}


@pytest.mark.parametrize("t", [None, 2.5])
def test_a_drill_injects_the_mocap_kinds_in_the_mission_only(t):
    plan = drill([{"kind": "body_missing", "bodies": [0], "at_s": 2.0, "until_s": 3.0}])
    d = Drill(plan, {0: 11, 1: 12, 2: 13}, False, lambda kind, data: None, lambda vid: None)
    (f, released), = d.frames(frame_at(1), t)
    assert [rb.id for rb in f.rigid_bodies] == ([12, 13] if t else [11, 12, 13])
    assert not released
    assert d.summary() == {"faults_injected": {"body_missing": 1} if t else {}}

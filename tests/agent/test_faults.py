"""agent/faults.py: the fault schedule (a pure function of ticks) and the frozen-pose rewrite."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from agent import faults as F
from agent.config import load_scenario
from agent.errors import ConfigError
from agent.messages import INTRUDER_ID, PoseCell

FAULTS = """
[[fault]]
kind = "drop"
agents = [1]
at_s = 0.5
until_s = 2.0
fraction = 0.5

[[fault]]
kind = "delay"
agents = [2]
at_s = 0.2
until_s = 0.6
fraction = 0.5
delay_s = 0.02

[[fault]]
kind = "partition"
agents = [0]
at_s = 1.0
until_s = 1.6

[[fault]]
kind = "stall"
agents = [2]
at_s = 1.2
stall_s = 0.3

[[fault]]
kind = "freeze"
bodies = [1, 1000]
at_s = 2.0
until_s = 2.6

[[fault]]
kind = "kill"
agents = [2]
at_s = 3.0
"""
SC = load_scenario("fig5", {"swarm.n": 3, "timing.duration_s": 4.0})


def _plan(text: str):
    return F.plan_from_dict(tomllib.loads(text), SC)


@pytest.mark.parametrize("text, message", [
    ('[[fault]]\nkind = "explode"\nagents = [0]\nat_s = 1.0', "kind = 'explode' must be one of"),
    ('[[fault]]\nkind = "drop"\nagents = [3]\nat_s = 1.0\nuntil_s = 2.0',
     r"agents \[3\] are not guardians of this swarm \(0..2\)"),
    ('[[fault]]\nkind = "drop"\nagents = [0]\nat_s = 1.0\nuntil_s = 1.0',
     "until_s = 1 must be after at_s = 1"),
    ('[[fault]]\nkind = "drop"\nagents = [0]\nat_s = 1.0\nuntil_s = 2.0\nfraction = 1.5',
     r"fraction = 1.5 must be in \(0, 1\]"),
    ('[[fault]]\nkind = "kill"\nagents = [0]\nat_s = 1.0\nuntil_s = 2.0',
     r"unknown field\(s\) \['until_s'\]"),
    ('[[fault]]\nkind = "freeze"\nbodies = [7]\nat_s = 1.0\nuntil_s = 2.0',
     r"bodies \[7\] are not bodies"),
    ('[[fault]]\nkind = "stall"\nagents = [0]\nat_s = 9.0\nstall_s = 1.0',
     r"at_s = 9.0 must be in \[0, 4\]"),
    ('[fault]\nkind = "kill"', "write each fault as a"),
])
def test_a_bad_schedule_is_refused_naming_the_field(text, message):
    with pytest.raises(ConfigError, match=message):
        _plan(text)


def test_the_schedule_answers_on_ticks_and_drops_the_fraction_asked():
    plan = _plan(FAULTS)
    assert plan.partitioned(0, 50) and plan.partitioned(0, 79) and not plan.partitioned(0, 80)
    assert plan.held_out(60) == {0} and plan.held_out(80) == set()
    assert plan.kill_tick(2) == 150 and plan.kill_tick(1) is None
    assert plan.stalls(2) == ((60, 0.3),)
    assert plan.frozen(100) == {1: 100, INTRUDER_ID: 100} and plan.frozen(130) == {}
    drops = [plan.drops(1, k, (cx, cy)) for k in range(25, 100) for cx in range(-3, 3)
             for cy in range(-3, 3)]
    assert 0.45 < np.mean(drops) < 0.55
    assert drops == [plan.drops(1, k, (cx, cy)) for k in range(25, 100)
                     for cx in range(-3, 3) for cy in range(-3, 3)]  # the same every time
    assert not any(plan.drops(0, k, (0, 0)) or plan.drops(1, k, (0, 0))
                   for k in (0, 24, 100, 150))  # nobody else, never outside the window
    kinds = [(e["fault"], e["phase"]) for k in range(200) for e in plan.events_at(k)]
    assert sorted(kinds) == sorted([("drop", "start"), ("drop", "end"), ("delay", "start"),
                                    ("delay", "end"), ("partition", "start"),
                                    ("partition", "end"), ("stall", "start"),
                                    ("freeze", "start"), ("freeze", "end"), ("kill", "start")])


def test_a_frozen_body_is_shown_at_its_held_pose_in_its_cell():
    none = np.zeros((0, 2))
    cells = [PoseCell.build("world", 5, 0.1, (0, 0), [0, 2], [0, 0],
                            [[0.5, 0.5], [0.7, 0.1]], [[1.0, 0.0], [0.0, 1.0]]),
             PoseCell.build("world", 5, 0.1, (1, 0), [1], [0], [[1.5, 0.5]], [[0.0, 0.0]])]
    assert F.freeze_cells(cells, {}, 1.0) is cells
    held = {0: (np.array([1.2, 0.3]), np.array([0.1, 0.2]))}
    out = F.freeze_cells(cells, held, 1.0)
    assert [(c.cell, c.ids) for c in out] == [((0, 0), (2,)), ((1, 0), (0, 1))]
    assert out[1].positions.tolist() == [[1.2, 0.3], [1.5, 0.5]]
    assert out[1].velocities.tolist() == [[0.1, 0.2], [0.0, 0.0]]
    assert F.held_poses(cells, {2, 9}).keys() == {2}
    assert F.freeze_cells([], held, 1.0) == [] and none.shape == (0, 2)


# ---- the ground-station kinds and the contexts -------------------------------------------------

GROUND = """
[[fault]]
kind = "freeze"
bodies = [0]
at_s = 1.0
until_s = 1.5

[[fault]]
kind = "body_missing"
bodies = [1]
at_s = 1.0
until_s = 2.0

[[fault]]
kind = "body_untracked"
bodies = [2]
at_s = 1.5
until_s = 2.5

[[fault]]
kind = "frames_lost"
fraction = 0.5
seed = 3
at_s = 2.0
until_s = 2.5

[[fault]]
kind = "frames_burst"
burst = 4
at_s = 2.5
until_s = 3.0

[[fault]]
kind = "motive_restart"
at_s = 3.0
down_s = 0.5

[[fault]]
kind = "serial_unplug"
vehicles = [1]
at_s = 0.5
until_s = 1.5

[[fault]]
kind = "arduino_reset"
vehicles = [1, 2]
at_s = 2.0
"""


def _ground(text: str, context: str = "hil"):
    return F.plan_from_dict(tomllib.loads(text), SC, context=context)


def test_the_ground_kinds_keep_their_times_targets_and_parameters():
    plan = _ground(GROUND)
    assert [f.kind for f in plan.ground()] == ["freeze", "body_missing", "body_untracked",
                                              "frames_lost", "frames_burst", "motive_restart",
                                              "serial_unplug", "arduino_reset"]
    freeze, missing, _, lost, burst, restart, unplug, reset = plan.faults
    assert missing.bodies == (1,) and missing.vehicles == () and unplug.vehicles == (1,)
    assert reset.vehicles == (1, 2) and (lost.fraction, lost.seed) == (0.5, 3)
    assert burst.burst == 4 and restart.down_s == 0.5
    # windows in mission seconds, [at_s, until_s); a kind that acts once lasts one tick, a
    # restart its down time
    assert missing.active_at(1.0) and missing.active_at(1.999) and not missing.active_at(2.0)
    assert not missing.active_at(0.999)
    assert (restart.at_s, restart.until_s) == (3.0, 3.5) and restart.active_at(3.4)
    assert reset.until_s == 2.0 + SC.timing.dt and reset.active_at(2.0)
    assert [f.has_end for f in plan.faults] == [True] * 5 + [False, True, False]
    # the defaults: fraction 1 (every frame), burst 5, down_s 1
    dflt = _ground('[[fault]]\nkind = "frames_lost"\nat_s = 1.0\nuntil_s = 2.0\n'
                   '[[fault]]\nkind = "frames_burst"\nat_s = 2.0\nuntil_s = 3.0\n'
                   '[[fault]]\nkind = "motive_restart"\nat_s = 3.0')
    assert [(f.fraction, f.burst, f.down_s) for f in dflt.faults] == [(1.0, 0, 0.0),
                                                                      (1.0, 5, 0.0),
                                                                      (1.0, 0, 1.0)]
    assert all(dflt.faults[0].loses_frame(k) for k in range(100))


def test_frames_lost_takes_the_fraction_asked_the_same_frames_every_time():
    lost = _ground(GROUND).faults[3]
    took = [lost.loses_frame(k) for k in range(4000)]
    assert 0.45 < np.mean(took) < 0.55
    assert took == [F.frame_lost(3, 3, k, 0.5) for k in range(4000)]
    assert took != [F.frame_lost(4, 3, k, 0.5) for k in range(4000)]  # the seed matters
    assert not _ground(GROUND).faults[4].loses_frame(7)  # only frames_lost loses frames


def test_the_station_announces_what_a_fake_can_rebuild():
    plan = _ground(GROUND)
    due = plan.ground_events(0.0, 10.0)
    assert [t for t, _ in due] == sorted(t for t, _ in due)
    assert [(t, d["fault"], d["phase"]) for t, d in due if t == 2.0] == [
        (2.0, "body_missing", "end"), (2.0, "frames_lost", "start"),
        (2.0, "arduino_reset", "start")]  # at one time: ends first, then file order
    # every start has its end, except the kinds that act once
    starts = {d["index"] for _, d in due if d["phase"] == "start"}
    ends = {d["index"] for _, d in due if d["phase"] == "end"}
    assert starts == set(range(8)) and ends == starts - {5, 7}
    assert plan.ground_events(1.0, 1.5) == [(1.0, plan.faults[0].event_data("start")),
                                           (1.0, plan.faults[1].event_data("start"))]
    for f in plan.faults:
        d = f.event_data("start")
        assert d["vehicles"] == list(f.vehicles) and d["bodies"] == list(f.bodies)
        assert F.Fault.from_event_data(d) == f  # what the HIL fakes follow
    assert plan.faults[4].event_data("end")["burst"] == 4
    assert plan.faults[5].event_data("start")["down_s"] == 0.5
    with pytest.raises(ValueError, match="not a fault event"):
        F.Fault.from_event_data({"fault": "explode", "index": 0})
    with pytest.raises(ValueError, match="not a fault event"):
        F.Fault.from_event_data({"fault": "freeze"})


@pytest.mark.parametrize("text, context, message", [
    ('[[fault]]\nkind = "body_missing"\nbodies = [1]\nat_s = 1.0\nuntil_s = 2.0', "run",
     r"`mosquito run --faults` cannot apply it \(it is a fault of the ground station's mocap "
     r"or serial links\); use it with `mosquito ground-station --faults` or `mosquito hil"),
    ('[[fault]]\nkind = "motive_restart"\nat_s = 1.0', "ground-station",
     "restart Motive by hand on real hardware .* use it with `mosquito hil --faults`"),
    ('[[fault]]\nkind = "motive_restart"\nat_s = 1.0', "run", "restart Motive by hand"),
    ('[[fault]]\nkind = "drop"\nagents = [0]\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"`mosquito hil --faults` cannot apply it \(the agents and the world of a simulated run "
     r"apply it, on world ticks\); use it with `mosquito run --faults`"),
    ('[[fault]]\nkind = "kill"\nagents = [0]\nat_s = 1.0', "ground-station",
     "use it with `mosquito run --faults`"),
    ('[[fault]]\nkind = "freeze"\nbodies = [1000]\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"bodies \[1000\] are not vehicles of this flight \(guardians 0..2; the intruder is "
     "virtual"),
    ('[[fault]]\nkind = "body_untracked"\nbodies = [3]\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"bodies \[3\] are not vehicles of this flight"),
    ('[[fault]]\nkind = "serial_unplug"\nvehicles = [0, 5]\nat_s = 1.0\nuntil_s = 2.0',
     "ground-station", r"vehicles \[5\] are not vehicles of this flight \(guardians 0..2\)"),
    ('[[fault]]\nkind = "serial_unplug"\nbodies = [0]\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"unknown field\(s\) \['bodies'\]; allowed: \['at_s', 'kind', 'until_s', 'vehicles'\]"),
    ('[[fault]]\nkind = "arduino_reset"\nvehicles = []\nat_s = 1.0', "hil",
     "vehicles = \\[\\] must be a non-empty list of ids"),
    ('[[fault]]\nkind = "arduino_reset"\nvehicles = [0]\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"unknown field\(s\) \['until_s'\]"),
    ('[[fault]]\nkind = "serial_unplug"\nvehicles = [0]\nat_s = 1.0', "hil",
     r"fault 0 \(serial_unplug\): until_s is missing"),
    ('[[fault]]\nkind = "body_missing"\nbodies = [0]\nat_s = 2.0\nuntil_s = 1.0', "hil",
     "until_s = 1 must be after at_s = 2 by at least one tick"),
    ('[[fault]]\nkind = "frames_lost"\nat_s = -1.0\nuntil_s = 1.0', "hil",
     r"at_s = -1.0 must be in \[0, 4\]"),
    ('[[fault]]\nkind = "frames_lost"\nfraction = 0\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"fraction = 0 must be in \(0, 1\]"),
    ('[[fault]]\nkind = "frames_burst"\nburst = 1\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"burst = 1 must be an integer in \[2, 1000\]"),
    ('[[fault]]\nkind = "frames_burst"\nburst = 2.5\nat_s = 1.0\nuntil_s = 2.0', "hil",
     r"burst = 2.5 must be an integer"),
    ('[[fault]]\nkind = "motive_restart"\nat_s = 1.0\ndown_s = 0', "hil",
     r"down_s = 0 must be in \(0, 60\]"),
    ('[[fault]]\nkind = "serial_unplug"\nvehicles = [0, 1]\nat_s = 1.0\nuntil_s = 2.0\n'
     '[[fault]]\nkind = "serial_unplug"\nvehicles = [1]\nat_s = 1.5\nuntil_s = 3.0', "hil",
     r"fault 1 \(serial_unplug, \[1.5, 3\) s\) overlaps fault 0 \(serial_unplug, \[1, 2\) s\) "
     r"on vehicles \[1\]: merge them into one window or move one"),
    ('[[fault]]\nkind = "serial_unplug"\nvehicles = [2]\nat_s = 1.0\nuntil_s = 2.0\n'
     '[[fault]]\nkind = "arduino_reset"\nvehicles = [2]\nat_s = 1.5', "hil",
     r"on vehicles \[2\] \(an unplugged Arduino cannot be seen to reset\)"),
    ('[[fault]]\nkind = "motive_restart"\nat_s = 1.0\ndown_s = 1.0\n'
     '[[fault]]\nkind = "motive_restart"\nat_s = 1.5', "hil", "on the NatNet stream"),
    ('[[fault]]\nkind = "freeze"\nbodies = [0]\nat_s = 1.0\nuntil_s = 2.0\n'
     '[[fault]]\nkind = "freeze"\nbodies = [0, 1]\nat_s = 1.9\nuntil_s = 3.0', "ground-station",
     r"on bodies \[0\]"),
    ('fault = [1, 2]', "hil", "write each fault as a"),
])
def test_a_ground_schedule_the_context_cannot_apply_is_refused(text, context, message):
    with pytest.raises(ConfigError, match=message):
        _ground(text, context)


def test_what_does_not_fight_is_accepted_and_run_stays_as_it_was():
    ok = _ground('[[fault]]\nkind = "serial_unplug"\nvehicles = [0]\nat_s = 1.0\nuntil_s = 2.0\n'
                 '[[fault]]\nkind = "serial_unplug"\nvehicles = [0]\nat_s = 2.0\n'
                 'until_s = 3.0\n'  # back to back on one vehicle
                 '[[fault]]\nkind = "serial_unplug"\nvehicles = [1]\nat_s = 1.5\n'
                 'until_s = 2.5\n'  # another vehicle
                 '[[fault]]\nkind = "body_missing"\nbodies = [0]\nat_s = 1.0\nuntil_s = 2.0\n'
                 '[[fault]]\nkind = "arduino_reset"\nvehicles = [0]\nat_s = 3.0',
                 "ground-station")
    assert len(ok.ground()) == 5
    with pytest.raises(ValueError, match="context 'sim' must be one of run, ground-station"):
        _ground(GROUND, "sim")
    # the run context is the default and keeps today's schedule; freeze overlaps are its own
    run = _plan(FAULTS)
    assert run == F.plan_from_dict(tomllib.loads(FAULTS), SC, context="run")
    assert [f.kind for f in run.ground()] == ["freeze"]
    assert run.faults[4].bodies == (1, INTRUDER_ID) and run.faults[4].until_s == 2.6
    assert [(e["fault"], e["phase"]) for e in run.events_at(100)] == [("drop", "end"),
                                                                       ("freeze", "start")]


def test_load_faults_names_the_file_and_the_context(tmp_path):
    path = tmp_path / "gs.toml"
    path.write_text(GROUND)
    assert len(F.load_faults(path, SC, context="hil").faults) == 8
    with pytest.raises(ConfigError, match=r"gs.toml: fault 1 \(body_missing\): `mosquito run"):
        F.load_faults(path, SC)
    with pytest.raises(ConfigError, match="gs.toml: fault 5 .*restart Motive by hand"):
        F.load_faults(path, SC, context="ground-station")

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

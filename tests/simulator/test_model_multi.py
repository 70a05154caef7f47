"""WorldModel with several intruders: truth per (guardian, intruder) pair, events, summary."""

from __future__ import annotations

import numpy as np

from agent.config import load_scenario
from agent.control import law_params
from agent.controller import Bodies, MemoryState, decide
from agent.messages import INTRUDER_ID
from agent.perception import Phase
from simulator.launcher import format_summary
from simulator.model import WorldModel


def _closed_loop(scenario, seed):
    """Every guardian decides from the whole world (its decide applies the ranges itself)."""
    model = WorldModel(scenario, seed)
    law = law_params(scenario)
    memory = [MemoryState() for _ in range(model.n)]
    events = list(model.events)
    targets = []
    for _ in range(scenario.ticks):
        pos, vel = model.bodies()
        bodies = Bodies(model.ids, model.kinds, pos, vel)
        cmds, pursuit = {}, {}
        for g in range(model.n):
            d = decide(g, bodies, memory[g], scenario, law)
            memory[g], cmds[g] = d.state, d.acc
            if d.phase == Phase.PURSUIT:
                pursuit[g] = d.state.target
        targets.append(dict(pursuit))
        events += model.step(cmds, pursuit)
    return model, events, targets


def test_three_intruders_events_name_their_intruder_and_the_summary_counts_them():
    sc = load_scenario("fig5", {"swarm.n": 10, "intruder.count": 3,
                                "timing.duration_s": 14.0})
    model, events, targets = _closed_loop(sc, 4)
    ids = set(range(INTRUDER_ID, INTRUDER_ID + 3))
    tagged = [e for e in events if e.kind in ("encounter", "pursuit_start", "capture", "escape")]
    assert tagged and all(e.data["intruder"] in ids for e in tagged)
    s = model.summary()
    per = s["intruders"]
    assert [o["id"] for o in per] == sorted(ids)
    caps = {e.data["intruder"]: e.data["guardian"] for e in events if e.kind == "capture"}
    first = {}
    for e in events:
        if e.kind == "capture":
            first.setdefault(e.data["intruder"], e.data["guardian"])
    assert {o["id"]: o["capturer"] for o in per if o["captured"]} == first
    assert s["captured_count"] == len(caps) >= 1
    assert (s["captured"], s["capturer"]) == (per[0]["captured"], per[0]["capturer"])
    # a guardian pursues one target at a time, and only intruders
    assert all(t in ids for tick in targets for t in tick.values())
    text = format_summary(dict(s, scenario="fig5", agents=10, seed=4, mode="lockstep",
                               samples_dropped=0))
    assert f"{s['captured_count']} of 3 intruders captured" in text
    closest = model.closest_approach().data
    assert [c["intruder"] for c in closest["intruders"]] == sorted(ids)
    assert closest["closest_m"] == per[0]["closest_approach_m"]


def test_one_intruder_events_are_what_they_always_were():
    sc = load_scenario("fig5", {"swarm.n": 10, "timing.duration_s": 10.0})
    model, events, _ = _closed_loop(sc, 4)
    assert events and all("intruder" not in e.data for e in events)
    s = model.summary()
    assert s["captured_count"] == int(s["captured"])
    assert s["intruders"] == [{"id": INTRUDER_ID, "strategy": "straight",
                               "captured": s["captured"], "capturer": s["capturer"],
                               "t_capture_s": s["t_capture_s"],
                               "closest_approach_m": s["closest_approach_m"]}]


def test_the_nearer_rule_spreads_the_pursuers_over_the_intruders():
    """With nearer, fewer guardians chase one intruder at the same tick than with none (the
    most pursuers on one intruder at once, summed over 4 seeds)."""
    base = {"swarm.n": 12, "intruder.count": 3, "timing.duration_s": 9.0}
    most = {}
    for rule in ("none", "nearer"):
        sc = load_scenario("fig5", dict(base, **{"perception.assignment": rule}))
        peaks = []
        for seed in range(4):
            _, _, targets = _closed_loop(sc, seed)
            peaks.append(max((max(np.unique(list(t.values()), return_counts=True)[1])
                              for t in targets if t), default=0))
        most[rule] = peaks
    assert sum(most["nearer"]) < sum(most["none"]), most

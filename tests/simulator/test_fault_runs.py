"""Fault injection that replays, through the whole stack: a recorded run with faults.

The run is a real lockstep swarm (`mosquito run --faults FILE --record`); the checks read its
MCAP: every fault is an event, the faults did what they say, `mosquito verify` re-executes the
run bit for bit, and the same seed and faults give the same commands again. The schedule itself
is tested in tests/agent/test_faults.py.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from agent.cells import cell_of, cells_for_disk
from agent.messages import INTRUDER_ID
from logs.reader import open_log
from logs.verify import verify
from simulator.launcher import RunOptions, run
from tests import runs
from tests.agent.test_faults import FAULTS, SC, _plan
from tests.support import ROOT


def test_a_bad_faults_file_is_refused_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[fault]]\nkind = "drop"\nagents = [0, 9]\nat_s = 1.0\nuntil_s = 2.0\n')
    r = subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", "fig5",
                        "--agents", "3", "--faults", str(bad)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "bad.toml: fault 0: agents [9] are not guardians" in r.stderr


@pytest.fixture(scope="module")
def fault_runs(tmp_path_factory):
    """The same lockstep run with faults, twice (seed 4, 3 agents, 4 s)."""
    tmp = tmp_path_factory.mktemp("faults")
    path = tmp / "faults.toml"
    path.write_text(FAULTS)
    out = []
    for i in range(2):
        rec = tmp / f"run{i}.mcap"
        s = run(RunOptions(scenario="fig5", agents=3, seed=4, duration=4.0, record=rec,
                           faults=path))
        out.append((s, rec))
    return out


def test_every_fault_is_an_event_in_the_mcap_and_did_what_it_says(fault_runs):
    s, rec = fault_runs[0]
    assert s["ticks"] == 200 and s["faults"] == 6  # the run completed
    plan = _plan(FAULTS)
    recorded = [(e.tick, e.data["fault"], e.data["phase"]) for e in runs.events(rec, "fault")]
    due = [(k, e["fault"], e["phase"]) for k in range(200) for e in plan.events_at(k)]
    assert recorded == due
    lost = {(e.tick, e.data["guardian"], e.data["reason"]) for e in runs.events(rec, "agent_lost")}
    assert lost == {(50, 0, "fault: partition"), (150, 2, "liveliness token gone")}
    assert [(e.tick, e.data["guardian"]) for e in runs.events(rec, "agent_rejoined")] == [(80, 0)]
    cmds = runs.commands(rec)
    assert not any((0, k) in cmds for k in range(50, 80))  # partitioned: silent
    assert (0, 49) in cmds and (0, 80) in cmds
    assert max(k for g, k in cmds if g == 2) == 149  # killed when tick 150 arrived
    assert all((1, k) in cmds for k in range(200))  # the others kept flying
    schedule = json.loads(open_log(rec).require_run().raw["faults"])  # in the run metadata
    assert [f["fault"] for f in schedule] == ["drop", "delay", "partition", "stall", "freeze",
                                              "kill"]
    totals = s["agent_totals"]
    assert totals["fault_dropped"] > 20 and totals["fault_partitioned"] > 0
    assert totals["fault_delayed"] > 0
    # drops: in the window agent 1 acts without the dropped cells (never fetched, never named);
    # only its own cell, when dropped, is fetched back
    pos = runs.poses(rec)
    occupied = {k: {cell_of(np.array(p), SC.cell_size) for p in bodies.values()}
                for k, bodies in pos.items()}
    without = 0
    for (g, k), c in cmds.items():
        if g != 1:
            continue
        named = {(i[0], i[1]) for i in c["inputs"]}
        own = cell_of(np.array(pos[k][1]), SC.cell_size)
        needed = set(cells_for_disk(np.array(pos[k][1]), SC.sense_range, SC.cell_size))
        needed = (needed & occupied[k]) | {own}
        for cell in needed - named:
            assert 25 <= k < 100 and plan.drops(1, k, cell) and cell != own, (k, cell)
            without += 1
        assert all(not plan.drops(1, k, cell) or cell == own for cell in named), k
    assert without > 10
    for body in (1, INTRUDER_ID):
        assert len({pos[k][body] for k in range(100, 130)}) == 1  # frozen for the window
        assert pos[130][body] != pos[129][body]  # then the truth, which moved on


def test_verify_re_executes_the_faulty_run_bit_for_bit(fault_runs):
    for _, rec in fault_runs:
        report = verify(open_log(rec))
        assert report["ok"], report["mismatches"]
        assert report["command_mismatches"] == 0 and report["pose_mismatches"] == 0
        assert report["commands_checked"] > 450 and report["poses_checked"] > 500
        assert report["commands_unverifiable"] == 0


def test_the_same_seed_and_faults_give_the_same_commands(fault_runs):
    (_, a), (_, b) = fault_runs
    ca, cb = runs.commands(a), runs.commands(b)
    assert len(ca) > 450 and ca == cb

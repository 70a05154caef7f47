"""verify recomputes every deterministic field: each one, tampered alone, is reported alone.

One short real lockstep run (`mosquito run --record`: 3 guardians, 1.6 s, an intruder caught,
a live parameter sent while it flies, a drop and a stall fault) is recorded once; each case
rewrites that MCAP with exactly one field of one message changed by the smallest amount (one
ulp of a float, 0.08 -> 0.08000000100 for a time as issue 12 has it, +1 for an int, a changed
id or name, an element dropped or added) and every other message copied unchanged, and
`logs.verify.verify` must fail naming that field, and only it.
"""

from __future__ import annotations

import copy
import json
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import msgpack
import pytest
import zenoh

from agent.keys import Keys
from agent.messages import Param, encode
from agent.transport import free_tcp_port, make_config
from logs.reader import open_log
from logs.verify import verify
from tests.logs.conftest import rewrite_log
from tests.support import Procs, StreamLines, unique_swarm

SCENARIO = """\
name = "tamper3"
seed = 1
[vehicle]
u_max = 1.0
[perception]
rho_p = 0.5
rho_a = 1.0
[gains]
c = 0.5
b = 3.0
k_center = 100.0
h_des = 0.3
[swarm]
n = 3
formation = "orbit"
r_min = 0.3
v_max = 1.2
spin = "random"
[intruder]
gamma = 2.0
aim = "guardian"
aim_guardian = 0
arrival_s = 0.4
[timing]
dt = 0.02
duration_s = 1.6
capture_hold_s = 0.3
"""
#: agent 2 stalls 1 s at tick 0 (the world waits: the live parameter sent when the agents are
#: up lands in the first ticks); agent 1 loses half its pose samples for 0.6 s
FAULTS = """\
[[fault]]
kind = "stall"
agents = [2]
at_s = 0.0
stall_s = 1.0

[[fault]]
kind = "drop"
agents = [1]
at_s = 0.2
until_s = 0.8
fraction = 0.5
"""
#: sent live once the agents are up: refused (eq. (14) needs rho_avoid > 0 with k_avoid), then
#: accepted
LIVE = (("k_avoid", 2.0), ("b", 2.5))


@dataclass
class Recording:
    path: Path
    messages: list[tuple]
    """(topic class, LogMessage, decoded map) of every wire message, in file order"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Recording:
    """The real run, with two live parameters sent once the agents are up (`LIVE`)."""
    d = tmp_path_factory.mktemp("fields")
    (d / "s.toml").write_text(SCENARIO)
    (d / "f.toml").write_text(FAULTS)
    path, swarm, port = d / "run.mcap", unique_swarm("vf"), free_tcp_port()
    procs = Procs()
    try:
        p = procs.start(["agent.cli", "run", "--scenario", str(d / "s.toml"), "--seed", "1",
                         "--faults", str(d / "f.toml"), "--record", str(path), "--json",
                         "--swarm", swarm, "--port", str(port)], text=True)
        err, out = StreamLines(p.stderr, p), StreamLines(p.stdout, p)
        err.wait("agents up", timeout=60)
        session = zenoh.open(make_config("client", [f"tcp/127.0.0.1:{port}"]))
        try:  # open until the run is over: closing a session drops what it still queues
            keys = Keys(swarm)
            for name, value in LIVE:
                session.put(keys.param(name), encode(Param(name, value, time.time_ns())))
            line = out.wait('"ticks"', timeout=120)
            assert p.wait(timeout=60) == 0, err.text()[-3000:]
        finally:
            session.close()
    finally:
        procs.close()
    summary = json.loads(line)
    assert summary["ticks"] == 80 and summary["captured"], summary
    return Recording(path, _messages(path))


def _messages(path: Path) -> list[tuple]:
    """(topic class, LogMessage, decoded map) of every wire message, in file order."""
    log = open_log(path)
    return [(topic, m, msgpack.unpackb(m.data, raw=False))
            for topic, _args, m in log.wire_messages()]


def _tampered(rec: Recording, tmp: Path, topic: str, pick: Callable[[str, dict], bool],
              change: Callable[[dict], None]) -> Path:
    """A copy of the recording with the first `topic` message that `pick(key, map)` accepts
    changed by `change`, every other message unchanged."""
    where, d = next(((m.topic, m.log_time, m.sequence), d) for t, m, d in rec.messages
                    if t == topic and pick(m.topic, d))
    d = copy.deepcopy(d)
    change(d)
    payload = msgpack.packb(d, use_bin_type=True)
    out = tmp / "tampered.mcap"
    rewrite_log(rec.path, out,
                lambda m: payload if (m.topic, m.log_time, m.sequence) == where else None)
    return out


def _up(x: float) -> float:
    return math.nextafter(x, math.inf)


def _set(name: str, value) -> Callable[[dict], None]:
    return lambda d: d.__setitem__(name, value(d[name]) if callable(value) else value)


def _counter(name: str) -> Callable[[dict], None]:
    return lambda d: d["counters"].__setitem__(name, d["counters"][name] + 1)


def _at(tick: int, gid: int | None = None) -> Callable[[str, dict], bool]:
    return lambda key, d: d["tick"] == tick and (gid is None or d["id"] == gid)


def _cmd_at(tick: int, gid: int = 0):
    return lambda key, d: d["tick"] == tick and d["id"] == gid


def _status_after(tick: int, gid: int = 0):
    return lambda key, d: d["id"] == gid and d["tick"] >= tick


def _event(kind: str):
    return lambda key, d: key.endswith(f"/event/{kind}")


def _with_body(gid: int, tick: int):
    return lambda key, d: d["tick"] == tick and gid in d["ids"]


def _t_issue(d: dict) -> None:
    assert d["t"] == 0.08  # tick 4 at dt = 0.02: the issue's own example
    d["t"] = 0.08000000100


def _drop_or_add_input(d: dict) -> None:
    if len(d["inputs"]) > 1:
        d["inputs"].pop()
    else:
        cx, cy, k = d["inputs"][0]
        d["inputs"].append([cx + 1, cy, k])


def _add_known(d: dict) -> None:
    d["known_in"] = sorted({*d["known_in"], 999})


def _flip_none(v):
    return 1000 if v is None else None


def _one_kind(d: dict) -> None:
    d["kinds"][0] = 1 - d["kinds"][0]  # guardian <-> intruder


def _one_id(d: dict) -> None:
    d["ids"][-1] += 1


def _one_pos(name: str) -> Callable[[dict], None]:
    def change(d: dict) -> None:
        b = bytearray(d[name])
        (x,) = struct.unpack_from("<d", b, 0)
        struct.pack_into("<d", b, 0, _up(x))
        d[name] = bytes(b)
    return change


def _valid(d: dict) -> None:
    d["valid"] = [True] * len(d["ids"])


def _drop_last(name: str) -> Callable[[dict], None]:
    def change(d: dict) -> None:
        assert len(d[name]) > 1, d
        d[name].pop()
    return change


def _data(name: str, change) -> Callable[[dict], None]:
    return lambda d: d["data"].__setitem__(name, change(d["data"][name]))


def _plus1(v):
    return v + 1


# (topic, field named in the report, which message, the change)
CASES = {
    # ---- commands -----------------------------------------------------------------------
    "cmd.id": ("cmd", "command.id", _cmd_at(30, 1), _set("id", _plus1)),
    "cmd.tick": ("cmd", "command.tick", _cmd_at(30), _set("tick", _plus1)),
    "cmd.t": ("cmd", "command.t", _cmd_at(4), _t_issue),
    "cmd.acc": ("cmd", "command.acc", _cmd_at(30), _set("acc", lambda a: [a[0], _up(a[1])])),
    "cmd.phase": ("cmd", "command.phase", _cmd_at(30), _set("phase", lambda p: 1 - p)),
    "cmd.target": ("cmd", "command.target", _cmd_at(30, 2), _set("target", _flip_none)),
    "cmd.inputs": ("cmd", "command.inputs", _cmd_at(30), _drop_or_add_input),
    "cmd.known_in": ("cmd", "command.known_in", _cmd_at(30), _add_known),
    "cmd.target_in": ("cmd", "command.target_in", _cmd_at(30), _set("target_in", _flip_none)),
    "cmd.param_seq": ("cmd", "command.param_seq", _cmd_at(30), _set("param_seq", _plus1)),
    "cmd.h_des": ("cmd", "command.h_des", _cmd_at(30), _set("h_des", _up)),
    "cmd.gains": ("cmd", "command.gains", _cmd_at(30),
                  _set("gains", lambda g: {**g, "k_damp": 1.0})),
    # ---- statuses -----------------------------------------------------------------------
    "status.id": ("status", "status.id", _status_after(30), _set("id", _plus1)),
    "status.tick": ("status", "status.tick", _status_after(30), _set("tick", _plus1)),
    "status.phase": ("status", "status.phase", _status_after(30),
                     _set("phase", lambda p: 1 - p if p in (0, 1) else 0)),
    "status.target": ("status", "status.target", _status_after(30), _set("target", _flip_none)),
    "status.cells": ("status", "status.cells", _status_after(30), _drop_last("cells")),
    **{f"status.counters.{c}": ("status", f"status.counters.{c}", _status_after(30),
                                _counter(c))
       for c in ("published", "ticks", "hidden_identities", "resubscribes", "untracked_bodies",
                 "own_pose_untracked", "own_pose_missing", "fetch_failed", "params_applied",
                 "param_seq", "param_refused_seq")},
    # ---- pose cells ---------------------------------------------------------------------
    "pose.src": ("pose", "pose.src", _with_body(0, 40), _set("src", "gs")),
    "pose.tick": ("pose", "pose.tick", _with_body(0, 40), _set("tick", _plus1)),
    "pose.t": ("pose", "pose.t", _with_body(0, 4), _t_issue),
    "pose.cell": ("pose", "pose.cell", _with_body(0, 40),
                  _set("cell", lambda c: [c[0] + 1, c[1]])),
    "pose.ids": ("pose", "pose.ids", _with_body(0, 40), _one_id),
    "pose.kinds": ("pose", "pose.kinds", _with_body(0, 40), _one_kind),
    "pose.pos": ("pose", "pose.pos", _with_body(0, 40), _one_pos("pos")),
    "pose.vel": ("pose", "pose.vel", _with_body(0, 40), _one_pos("vel")),
    "pose.valid": ("pose", "pose.valid", _with_body(0, 40), _valid),
    # ---- clocks -------------------------------------------------------------------------
    "clock.src": ("clock", "clock.src", _at(40), _set("src", "gs")),
    "clock.tick": ("clock", "clock.tick", _at(40), _set("tick", _plus1)),
    "clock.t": ("clock", "clock.t", _at(4), _t_issue),
    "clock.cells": ("clock", "clock.cells", lambda k, d: d["tick"] >= 40 and len(d["cells"]) > 1,
                    _drop_last("cells")),
    "clock.live": ("clock", "clock.live", _at(40), _drop_last("live")),
    # ---- the world's events -------------------------------------------------------------
    "run_start.kind": ("event", "event.kind", _event("run_start"), _set("kind", "run_stop")),
    "run_start.tick": ("event", "event.tick", _event("run_start"), _set("tick", _plus1)),
    "run_start.t": ("event", "event.t", _event("run_start"), _set("t", _up)),
    "run_start.src": ("event", "event.src", _event("run_start"), _set("src", "gs")),
    "run_start.data": ("event", "event.data.seed", _event("run_start"),
                       _data("seed", _plus1)),
    "encounter.data": ("event", "event.data.distance_m", _event("encounter"),
                       _data("distance_m", _up)),
    "pursuit_start.t": ("event", "event.t", _event("pursuit_start"), _set("t", _up)),
    "pursuit_start.data": ("event", "event.data.guardian", _event("pursuit_start"),
                           _data("guardian", _plus1)),
    "capture.tick": ("event", "event.tick", _event("capture"), _set("tick", _plus1)),
    "capture.t": ("event", "event.t", _event("capture"), _set("t", _up)),
    "capture.data": ("event", "event.data.t_capture_s", _event("capture"),
                     _data("t_capture_s", _up)),
    "capture.src": ("event", "event.src", _event("capture"), _set("src", "gs")),
    "fault.data": ("event", "event.data.start_tick", _event("fault"),
                   _data("start_tick", _plus1)),
    "fault.t": ("event", "event.t", _event("fault"), _set("t", _up)),
    "closest_approach.data": ("event", "event.data.closest_m", _event("closest_approach"),
                              _data("closest_m", _up)),
    "run_end.data": ("event", "event.data.closest_approach_m", _event("run_end"),
                     _data("closest_approach_m", _up)),
    "run_end.ticks": ("event", "event.data.ticks", _event("run_end"), _data("ticks", _plus1)),
}


def test_the_recording_and_an_untouched_copy_verify(recording, tmp_path):
    report = verify(open_log(recording.path))
    assert report["ok"], report["mismatches"]
    copy = tmp_path / "copy.mcap"
    rewrite_log(recording.path, copy, lambda m: None)
    again = verify(open_log(copy))
    assert again["ok"], again["mismatches"]
    assert again["commands_checked"] == 240 and again["commands_unverifiable"] == 0
    assert again["statuses_checked"] > 12 and again["statuses_unverifiable"] == 0
    assert again["clocks_checked"] == 80 and again["poses_checked"] > 80
    assert again["events_checked"] >= 7  # run_start, faults, encounter, pursuit, capture, ...
    # what the cases rely on: the live parameters reached every agent (one refused, one
    # applied), the faults are in it
    msgs = recording.messages
    cmds = [d for t, _, d in msgs if t == "cmd"]
    applied = {d["id"] for d in cmds if d["gains"] == dict(LIVE[1:]) and d["param_seq"]}
    assert applied == {0, 1, 2}
    assert all(d["gains"] for d in cmds if d["tick"] >= 30)
    refused = {d["id"] for t, _, d in msgs if t == "status"
               and d["counters"]["param_refused_seq"] and d["counters"]["params_rejected"] == 1}
    assert refused == {0, 1, 2}
    kinds = {d["kind"] for t, _, d in msgs if t == "event"}
    assert {"fault", "encounter", "pursuit_start", "capture", "closest_approach"} <= kinds


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_tampered_field_is_reported_alone(recording, tmp_path, case):
    topic, named, pick, change = CASES[case]
    report = verify(open_log(_tampered(recording, tmp_path, topic, pick, change)))
    assert not report["ok"]
    assert report["mismatched_fields"] == {named: 1}, report["mismatches"]


# ---- real time: what is checkable without re-integrating the world ---------------------------


@pytest.fixture(scope="module")
def realtime(tmp_path_factory) -> Recording:
    """A short real-time run (2 guardians, 1 s at wall-clock pace)."""
    d = tmp_path_factory.mktemp("realtime")
    (d / "s.toml").write_text(SCENARIO.replace("n = 3", "n = 2").replace("duration_s = 1.6",
                                                                         "duration_s = 1.0"))
    path = d / "run.mcap"
    procs = Procs()
    try:
        p = procs.start(["agent.cli", "run", "--scenario", str(d / "s.toml"), "--seed", "1",
                         "--realtime", "--record", str(path), "--json",
                         "--swarm", unique_swarm("vr")], text=True)
        out, err = p.communicate(timeout=120)
    finally:
        procs.close()
    assert p.returncode == 0, err[-3000:]
    assert json.loads(out.strip().splitlines()[-1])["ticks"] == 50
    return Recording(path, _messages(path))


def _nudge(d: dict) -> None:
    """Move the first body of a cell by 1 um in x (well inside its cell, enough to change the
    commands computed from it)."""
    b = bytearray(d["pos"])
    (x,) = struct.unpack_from("<d", b, 0)
    struct.pack_into("<d", b, 0, x + 1e-6)
    d["pos"] = bytes(b)


REALTIME = {
    "cmd.inputs": CASES["cmd.inputs"],
    "cmd.t": ("cmd", "command.t", _cmd_at(4, 1), _t_issue),
    "status.counters.hidden_identities": CASES["status.counters.hidden_identities"],
    "pose.t": ("pose", "pose.t", _with_body(1, 4), _t_issue),
    "pose.kinds": CASES["pose.kinds"],
    "pose.valid": CASES["pose.valid"],
    "pose.ids": CASES["pose.ids"],
    "pose.pos at tick 0": ("pose", "pose.pos", _with_body(0, 0), _one_pos("pos")),
    "clock.cells": ("clock", "clock.cells", lambda k, d: d["tick"] >= 30 and len(d["cells"]) > 1,
                    _drop_last("cells")),
    "clock.live": CASES["clock.live"],
    "run_start.data": CASES["run_start.data"],
    "run_end.ticks": CASES["run_end.ticks"],
}


def test_a_realtime_recording_verifies(realtime):
    report = verify(open_log(realtime.path))
    assert report["ok"], report["mismatches"]
    assert report["mode"] == "realtime" and report["commands_checked"] > 60
    assert any("not re-integrated" in w for w in report["warnings"])


@pytest.mark.parametrize("case", sorted(REALTIME))
def test_realtime_fields_are_checked_too(realtime, tmp_path, case):
    topic, named, pick, change = REALTIME[case]
    report = verify(open_log(_tampered(realtime, tmp_path, topic, pick, change)))
    assert report["mismatched_fields"] == {named: 1}, report["mismatches"]


def test_realtime_positions_after_tick_0_show_only_through_the_commands(realtime, tmp_path):
    """The world's later states depend on which command it had: not recomputed (docs/logs.md);
    a changed position is caught in the command of the guardian it belongs to, computed from
    it, and named as that command's field."""
    bad = _tampered(realtime, tmp_path, "pose", _with_body(0, 20), _nudge)
    fields = verify(open_log(bad))["mismatched_fields"]
    assert fields and set(fields) <= {"command.acc", "command.phase", "command.target"}, fields

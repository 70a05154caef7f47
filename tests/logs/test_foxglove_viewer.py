"""The live viewer's parts: conflation (what it decodes), the helpers other commands call."""

from __future__ import annotations

import argparse
import subprocess
import sys

import numpy as np
import pytest

from agent.config import load_scenario
from agent.errors import TransportError
from agent.keys import Keys
from agent.messages import Clock, Command, Event, PoseCell, decode, encode
from agent.transport import (
    VIEWER_PORT,
    free_tcp_port,
    make_config,
    open_session,
    viewer_qos,
    viewer_zid,
)
from logs.foxglove_live import Conflater
from simulator.viewer import add_foxglove_arg, spawn_viewer, stop_viewer, wait_viewer
from tests.support import ROOT, endpoint

KEYS = Keys("conf")


def _tick(k: int, cells=((0, 0), (1, 0))) -> list[tuple[str, str, bytes, int]]:
    out = []
    for c in cells:
        msg = PoseCell.build("world", k, k * 0.02, c, [c[0]], [0], np.zeros((1, 2)),
                                  np.zeros((1, 2)))
        out.append(("pose", KEYS.pose(*c), encode(msg), k))
    out.append(("clock", KEYS.clock(), encode(Clock("world", k, k * 0.02, cells)), k))
    for i in range(2):
        cmd = Command(i, k, k * 0.02, (0.0, 0.0), 0, None, (), (), None, 0, None)
        out.append(("cmd", KEYS.cmd(i), encode(cmd), k))
    return out


def _ticks(items) -> set[tuple[str, int]]:
    return {(topic, decode(topic, p).tick) for topic, _, p, _ in items}


def test_conflation_keeps_newest_tick_trail_ticks_and_every_event():
    c = Conflater(trail_step_s=0.1)  # a trail point every 5 ticks of 0.02 s
    batch = [item for k in range(12) for item in _tick(k)]
    ev = Event("capture", 7, 0.14, "world", {"guardian": 0})
    batch.insert(20, ("event", KEYS.event("capture"), encode(ev), 7))
    out = c.select(batch)
    poses = {k for topic, k in _ticks(out) if topic == "pose"}
    assert poses == {0, 5, 10, 11}  # trail ticks and the newest
    assert {k for topic, k in _ticks(out) if topic == "clock"} == poses
    assert {k for topic, k in _ticks(out) if topic == "cmd"} == {11}  # newest per key only
    assert sum(1 for topic, *_ in out if topic == "cmd") == 2
    assert any(topic == "event" for topic, *_ in out)
    where = [batch.index(item) for item in out]
    assert where == sorted(where)  # arrival order kept
    assert c.skipped == len(batch) - len(out)


def test_a_tick_split_across_two_batches_is_kept_whole():
    c = Conflater(trail_step_s=10.0)
    first = _tick(1)
    out1 = c.select(first[:1])  # only the first cell of tick 1 has arrived
    out2 = c.select(first[1:] + _tick(2)[:1])  # the rest of tick 1, and tick 2 begins
    kept = _ticks(out1 + out2)
    assert ("pose", 1) in kept and ("clock", 1) in kept  # tick 1 completes
    assert ("pose", 2) in kept


def test_add_foxglove_arg():
    p = argparse.ArgumentParser()
    add_foxglove_arg(p)
    assert p.parse_args([]).foxglove is None
    assert p.parse_args(["--foxglove"]).foxglove == VIEWER_PORT
    assert p.parse_args(["--foxglove", "9000"]).foxglove == 9000
    with pytest.raises(SystemExit):
        p.parse_args(["--foxglove", "70000"])


def test_spawn_wait_and_stop_a_viewer(swarm_name):
    ep = endpoint()
    port = free_tcp_port()
    rule = viewer_qos([viewer_zid(swarm_name, port)])
    with open_session(make_config("router", listen=[ep], extra=rule)) as router:
        proc = spawn_viewer(swarm_name, ep, port=port, scenario=load_scenario("static"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
        try:
            wait_viewer(router, swarm_name, timeout=30, proc=proc)
            line = proc.stdout.readline().decode()
            assert line.startswith(f"foxglove viewer: ws://127.0.0.1:{port} ")
            assert f"zenoh id {viewer_zid(swarm_name, port)})" in line
        finally:
            code = stop_viewer(proc)
        assert code == 0
        assert '"received"' in proc.stderr.read().decode()  # its summary line
        with pytest.raises(TransportError, match="needs a --connect"):
            spawn_viewer(swarm_name, [])


def test_a_busy_port_is_one_line_and_exit_2(swarm_name):
    import socket

    ep = endpoint()
    with open_session(make_config("router", listen=[ep])), socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "agent.cli", "view", "--swarm", swarm_name,
                            "--connect", ep, "--port", str(busy)], capture_output=True,
                           text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if "error" in ln]
    assert len(lines) == 1 and f"127.0.0.1:{busy}" in lines[0] and "port" in lines[0]

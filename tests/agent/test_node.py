"""The agent process against a pose source driven by the test (real Zenoh, a real process).

The test hosts the router and plays the world with `agent.pose_server.PoseServer`, so it can
place bodies where it wants, jump a guardian across cells, publish garbage, reorder a clock and
its cells, and change live parameters with the real `mosquito param`.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys

import msgpack
import numpy as np
import pytest
import zenoh

from agent.cells import cell_of
from agent.config import load_scenario
from agent.keys import Keys
from agent.messages import Clock, Command, Param, PoseCell, decode, encode
from agent.perception import Kind, Phase
from agent.pose_server import PoseServer
from agent.transport import make_config, open_session
from tests.support import ROOT, endpoint, wait_for

INTRUDER = 1000


class Hub:
    """A router on a free port and a client session that plays the pose source."""

    def __init__(self, swarm: str, scenario: str):
        self.ep = endpoint()
        self.keys = Keys(swarm)
        self.scenario = load_scenario(scenario)
        self.router = open_session(make_config("router", listen=[self.ep]))
        self.s = open_session(make_config("client", connect=[self.ep]))
        self.server = PoseServer(self.s, self.keys, "test")
        self.cmds: queue.Queue = queue.Queue()
        self.sub = self.s.declare_subscriber(self.keys.cmd_all(), zenoh.handlers.Callback(
            lambda smp: self.cmds.put(decode("cmd", smp.payload.to_bytes())),
            indirect=False))

    def cells(self, tick: int, bodies: dict[int, tuple[float, float]],
              untracked: frozenset[int] = frozenset()) -> list[PoseCell]:
        by_cell: dict = {}
        for i in sorted(bodies):
            by_cell.setdefault(cell_of(np.array(bodies[i]), self.scenario.cell_size),
                               []).append(i)
        out = []
        for cell in sorted(by_cell):
            ids = by_cell[cell]
            kinds = [Kind.INTRUDER if i == INTRUDER else Kind.GUARDIAN for i in ids]
            pos = np.array([bodies[i] for i in ids], dtype=float)
            valid = [i not in untracked for i in ids] if untracked else []
            out.append(PoseCell.build("test", tick, tick * 0.02, cell, ids, kinds, pos,
                                           np.zeros_like(pos), valid))
        return out

    def start(self, procs, gid: int = 0, scenario: str = "fig5"):
        p = procs.start(["agent", "--id", str(gid), "--swarm", self.keys.swarm, "--config",
                         scenario, "--connect", self.ep])
        key = self.keys.alive("agent", gid)
        wait_for(lambda: any(r.ok is not None
                             for r in self.s.liveliness().get(key, timeout=1.0)),
                 30, f"liveliness token {key}")
        return p

    def tick(self, tick: int, bodies, clock_first: bool = False,
             untracked: frozenset[int] = frozenset()) -> Command:
        cells = self.cells(tick, bodies, untracked)
        if clock_first:  # cells after their clock: the agent must wait for them
            self.server.serve(tick, tick * 0.02, cells)
            self.s.put(self.keys.clock(), encode(Clock(
                "test", tick, tick * 0.02, tuple(c.cell for c in cells))))
            for c in cells:
                self.s.put(self.keys.pose(*c.cell), encode(c))
        else:
            self.server.publish(tick, tick * 0.02, cells)
        cmd = self.cmds.get(timeout=20)
        assert cmd.tick == tick
        return cmd

    def close(self) -> None:
        self.sub.undeclare()
        self.server.close()
        self.s.close()
        self.router.close()


@pytest.fixture
def hub(swarm_name, request):
    h = Hub(swarm_name, getattr(request, "param", "fig5"))
    yield h
    h.close()


def _final(p: subprocess.Popen, sig=signal.SIGINT) -> dict:
    p.send_signal(sig)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 0, err.decode()
    return json.loads(out.decode().strip().splitlines()[-1])


def test_garbage_is_dropped_and_counted_and_late_cells_are_waited_for(hub, procs):
    bodies = {0: (0.3, 0.3), 1: (0.9, 0.3), INTRUDER: (5.0, 5.0)}  # 1 at 0.6 m: rho_p < d < rho_a
    hub.server.serve(0, 0.0, hub.cells(0, bodies))
    p = hub.start(procs)
    bad_shape = msgpack.packb({"v": 1, "src": "x", "tick": 0, "t": 0.0, "cell": [0, 0],
                               "ids": [0], "kinds": [0], "pos": b"\0" * 8, "vel": b"\0" * 16})
    hub.s.put(hub.keys.pose(0, 0), b"\x00 certainly not msgpack")
    hub.s.put(hub.keys.pose(1, 0), bad_shape)
    cmd = hub.tick(0, bodies)
    assert (0, 0, 0) in cmd.inputs and cmd.known_in == () and cmd.target is None
    cmd = hub.tick(1, bodies, clock_first=True)
    assert cmd.known_in == ()  # guardian 1 is perceived (A1) but never identified (A2)
    assert {(c[0], c[1]) for c in cmd.inputs} == {(0, 0)}
    assert np.all(np.isfinite(cmd.acc))
    near = {0: (0.3, 0.3), 1: (0.6, 0.3), INTRUDER: (5.0, 5.0)}  # 1 within rho_p, not tracked
    cmd = hub.tick(2, near, untracked=frozenset({1}))
    assert cmd.phase == Phase.SWARMING
    assert hub.tick(3, near).known_in == ()  # untracked at tick 2: not identified then
    cmd = hub.tick(4, near, untracked=frozenset({0}))  # mocap lost the vehicle itself
    assert cmd.known_in == (1,)  # identified at tick 3, tracked again
    assert cmd.phase == Phase.FAILSAFE and cmd.acc == (0.0, 0.0)
    final = _final(p, signal.SIGTERM)
    c = final["counters"]
    assert final["end"] == "signal"
    assert c["dropped_malformed"] == 2 and c["dropped"] == 2
    assert c["out_of_range_samples"] == 0
    assert c["hidden_identities"] == 2  # guardian 1, at ticks 0 and 1
    assert c["untracked_bodies"] == 2 and c["own_pose_untracked"] == 1
    assert c["published"] == 5 and c["cells_fetched"] == 0 and c["cells_late"] == 0


def test_a_jump_beyond_the_subscribed_cells_fetches_them_and_resubscribes(hub, procs):
    far = {0: (0.3, 0.3), 1: (6.4, 0.3), INTRUDER: (-9.0, -9.0)}
    hub.server.serve(0, 0.0, hub.cells(0, far))
    p = hub.start(procs)
    cmd = hub.tick(0, far)
    assert {(c[0], c[1]) for c in cmd.inputs} == {(0, 0)}
    jumped = {0: (6.0, 0.3), 1: (6.4, 0.3), INTRUDER: (-9.0, -9.0)}  # cells (4, 0) and (5, 0)
    cmd = hub.tick(1, jumped)
    assert {(c[0], c[1], c[2]) for c in cmd.inputs} == {(4, 0, 1), (5, 0, 1)}
    cmd = hub.tick(2, jumped)
    assert cmd.known_in == (1,)  # the fetched neighbour was perceived and identified (0.4 m)
    hub.tick(3, jumped)
    c = _final(p)["counters"]
    assert c["cells_fetched"] == 2  # its own cell and (5, 0), at tick 1 only
    assert c["resubscribes"] == 1
    assert c["out_of_range_samples"] == 0


def _param(hub, *argv) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.cli", "param", "--swarm",
                           hub.keys.swarm, "--connect", hub.ep, *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("hub", ["testbed"], indirect=True)
def test_live_parameters_apply_from_the_next_tick_and_bad_ones_are_refused(hub, procs):
    bodies = {0: (0.5, 0.2), INTRUDER: (-9.0, -9.0)}
    hub.server.serve(0, 0.0, hub.cells(0, bodies))
    p = hub.start(procs, scenario="testbed")
    first = hub.tick(0, bodies)
    assert first.h_des == 0.8 and first.param_seq == 0 and first.gains == {}
    r = _param(hub, "h_des", "-0.5")
    assert r.returncode == 0, r.stderr
    assert "applied by 1 of 1 agents" in r.stdout
    cmd = hub.tick(1, bodies)
    assert cmd.h_des == -0.5 and cmd.param_seq > 0
    assert not np.allclose(cmd.acc, first.acc)  # eq. (16) turned the other way
    r = _param(hub, "c", "50")  # eq. (3): c < u_max / rho_a = 10
    assert r.returncode == 2 and "refused c = 50" in r.stderr
    seq = cmd.param_seq + 1  # straight on the wire this time; the agent acknowledges by status
    acks = queue.Queue()
    sub = hub.s.declare_subscriber(hub.keys.status(0), zenoh.handlers.Callback(
        lambda smp: acks.put(decode("status", smp.payload.to_bytes())), indirect=False))
    hub.s.put(hub.keys.param("k_avoid"), encode(Param("k_avoid", 1.5, seq)))
    while acks.get(timeout=20).counters["param_seq"] != seq:
        pass
    sub.undeclare()
    cmd2 = hub.tick(2, bodies)
    assert cmd2.gains == {"k_avoid": 1.5} and cmd2.h_des == -0.5 and cmd2.param_seq > cmd.param_seq
    c = _final(p)["counters"]
    assert c["params_applied"] == 2 and c["params_rejected"] == 1

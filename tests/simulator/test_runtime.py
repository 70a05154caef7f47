"""The swarm runtime through the whole process stack: launcher, router, world, N agents.

Real processes and real Zenoh; each test has its own ports and swarm name. An observer session
on a router the test hosts sees every sample the processes exchange, so the tests check the
paper's properties on what actually crossed the wire.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import zenoh

from agent.cells import cell_of, neighbourhood
from agent.config import load_scenario
from agent.errors import ConfigError, WireError
from agent.keys import Keys
from agent.messages import INTRUDER_ID, PoseCell, Status, decode
from agent.perception import update_identity
from agent.transport import make_config, open_session
from simulator.launcher import RunOptions, run
from tests.support import ROOT, endpoint, pid_alive, wait_for


class Observer:
    """A router hosted by the test, and a client that keeps every command, cell and status."""

    def __init__(self, swarm: str):
        self.ep = endpoint()
        self.keys = Keys(swarm)
        self.router = open_session(make_config("router", listen=[self.ep]))
        self.s = open_session(make_config("client", connect=[self.ep]))
        self.lock = threading.Lock()
        self.cmds: dict[tuple[int, int], bytes] = {}
        self.cells: dict[int, list[PoseCell]] = defaultdict(list)
        self.status: dict[int, Status] = {}
        self.ticks = 0
        cb = zenoh.handlers.Callback
        self.subs = [
            self.s.declare_subscriber(self.keys.cmd_all(), cb(self._cmd, indirect=False)),
            self.s.declare_subscriber(self.keys.pose_all(), cb(self._pose, indirect=False)),
            self.s.declare_subscriber(self.keys.status_all(), cb(self._status, indirect=False)),
            self.s.declare_subscriber(self.keys.clock(), cb(self._clock, indirect=False)),
        ]

    def _cmd(self, smp) -> None:
        payload = smp.payload.to_bytes()
        c = decode("cmd", payload)
        with self.lock:
            self.cmds[(c.id, c.tick)] = payload

    def _pose(self, smp) -> None:
        try:
            c = decode("pose", smp.payload.to_bytes())
        except WireError:
            return
        with self.lock:
            self.cells[c.tick].append(c)

    def _status(self, smp) -> None:
        st = decode("status", smp.payload.to_bytes())
        with self.lock:
            self.status[st.id] = st

    def _clock(self, smp) -> None:
        self.ticks = decode("clock", smp.payload.to_bytes()).tick + 1

    def commands(self) -> dict[tuple[int, int], dict]:
        """(id, tick) -> the command's fields, without the wall-clock stamp."""
        out = {}
        for key, payload in self.cmds.items():
            d = dict(decode("cmd", payload).__dict__)
            d.pop("stamp")
            out[key] = d
        return out

    def positions(self, tick: int) -> dict[int, np.ndarray]:
        return {i: p for c in self.cells[tick] for i, p in zip(c.ids, c.positions, strict=True)}

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.s.close()
        self.router.close()


@pytest.fixture
def observer(swarm_name):
    obs = Observer(swarm_name)
    yield obs
    obs.close()


def _run(obs: Observer, scenario, **kw) -> dict:
    return run(RunOptions(scenario=str(scenario), swarm=obs.keys.swarm, connect=[obs.ep], **kw))


def test_a_bad_scenario_is_refused_before_anything_starts(tmp_path):
    before = _children(os.getpid())
    with pytest.raises(ConfigError, match="swarm.n = 0"):
        run(RunOptions(scenario="fig5", agents=0))
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "agent/scenarios/static.toml").read_text().replace("c = 0.9", "c = 2.0"))
    r = subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", str(bad)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "eq. (3)" in r.stderr
    assert _children(os.getpid()) == before


def test_perception_in_the_transport_and_a2_through_the_stack(observer):
    """No agent is sent a cell outside its 3 x 3 block; identities only per (A2)."""
    s = _run(observer, "fig5", agents=5, seed=2, duration=9.0)
    sc = load_scenario("fig5", {"swarm.n": 5, "seed": 2})
    assert s["ticks"] == 450 and s["agents_lost"] == [] and s["samples_dropped"] == 0
    totals = s["agent_totals"]
    assert totals["out_of_range_samples"] == 0
    assert totals["resubscribes"] > 0  # they did cross cell borders
    assert totals["hidden_identities"] > 0  # bodies within rho_a but not identified
    assert totals["cells_fetched"] == 0 and totals["ticks"] == 5 * 450
    cmds = observer.commands()
    p = sc.perception
    identified = 0
    for g in range(5):
        known: set[int] = set()
        for k in range(450):
            c = cmds[(g, k)]
            assert set(c["known_in"]) == known, (g, k)  # memory = (A2) on the true distances
            pos = observer.positions(k)
            own = pos[g]
            block = neighbourhood(cell_of(observer.positions(k - 1)[g] if k else own,
                                                    sc.cell_size))
            assert {(x, y) for x, y, _ in c["inputs"]} <= block  # only its cells
            assert all(t == k for _, _, t in c["inputs"])
            ids = np.array([i for i in sorted(pos) if i != g])
            d = np.array([np.linalg.norm(pos[i] - own) for i in ids])
            now = update_identity(d, np.isin(ids, list(known)), p.rho_p, p.rho_a)
            known = {int(i) for i in ids[now]}
            assert c["target"] is None or c["target"] in known
            identified += len(known)
    assert identified > 0
    if s["captured"]:
        assert cmds[(s["capturer"], 449)]["target"] in (INTRUDER_ID, None)


def test_lockstep_runs_are_deterministic_per_seed(swarm_name):
    runs = []
    for i, seed in enumerate((7, 7, 8)):
        obs = Observer(f"{swarm_name}-{i}")
        try:
            summary = _run(obs, "fig5", agents=4, seed=seed, duration=3.0)
            runs.append((summary, obs.commands()))
        finally:
            obs.close()
    (s1, c1), (s2, c2), (s3, c3) = runs
    assert len(c1) == 4 * 150 and c1.keys() == c2.keys() == c3.keys()
    assert c1 == c2  # tick for tick, every field but the wall-clock stamp
    assert c1 != c3
    assert sum(c1[k]["acc"] != c3[k]["acc"] for k in c1) > 500
    for key in ("ticks", "captured", "closest_approach_m", "closest_to_origin_m"):
        assert s1[key] == s2[key]


def test_static_swarm_captures_in_r3(observer):
    s = _run(observer, "static", agents=3, duration=8.0)
    sc = load_scenario("static")
    assert sc.gamma > 2 / (1 - sc.alpha)  # Cor. 1: R3
    assert s["captured"] is True and s["capturer"] == 0
    assert 3.0 < s["t_capture_s"] < 3.0 + sc.timing.capture_hold_s + 0.5
    assert s["closest_approach_m"] < sc.perception.rho_p
    assert s["agents_lost"] == [] and s["samples_dropped"] == 0


def test_static_swarm_below_gamma_one_never_captures(observer, tmp_path):
    text = (ROOT / "agent" / "scenarios" / "static.toml").read_text()
    slow = tmp_path / "static_r1.toml"
    slow.write_text(text.replace("gamma = 5.0", "gamma = 0.8"))
    assert load_scenario(slow).gamma < 1  # Prop. 1: R1
    s = _run(observer, slow, agents=3, duration=8.0)
    assert s["captured"] is False and s["capturer"] is None and s["t_capture_s"] is None
    assert s["pursuers"] == [0]  # guardian 0 did chase it, and lost it
    assert s["closest_approach_m"] < 0.5


def _launch(procs, *argv):
    return procs.start(["agent.cli", "run", "--json", *argv])


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _wait_line(stream, text: str, timeout: float = 60.0) -> str:
    box: list[str] = []

    def reader():
        for line in iter(stream.readline, b""):
            box.append(line.decode())
            if text in line.decode():
                return

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    t.join(timeout)
    assert box and text in box[-1], f"no line with {text!r}: {''.join(box)[-2000:]}"
    return "".join(box)


def test_sigint_to_the_launcher_leaves_no_child(procs, swarm_name):
    p = _launch(procs, "--scenario", "fig5", "--agents", "3", "--duration", "60",
                "--realtime", "--swarm", swarm_name)
    _wait_line(p.stderr, "agents up")
    kids = _children(p.pid)
    assert len(kids) == 4  # the world and 3 agents
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err.decode()
    wait_for(lambda: not any(pid_alive(k) for k in kids), 15, "every child to exit")
    summary = json.loads(out.decode().strip().splitlines()[-1])
    assert summary["interrupted"] is True and summary["mode"] == "realtime"


def test_kill_9_of_one_agent_is_survived_and_garbage_is_counted(procs, swarm_name):
    port = endpoint().rsplit(":", 1)[1]
    p = _launch(procs, "--scenario", "fig5", "--agents", "4", "--seed", "3", "--duration",
                "10", "--port", port, "--swarm", swarm_name)
    _wait_line(p.stderr, "agents up")
    keys = Keys(swarm_name)
    s = open_session(make_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        ticks = [0]
        sub = s.declare_subscriber(keys.clock(), zenoh.handlers.Callback(
            lambda smp: ticks.__setitem__(0, decode("clock", smp.payload.to_bytes()).tick),
            indirect=False))
        wait_for(lambda: ticks[0] >= 50, 60, "the run to reach tick 50")
        victim = next(k for k in _children(p.pid)
                      if b"--id\x002\x00" in Path(f"/proc/{k}/cmdline").read_bytes())
        os.kill(victim, signal.SIGKILL)
        for cx in range(-3, 3):  # garbage on every pose cell near O, and on a command key
            for cy in range(-3, 3):
                s.put(keys.pose(cx, cy), b"\xc1garbage")
        s.put(keys.cmd(0), b"\xc1garbage")
        out, err = p.communicate(timeout=120)
        sub.undeclare()
    finally:
        s.close()
    assert p.returncode == 0, err.decode()
    summary = json.loads(out.decode().strip().splitlines()[-1])
    assert summary["ticks"] == 500  # the run completed
    assert summary["agents_lost"] == [2]
    assert "agent 2 lost" in err.decode()
    per = summary["per_agent"]
    for g in ("0", "1", "3"):
        assert per[g]["ticks"] == 500  # the others kept flying
    assert per["2"]["ticks"] < 500
    assert summary["dropped_by"]["world"] == 1
    assert summary["dropped_by"]["agents"] >= 1
    assert summary["samples_dropped"] == 1 + summary["dropped_by"]["agents"]


def test_fig5_cli_json_summary():
    r = subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", "fig5",
                        "--agents", "12", "--seed", "1", "--duration", "20", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("agents", "ticks", "sim_time_s", "captured", "capturer", "t_capture_s",
                "closest_approach_m", "agents_lost", "samples_dropped", "seed"):
        assert key in s
    assert s["agents"] == 12 and s["ticks"] == 1000 and s["sim_time_s"] == pytest.approx(20.0)
    assert s["seed"] == 1 and s["agents_lost"] == [] and s["samples_dropped"] == 0
    assert s["agent_totals"]["out_of_range_samples"] == 0
    assert s["agent_totals"]["ticks"] == 12 * 1000
    assert (s["capturer"] is None) == (not s["captured"]) == (s["t_capture_s"] is None)

"""Nothing outlives its run: kill -9 of `mosquito run` or `mosquito hil` leaves no process.

Real runs, killed with SIGKILL once they are under way (a signal: the "agents up" line, then
clock ticks seen by this test's own Zenoh subscriber on the run's router), so the launcher runs
no teardown at all. Every child has the launcher as its lifeline parent (`agent.lifeline`): it
gets SIGTERM from itself the moment the launcher is gone and runs its own teardown, the recorder
finishing its MCAP file. Checked: no process of the run is left, the file is finished and holds
the clock up to the kill (docs/runtime.md, "Who ends with whom").
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest
import zenoh

from agent import lifeline
from agent.config import load_scenario, scenario_toml, with_overrides
from agent.keys import Keys
from agent.messages import decode
from agent.transport import free_tcp_port, make_config, open_session
from logs.info import describe
from logs.reader import open_log, recorder_summary
from simulator.supervise import kill_group
from tests.support import (
    StreamLines,
    descendants,
    live_processes,
    pid_alive,
    still_running,
    wait_for,
)

GONE_S = 10.0
"""the issue asks for every process gone within 5 s of the kill; the lifeline's own budget is
GRACE_S (3 s) after it notices (at once by PR_SET_PDEATHSIG, else within POLL_S); 10 s absorbs
the stalls of a loaded 2-core machine, and `BUDGET_S` checks the lifeline's bound loosely"""
BUDGET_S = lifeline.GRACE_S + 1.0 + 1.5
"""GRACE_S, then one POLL_S and the reaping, plus 1.5 s of machine stalls"""
RATE_HZ = 50
"""the static scenario's tick rate (dt = 20 ms), in real time"""
FLUSH_TICKS = int(0.5 * RATE_HZ)
"""ticks in the recorder's flush interval (0.5 s): what the issue allows to be lost"""
UNDER_WAY = 50


def _clock_watch(endpoint: str, swarm: str):
    """A client session on the run's router and the newest clock tick it has seen."""
    session = open_session(make_config("client", [endpoint]))
    newest = [-1]

    def on_clock(sample) -> None:
        newest[0] = max(newest[0], decode("clock", sample.payload.to_bytes()).tick)

    session.declare_subscriber(Keys(swarm).clock(),
                               zenoh.handlers.Callback(on_clock, indirect=False))
    return session, newest


def _kill_and_time(pid: int, gone) -> float:
    """SIGKILL `pid`, then seconds until `gone()` is true (AssertionError after GONE_S)."""
    t0 = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    wait_for(gone, GONE_S, "every process of the run to end")
    return time.monotonic() - t0


def _roles(found: dict[int, str]) -> list[str]:
    """The module each process of a run runs (`-m X`), sorted."""
    out = []
    for cmd in found.values():
        words = cmd.split()
        out.append(words[words.index("-m") + 1] if "-m" in words else words[0])
    return sorted(out)


def _last_recorded_clock(path: Path) -> int:
    log = open_log(path)
    return max(decode("clock", m.data).tick for _, _, m in log.wire_messages(["clock"]))


@pytest.mark.parametrize("how", ["hosted", "foxglove", "connect"])
def test_kill_9_of_mosquito_run_leaves_no_process_and_a_finished_recording(
        procs, swarm_name, tmp_path, how):
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = None
    if how == "connect":  # an external router, which is not the run's and stays up
        router = procs.start(["agent.cli", "router", "--port", str(port)], text=True)
        StreamLines(router.stdout, router).wait("listening")
    where = ["--connect", endpoint] if how == "connect" else ["--port", str(port)]
    if how == "foxglove":
        where += ["--foxglove", str(free_tcp_port())]
    record, logs = tmp_path / "run.mcap", tmp_path / "logs"
    p = procs.start(["agent.cli", "run", "--scenario", "static", "--agents", "2", "--duration",
                     "600", "--realtime", "--swarm", swarm_name, "--record", str(record),
                     "--logs", str(logs), *where], text=True)
    StreamLines(p.stderr, p).wait("agents up")
    session, newest = _clock_watch(endpoint, swarm_name)
    try:
        wait_for(lambda: newest[0] >= UNDER_WAY, 60, f"tick {UNDER_WAY} on the router")
        children = {pid: cmd for pid, cmd in live_processes(swarm_name).items() if pid != p.pid}
        expected = ["agent", "agent", "logs.recorder", "simulator"]
        if how == "foxglove":
            expected = sorted([*expected, "logs.foxglove_live"])
        assert _roles(children) == expected, children
        seen = newest[0]  # the world had published at least this tick when the kill came
        took = _kill_and_time(p.pid, lambda: not live_processes(swarm_name))
    finally:
        session.close()
    print(f"{how}: every child gone {took:.2f} s after the kill; tick {seen} seen before it")
    assert took <= BUDGET_S, f"the lifeline's budget is GRACE_S = {lifeline.GRACE_S} s"
    if router is not None:
        assert pid_alive(router.pid)  # hand-started: the run's end is not its end
    # each child ended through its own teardown (its last line), not the lifeline's SIGKILL
    out = {f.stem: f.read_text() for f in logs.glob("*.out")}
    assert '"ticks"' in out["world"] and '"received"' in out["recorder"], out
    assert all('"end"' in out[f"agent{i}"] for i in range(2)), out
    if how == "foxglove":
        assert '"rendered"' in (logs / "viewer.err").read_text()
    # the recording is finished, stopped by SIGTERM (the lifeline's), and nothing before the
    # kill is lost beyond the recorder's flush interval
    log = open_log(record)
    assert log.finished and describe(log)["state"] == "finished"
    assert recorder_summary(log)["stop_reason"] == "SIGTERM"
    last = _last_recorded_clock(record)
    print(f"{how}: last recorded clock tick {last}, {seen - last} before the last one seen")
    assert last >= seen - FLUSH_TICKS, (last, seen)
    if how == "connect":  # the router lives on: the world's last word reached the recorder
        ends = [decode("event", m.data).data for _, args, m in log.wire_messages(["event"])
                if args == ("run_end",)]
        assert len(ends) == 1 and ends[0]["interrupted"] is True, ends
        print(f"connect: run_end recorded, agents_lost {ends[0]['agents_lost']}")


def test_kill_9_of_the_hil_runner_leaves_no_process(procs, tmp_path):
    """Fake Motive (the plant), fake Arduinos, ground station, agents and recorder: all end."""
    scenario = with_overrides(load_scenario("testbed"), {"swarm.n": 2,
                                                          "timing.duration_s": 600.0})
    path = tmp_path / "two.toml"
    path.write_text(scenario_toml(scenario))
    record, logs = tmp_path / "hil.mcap", tmp_path / "logs"
    p = procs.start(["agent.cli", "hil", "--scenario", str(path), "--logs", str(logs),
                     "--record", str(record)], text=True)
    StreamLines(p.stderr, p).wait("hil: 2 vehicles")  # everything up, the flight begins
    seen = descendants(p.pid)
    found = {pid: cmd for pid, cmd in live_processes(str(logs)).items() if pid != p.pid}
    # every child but the fake Arduinos names the log directory
    assert _roles(found) == ["agent", "agent", "agent.cli", "ground_station.hil.fake_motive",
                             "logs.recorder"], found
    assert len(seen) == len(found) + 2, seen  # and the two Arduinos
    took = _kill_and_time(p.pid, lambda: not still_running(seen))
    print(f"hil: every child gone {took:.2f} s after the kill")
    assert not live_processes(str(logs))
    assert took <= BUDGET_S
    # each ended through its own teardown (its last line), not the lifeline's SIGKILL
    out = {f.name: f.read_text() for f in logs.glob("*.out")}
    out.update({f.name: f.read_text() for f in logs.glob("*.err")})
    assert all('"end"' in out[f"agent{i}.out"] for i in range(2)), out
    assert '"event": "end"' in out["plant.out"] and '"received"' in out["recorder.out"], out
    assert out["ground_station.out"].strip().splitlines()[-1].startswith("{"), out
    assert all("fake-arduino:" in out[f"arduino{i}.err"] for i in range(2)), out
    log = open_log(record)
    assert log.finished and recorder_summary(log)["stop_reason"] == "SIGTERM"


def test_a_viewer_spawned_by_a_command_ends_with_it(procs, swarm_name, tmp_path):
    """`spawn_viewer` (used by `mosquito replay --foxglove` and `mosquito ground-station
    --foxglove`) makes the viewer a lifeline child of the command that spawns it."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = procs.start(["agent.cli", "router", "--listen", endpoint], text=True)
    StreamLines(router.stdout, router).wait("listening")
    code = ("import json, sys, time\n"
            "from simulator.viewer import spawn_viewer\n"
            f"v = spawn_viewer({swarm_name!r}, {endpoint!r}, {free_tcp_port()}, "
            "stdout=sys.stderr)\n"
            "print(json.dumps({'viewer': v.pid}), flush=True)\n"
            "time.sleep(600)\n")
    parent = procs.start([sys.executable, "-c", code], python_module=False, text=True)
    viewer = json.loads(StreamLines(parent.stdout).wait('"viewer"'))["viewer"]
    session = open_session(make_config("client", [endpoint]))
    try:
        from simulator.viewer import wait_viewer

        wait_viewer(session, swarm_name, timeout=60.0)
    finally:
        session.close()
    took = _kill_and_time(parent.pid, lambda: not pid_alive(viewer))
    assert took <= BUDGET_S


def test_what_a_test_starts_ends_with_the_test_process(procs, tmp_path):
    """`tests.support.Procs.start` names the test process as the lifeline parent: a killed
    pytest (a CI timeout) leaves nothing running; `lifeline=False` starts one as by hand."""
    child = ("import json, os, time\n"
             "from agent import lifeline\n"
             "print(json.dumps({'pid': os.getpid(), 'parent': lifeline.install()}), flush=True)\n"
             "time.sleep(600)\n")
    code = ("import json, sys, time\n"
            "from tests.support import Procs\n"
            "procs = Procs()\n"
            "kept = procs.start([sys.executable, '-c', sys.argv[1]], python_module=False)\n"
            "alone = procs.start([sys.executable, '-c', sys.argv[1]], python_module=False, "
            "lifeline=False)\n"
            "lines = [json.loads(p.stdout.readline()) for p in (kept, alone)]\n"
            "print(json.dumps(lines), flush=True)\n"
            "time.sleep(600)\n")
    parent = procs.start([sys.executable, "-c", code, child], python_module=False, text=True)
    kept, alone = json.loads(StreamLines(parent.stdout, parent).wait("pid"))
    try:
        assert kept["parent"] == parent.pid and alone["parent"] is None
        took = _kill_and_time(parent.pid, lambda: not pid_alive(kept["pid"]))
        assert took <= BUDGET_S and pid_alive(alone["pid"])  # started as by hand: lives on
    finally:
        for pid in (kept["pid"], alone["pid"]):
            kill_group(pid, signal.SIGKILL)

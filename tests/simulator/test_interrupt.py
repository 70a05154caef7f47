"""An interrupted `mosquito run` says so and counts as lost only the agents lost before it.

Real runs (`mosquito run --json`, a world and a few agents over a hosted router): SIGTERM or
Ctrl-C (SIGINT) once the run is under way (tick 50 seen on the router), then the summary. The
teardown used to stop the agents first, so the world, still running, declared every one of them
lost: `agents lost: 0, 1, 2` for a run that lost none.
"""

from __future__ import annotations

import json
import signal
import subprocess

import pytest
import zenoh

from agent.keys import Keys
from agent.messages import decode
from agent.transport import free_tcp_port, make_config, open_session
from simulator.launcher import format_summary
from tests.support import StreamLines, wait_for

AGENTS = 3
UNDER_WAY = 50
"""the tick after which the run is under way: every agent has answered that many ticks"""


def _launch(procs, swarm: str, port: int, *args: str) -> tuple[subprocess.Popen, StreamLines]:
    p = procs.start(["agent.cli", "run", "--scenario", "static", "--agents", str(AGENTS),
                     "--swarm", swarm, "--port", str(port), "--json", *args], text=True)
    return p, StreamLines(p.stderr, p)


def _clock_ticks(session, swarm: str) -> tuple[list[int], object]:
    """The newest clock tick seen on the router (a one-element list) and its subscriber."""
    newest = [-1]

    def on_clock(sample) -> None:
        newest[0] = max(newest[0], decode("clock", sample.payload.to_bytes()).tick)

    sub = session.declare_subscriber(Keys(swarm).clock(),
                                     zenoh.handlers.Callback(on_clock, indirect=False))
    return newest, sub


def _summary(p: subprocess.Popen, lines: StreamLines) -> dict:
    p.wait(timeout=60)  # the launcher bounds its own teardown
    out = p.stdout.read()  # (stderr is the reader thread's)
    assert out.strip(), f"no summary on stdout:\n{lines.text()[-3000:]}"
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_an_interrupted_run_says_so_and_loses_no_agent(procs, swarm_name, sig):
    port = free_tcp_port()
    p, lines = _launch(procs, swarm_name, port, "--duration", "600")
    lines.wait("agents up")
    session = open_session(make_config("client", [f"tcp/127.0.0.1:{port}"]))
    try:
        newest, _sub = _clock_ticks(session, swarm_name)
        wait_for(lambda: newest[0] >= UNDER_WAY, 60, f"tick {UNDER_WAY}")
        p.send_signal(sig)
        s = _summary(p, lines)
    finally:
        session.close()
    assert p.returncode == 130
    name = signal.Signals(sig).name
    assert s["interrupted"] is True and s["signal"] == name, s
    assert s["agents_lost"] == [] and s["agents_rejoined"] == [], s
    assert UNDER_WAY <= s["ticks"] < 30_000
    assert s["stop_reason"] == f"interrupted by {name} at tick {s['ticks']} of 30000"
    # every agent answered up to the interruption and ended cleanly, nobody declared it lost
    assert sorted(s["per_agent"]) == [str(i) for i in range(AGENTS)]
    assert all(a["ticks"] >= UNDER_WAY for a in s["per_agent"].values()), s["per_agent"]
    text = format_summary(s)
    assert "agents lost before the interruption: none;" in text
    assert text.endswith(f"interrupted by {name} at tick {s['ticks']} of 30000")
    assert f"mosquito run: interrupted ({name}), tearing down" in lines.text()


def test_an_agent_lost_before_the_interruption_is_still_listed(procs, swarm_name, tmp_path):
    faults = tmp_path / "kill.toml"
    faults.write_text('[[fault]]\nkind = "kill"\nagents = [1]\nat_s = 0.5\n')
    port = free_tcp_port()
    p, lines = _launch(procs, swarm_name, port, "--duration", "600", "--faults", str(faults))
    lines.wait("agent 1 lost")  # the launcher's line for the world's agent_lost event
    session = open_session(make_config("client", [f"tcp/127.0.0.1:{port}"]))
    try:
        newest, _sub = _clock_ticks(session, swarm_name)
        wait_for(lambda: newest[0] >= UNDER_WAY, 60, f"tick {UNDER_WAY}")
        p.send_signal(signal.SIGTERM)
        s = _summary(p, lines)
    finally:
        session.close()
    assert p.returncode == 130
    assert s["interrupted"] is True and s["signal"] == "SIGTERM"
    assert s["agents_lost"] == [1], s  # the killed one, and not the two the teardown ended
    assert "agents lost before the interruption: 1;" in format_summary(s)


def test_a_run_that_ends_is_not_interrupted(procs, swarm_name):
    p, lines = _launch(procs, swarm_name, free_tcp_port(), "--duration", "1")
    s = _summary(p, lines)
    assert p.returncode == 0, lines.text()[-3000:]
    assert s["interrupted"] is False and s["ticks"] == 50 and s["agents_lost"] == []
    assert "signal" not in s and "stop_reason" not in s
    text = format_summary(s)
    assert "agents lost: none;" in text and "interrupted" not in text

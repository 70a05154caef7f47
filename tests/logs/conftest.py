"""Fixtures of the log tests: a real Zenoh router in the test process, synthetic logs."""

from __future__ import annotations

import json
import subprocess
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from agent.keys import Keys
from agent.transport import make_config
from logs.recorder import Recorder
from tests.logs.publisher import messages
from tests.support import endpoint, unique_swarm, wait_for


@dataclass
class Hub:
    """A router-mode session on a free port, and a counter of every sample it routes."""

    session: zenoh.Session
    endpoint: str
    seen: Counter = field(default_factory=Counter)
    subs: list = field(default_factory=list)

    def count(self, swarm: str) -> None:
        """Count every sample of `swarm` the router sees (proof that it took them)."""
        self.subs.append(self.session.declare_subscriber(
            Keys(swarm).all(), lambda s: self.seen.update([str(s.key_expr)])))

    def alive(self, key: str) -> bool:
        return any(r.ok is not None for r in self.session.liveliness().get(key, timeout=1.0))

    def wait_alive(self, key: str, timeout: float = 30.0) -> None:
        wait_for(lambda: self.alive(key), timeout, f"liveliness token {key}")


@pytest.fixture
def hub() -> Iterator[Hub]:
    ep = endpoint()
    session = zenoh.open(make_config("router", listen=[ep]))
    try:
        yield Hub(session, ep)
    finally:
        session.close()


def read_json_line(p: subprocess.Popen, key: str, timeout: float = 60.0) -> dict:
    """The next JSON line on p's stdout that has `key` (publisher and recorder reports)."""
    import os
    import selectors
    import time

    buf = p.__dict__.setdefault("_json_buf", bytearray())
    fd = p.stdout.fileno()
    sel = selectors.DefaultSelector()
    sel.register(fd, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    try:
        while True:
            while b"\n" in buf:
                i = buf.index(b"\n")
                line = bytes(buf[:i])
                del buf[: i + 1]
                try:
                    data = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(data, dict) and key in data:
                    return data
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(timeout=left):
                break
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            buf.extend(chunk)
    finally:
        sel.close()
    err = p.stderr.read().decode()[-2000:] if p.poll() is not None else ""
    raise AssertionError(f"no JSON line with {key!r} from {p.args}: {err}")


def synthetic_log(path: Path, swarm: str, ticks: int = 50, publishers: int = 3,
                  dt_ns: int = 20_000_000, metadata: dict | None = None) -> list[tuple]:
    """Write a log with the publisher module's traffic, one tick every dt_ns of log time; return
    the (key, log_time, payload) it holds, in order."""
    keys = Keys(swarm)
    rec = Recorder(path, swarm, metadata or {"mode": "realtime"})
    t0 = 1_700_000_000_000_000_000
    out = []
    for tick in range(ticks):
        for gid in range(publishers):
            for i, (key, data) in enumerate(messages(gid, tick, keys)):
                t = t0 + tick * dt_ns + gid * 1000 + i
                rec.push(key, data, t)
                out.append((key, t, data))
    rec.close("test")
    return out


@pytest.fixture
def swarm() -> str:
    return unique_swarm("lg")


def rewrite_log(src: Path, dst: Path, alter) -> None:
    """Copy an MCAP message by message (metadata, channels, times kept), with
    `alter(LogMessage) -> bytes | None` replacing a payload where it returns bytes."""
    from mcap.writer import Writer

    from logs.reader import open_log

    log = open_log(src)
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start(profile=log.profile, library=log.library)
        for name, meta in log.metadata.items():
            if name != "mosquito.recorder":
                w.add_metadata(name, meta)
        schemas, channels = {}, {}
        for cid, ch in log.channels.items():
            if ch.schema_name not in schemas:
                schemas[ch.schema_name] = w.register_schema(ch.schema_name, ch.schema_encoding,
                                                            b"{}" if ch.schema_encoding else b"")
            channels[cid] = w.register_channel(ch.topic, ch.message_encoding,
                                               schemas[ch.schema_name])
        for m in log.messages():
            data = alter(m)
            w.add_message(channels[m.channel_id], m.log_time, m.data if data is None else data,
                          m.publish_time, m.sequence)
        if "mosquito.recorder" in log.metadata:
            w.add_metadata("mosquito.recorder", log.metadata["mosquito.recorder"])
        w.finish()


#: fig5's guardians and gains, with an intruder aimed at guardian 0 early and fast enough to be
#: caught (Gamma = 2): a 4 s, 4-guardian run with a pursuit and a capture (guardian 1, t = 2.04 s
#: at seed 1), short enough to share across the log tests.
CAPTURE_SCENARIO = """\
name = "capture4"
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
[swarm]
n = 4
formation = "orbit"
r_min = 0.3
v_max = 1.2
spin = "random"
[intruder]
gamma = 2.0
aim = "guardian"
aim_guardian = 0
arrival_s = 1.5
[timing]
dt = 0.02
duration_s = 4.0
capture_hold_s = 1.0
"""


@dataclass
class RecordedRun:
    path: Path
    summary: dict
    """the launcher's --json summary (run_end, agent counters, the recorder's counts)"""


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory) -> RecordedRun:
    """One real multi-process run (`mosquito run --record`), shared by the log tests."""
    from tests.support import Procs

    d = tmp_path_factory.mktemp("run")
    scenario = d / "capture4.toml"
    scenario.write_text(CAPTURE_SCENARIO)
    path = d / "run.mcap"
    procs = Procs()
    try:
        p = procs.start(["agent.cli", "run", "--scenario", str(scenario), "--seed", "1",
                         "--record", str(path), "--json", "--swarm", unique_swarm("rec")])
        out, err = p.communicate(timeout=180)
    finally:
        procs.close()
    assert p.returncode == 0, err.decode()[-3000:]
    lines = [ln for ln in out.decode().splitlines() if ln.startswith("{")]
    return RecordedRun(path, json.loads(lines[-1]))

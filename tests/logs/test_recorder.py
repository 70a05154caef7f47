"""The recorder: every sample of several publisher processes, a channel per key, crash recovery."""

from __future__ import annotations

import json
import os
import signal
import time
from collections import Counter, defaultdict

import msgpack
import pytest
from mcap.reader import NonSeekingReader, make_reader

from agent.keys import Keys
from agent.messages import Clock, decode, encode
from logs import layout
from logs.reader import open_log, recorder_summary
from logs.recorder import Recorder, stamp_of
from tests.logs.conftest import read_json_line
from tests.support import wait_for


def test_stamp_is_read_from_the_tail_and_malformed_payloads_have_none():
    msg = Clock(src="world", tick=3, t=0.06, cells=((0, 0),), stamp=1_234_567_890_123)
    assert stamp_of(encode(msg)) == 1_234_567_890_123
    small = msgpack.packb({"v": 1, "stamp": 77, "x": 1})  # stamp not last, fits in a fixint
    assert stamp_of(small) == 77
    assert stamp_of(b"\xc1 not msgpack") is None
    assert stamp_of(msgpack.packb([1, 2])) is None
    assert stamp_of(msgpack.packb({"stamp": -5})) is None


def test_in_process_recorder_keeps_bytes_order_and_counts_malformed(tmp_path, swarm):
    keys = Keys(swarm)
    rec = Recorder(tmp_path / "a.mcap", swarm, {"seed": 7, "scenario": {"name": "x"}})
    good = [encode(Clock(src="world", tick=k, t=k * 0.02, cells=(), stamp=10 + k))
            for k in range(100)]
    for k, data in enumerate(good):
        rec.push(keys.clock(), data, 1000 + k)
    rec.push(keys.status(0), b"\xc1 junk", 5000)
    rec.push("elsewhere/key", b"", 6000)
    summary = rec.close("test")
    assert summary["received"] == summary["written"] == 102
    assert summary["no_stamp"] == 2 and summary["foreign_keys"] == 1

    log = open_log(tmp_path / "a.mcap")
    assert log.finished and not log.warnings
    msgs = list(log.messages())
    assert [m.data for m in msgs[:100]] == good
    assert [m.publish_time for m in msgs[:100]] == [10 + k for k in range(100)]
    bad = msgs[100]
    assert bad.data == b"\xc1 junk" and bad.publish_time == bad.log_time == 5000
    assert log.run.seed == 7 and log.run.scenario == {"name": "x"} and log.run.swarm == swarm
    assert recorder_summary(log)["written"] == 102
    schemas = {c.topic: (c.schema_name, c.schema_encoding) for c in log.channels.values()}
    assert schemas[keys.clock()] == ("mosquito.clock", "jsonschema")
    assert schemas["elsewhere/key"] == (layout.UNKNOWN_SCHEMA, "")


def _start_recorder(procs, hub, swarm, out, *extra):
    rec = procs.start(["logs.recorder", "--swarm", swarm, "--out", str(out),
                       "--connect", hub.endpoint, *extra])
    hub.wait_alive(Keys(swarm).alive("recorder", 0))
    return rec


@pytest.mark.slow
def test_records_every_sample_of_several_publisher_processes(procs, hub, swarm, tmp_path):
    out = tmp_path / "run.mcap"
    meta = tmp_path / "meta.json"
    meta.write_text(json.dumps({"seed": 3, "mode": "realtime", "agents": 3}))
    hub.count(swarm)
    rec = _start_recorder(procs, hub, swarm, out, "--metadata-json", str(meta))
    pubs = [procs.start(["tests.logs.publisher", "--swarm", swarm, "--id", str(i), "--count",
                         "400", "--bad", "2", "--hold", "--connect", hub.endpoint])
            for i in range(3)]
    reports = [read_json_line(p, "sent") for p in pubs]
    total = sum(r["sent"] for r in reports)
    wait_for(lambda: sum(hub.seen.values()) >= total, 60, "the router to route every sample")
    os.killpg(rec.pid, signal.SIGINT)
    line = read_json_line(rec, "received")
    assert rec.wait(timeout=30) == 0
    assert line["received"] == line["written"] == total
    assert line["no_stamp"] == 3 * 2

    with open(out, "rb") as f:  # the mcap library's own reader
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        per_key = Counter(ch.topic for _, ch, _ in reader.iter_messages(log_time_order=False))
        meta_records = {m.name: m.metadata for m in reader.iter_metadata()}
    expected = Counter()
    for r in reports:
        expected.update(r["per_key"])
    assert topics == set(expected)  # one channel per key expression
    assert per_key == expected
    assert summary.statistics.message_count == total
    assert {c.message_encoding for c in summary.channels.values()} == {"msgpack"}
    run = meta_records[layout.RUN_METADATA]
    assert run["swarm"] == swarm and run["seed"] == "3" and run["mode"] == "realtime"
    for k in ("package_version", "git_revision", "host", "start_time", "schema_version"):
        assert run[k]
    assert meta_records[layout.RECORDER_METADATA]["written"] == str(total)

    ticks = defaultdict(list)  # per-key order: each publisher's ticks arrive in order
    for m in open_log(out).messages():
        if m.data.startswith(b"\xc1"):
            continue
        topic = m.topic.split("/")[2]
        ticks[m.topic].append(decode(topic, m.data).tick)
        assert m.publish_time <= m.log_time + 1_000_000  # the sender's stamp, same host
    assert all(t == sorted(t) and len(set(t)) == len(t) for t in ticks.values())


@pytest.mark.slow
def test_kill_9_leaves_a_file_readable_up_to_the_last_flush(procs, hub, swarm, tmp_path):
    out = tmp_path / "killed.mcap"
    hub.count(swarm)
    rec = _start_recorder(procs, hub, swarm, out)
    procs.start(["tests.logs.publisher", "--swarm", swarm, "--id", "0", "--forever",
                 "--rate", "200", "--connect", hub.endpoint])
    wait_for(lambda: sum(hub.seen.values()) > 1500, 60, "3 s of traffic")
    seen_before = sum(hub.seen.values())
    killed_ns = time.time_ns()
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)

    log = open_log(out)
    assert log.recovered and not log.finished
    assert any("not finished" in w for w in log.warnings)
    assert log.run is not None and log.run.swarm == swarm  # metadata written first survives
    assert recorder_summary(log) is None
    n = log.message_count
    assert 0 < n <= seen_before + 200
    # at most about a second lost: the writer finishes a chunk every 0.5 s
    assert (killed_ns - log.end_ns) / 1e9 < 1.5
    ticks = defaultdict(list)
    for m in log.messages():
        ticks[m.topic].append(decode(m.topic.split("/")[2], m.data).tick)
    cmd = ticks[Keys(swarm).cmd(0)]
    assert cmd == list(range(len(cmd)))  # a gap-free prefix of what was sent

    with open(out, "rb") as f:  # the mcap library reads the same prefix, then hits the tear
        count = 0
        with pytest.raises(Exception):  # noqa: B017 (EndOfFile or struct.error at the tear)
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                count += 1
    assert count == n


@pytest.mark.slow
def test_sigterm_finishes_an_idle_recording(procs, hub, swarm, tmp_path):
    out = tmp_path / "idle.mcap"
    rec = _start_recorder(procs, hub, swarm, out)
    os.killpg(rec.pid, signal.SIGTERM)
    line = read_json_line(rec, "received")
    assert rec.wait(timeout=30) == 0
    assert line["received"] == line["written"] == 0
    log = open_log(out)
    assert log.finished and log.message_count == 0
    assert recorder_summary(log)["stop_reason"] == "SIGTERM"


@pytest.mark.slow
def test_a_launched_run_is_recorded_whole(recorded_run):
    """`mosquito run --record`: everything the world and the agents say they published."""
    s = recorded_run.summary
    log = open_log(recorded_run.path)
    assert log.finished and not log.warnings
    rec = s["record"]
    assert rec["received"] == rec["written"] == log.message_count
    per_topic: Counter[str] = Counter()
    per_cmd: Counter[str] = Counter()
    keys = Keys(log.run.swarm)
    for cid, ch in log.channels.items():
        topic, args = keys.parse(ch.topic)
        per_topic[topic] += log.counts[cid]
        if topic == "cmd":
            per_cmd[args[0]] += log.counts[cid]
    for topic, n in s["published"].items():  # the world's own count, run_end included
        assert per_topic[topic] == n, topic
    assert per_cmd == {gid: a["published"] for gid, a in s["per_agent"].items()}
    assert len([c for c in log.channels.values() if "/cmd/" in c.topic]) == s["agents"]
    assert log.run.mode == "lockstep" and log.run.seed == 1
    assert log.run.scenario["name"] == "capture4"


# ---- the recorder finishes its file whatever ends its run (issue 12, item 1) ----------------

FLUSH_S = 0.5
"""the recorder's default --flush: what a kill may cost"""
IN_FLIGHT_S = FLUSH_S + 1.0
"""samples published this long before the kill must be in the file: the flush interval plus a
second for the router hop and the 20-150 ms stalls of a loaded 2-core machine"""
EXIT_S = 10.0
"""a generous bound for the recorder to finish and exit after its stop signal (its own budget:
linger <= 3 s, or 1 s once its parent is gone, plus at most 1 s to close the session); the
lifeline's SIGKILL comes 3 s after the parent's death, and the file being finished proves the
recorder beat it"""


class _Feed:
    """This test process as a publisher on a router: Commands on one key at `rate_hz`, each
    with a running tick, and the monotonic time each was put."""

    def __init__(self, endpoint: str, swarm: str, rate_hz: float = 200.0) -> None:
        import threading

        import zenoh

        from agent.transport import make_config, open_session

        self.keys = Keys(swarm)
        self.session = open_session(make_config("client", [endpoint]))
        self.pub = self.session.declare_publisher(
            self.keys.cmd(0), congestion_control=zenoh.CongestionControl.BLOCK)
        self.rate_hz = rate_hz
        self.put_at: list[float] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start_when_recorded(self) -> None:
        """Wait for the recorder's token and a matching subscriber, then publish."""
        def ready() -> bool:
            alive = self.session.liveliness().get(self.keys.alive("recorder", 0), timeout=1.0)
            return any(r.ok is not None for r in alive) and self.pub.matching_status.matching
        wait_for(ready, 60, "the recorder's token and subscriber")
        self.thread.start()

    def _run(self) -> None:
        from agent.messages import Command

        t0, tick = time.monotonic(), 0
        while not self.stop.is_set():
            self.pub.put(encode(Command(id=0, tick=tick, t=tick * 0.02, acc=(0.0, 0.0),
                                        phase=0, target=None, inputs=(), known_in=(),
                                        target_in=None, param_seq=0, h_des=None)))
            self.put_at.append(time.monotonic())
            tick += 1
            delay = t0 + tick / self.rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def put_before(self, t: float) -> int:
        """How many samples were put before monotonic time `t`."""
        return sum(1 for x in list(self.put_at) if x < t)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.session.close()


def _start_router(procs) -> tuple:
    from agent.transport import free_tcp_port
    from tests.support import StreamLines

    port = free_tcp_port()
    router = procs.start(["agent.cli", "router", "--port", str(port)], text=True)
    StreamLines(router.stdout, router).wait("listening")
    return router, f"tcp/127.0.0.1:{port}"


def _start_recorder_on(procs, ep: str, swarm: str, out, *extra):
    return procs.start(["logs.recorder", "--swarm", swarm, "--out", str(out), "--connect", ep,
                       *extra])


def _gone(pid: int) -> bool:
    from tests.support import pid_alive

    return not pid_alive(pid)


def _check_recorded(out, swarm: str, feed: _Feed, kill_t: float) -> int:
    """The file is finished and holds the gap-free prefix of the feed's ticks up to at least
    everything put IN_FLIGHT_S before `kill_t`; returns how many it holds."""
    log = open_log(out)
    assert log.finished and not log.warnings, log.warnings
    assert recorder_summary(log)["stop_reason"] == "SIGTERM"
    ticks = [decode("cmd", m.data).tick for m in log.messages()]
    assert ticks == list(range(len(ticks)))  # nothing lost, nothing twice, in order
    must = feed.put_before(kill_t - IN_FLIGHT_S)
    assert must > 100, "the feed ran for less than a second before the kill"
    assert len(ticks) >= must, (len(ticks), must)
    assert recorder_summary(log)["written"] == len(ticks)
    return len(ticks)


@pytest.mark.slow
def test_sigterm_after_its_router_was_killed_finishes_the_file(procs, swarm, tmp_path):
    """kill -9 of the router process, then SIGTERM: the recorder does not wait on the dead
    session; the file is finished and holds everything published before the kill."""
    router, ep = _start_router(procs)
    out = tmp_path / "orphan.mcap"
    rec = _start_recorder_on(procs, ep, swarm, out)
    feed = _Feed(ep, swarm)
    try:
        feed.start_when_recorded()
        wait_for(lambda: feed.put_before(time.monotonic()) > 600, 60, "3 s of traffic")
        kill_t = time.monotonic()
        os.kill(router.pid, signal.SIGKILL)
        router.wait(timeout=10)
        t0 = time.monotonic()
        os.killpg(rec.pid, signal.SIGTERM)
        line = read_json_line(rec, "received", timeout=EXIT_S)
        assert rec.wait(timeout=EXIT_S) == 0
        took = time.monotonic() - t0
    finally:
        feed.close()
    assert took < EXIT_S
    assert line["received"] == line["written"]
    n = _check_recorded(out, swarm, feed, kill_t)
    assert n == line["written"]


@pytest.mark.slow
@pytest.mark.parametrize("router_dies", [True, False], ids=["router-killed", "router-alive"])
def test_the_death_of_its_parent_finishes_the_file(procs, swarm, tmp_path, router_dies):
    """The lifeline path: the recorder is a child of a parent that gets kill -9 (the launcher
    hosting the router, or a supervisor on another machine's router that stays up with traffic
    still flowing). The lifeline's SIGTERM makes it finish the file before its SIGKILL."""
    import json as _json
    import sys

    from tests.support import StreamLines

    router, ep = _start_router(procs)
    out = tmp_path / "parent.mcap"
    code = ("import json, subprocess, sys, time\n"
            "from agent import lifeline\n"
            f"p = subprocess.Popen([sys.executable, '-m', 'logs.recorder', '--swarm', {swarm!r}, "
            f"'--out', {str(out)!r}, '--connect', {ep!r}], env=lifeline.child_env(), "
            "stdout=subprocess.DEVNULL)\n"
            "print(json.dumps({'recorder': p.pid}), flush=True)\n"
            "time.sleep(600)\n")
    parent = procs.start([sys.executable, "-c", code], python_module=False, text=True)
    pid = _json.loads(StreamLines(parent.stdout, parent).wait('"recorder"'))["recorder"]
    feed = _Feed(ep, swarm)
    try:
        feed.start_when_recorded()
        wait_for(lambda: feed.put_before(time.monotonic()) > 600, 60, "3 s of traffic")
        kill_t = time.monotonic()
        if router_dies:
            os.kill(router.pid, signal.SIGKILL)
        os.kill(parent.pid, signal.SIGKILL)
        wait_for(lambda: _gone(pid), EXIT_S, "the recorder to end with its parent")
    finally:
        feed.close()
        if not _gone(pid):
            os.kill(pid, signal.SIGKILL)
    _check_recorded(out, swarm, feed, kill_t)


def test_samples_after_close_are_counted_apart_not_lost(tmp_path, swarm):
    """close() finishes the file while the subscriber may still deliver (the session closes
    after the file): a late sample is counted in after_close, never half-recorded."""
    keys = Keys(swarm)
    rec = Recorder(tmp_path / "late.mcap", swarm)
    rec.push(keys.clock(), encode(Clock(src="world", tick=0, t=0.0, cells=(), stamp=10)))
    summary = rec.close("test")
    rec.push(keys.clock(), encode(Clock(src="world", tick=1, t=0.02, cells=(), stamp=11)))
    assert summary["received"] == summary["written"] == 1
    assert rec.after_close == 1 and rec.received == 1
    log = open_log(tmp_path / "late.mcap")
    assert log.finished and log.message_count == 1

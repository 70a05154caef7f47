"""Replay: a fresh subscriber sees the recorded payload bytes, per key in the recorded order."""

from __future__ import annotations

import time
from collections import defaultdict

import pytest

from agent.errors import LogError
from agent.keys import Keys
from logs.reader import open_log
from logs.replay import ReplayOptions, rekey
from tests.logs.conftest import read_json_line
from tests.support import unique_swarm, wait_for


class Sink:
    """A subscriber in the test process: (key, payload, receive time) per sample, per key."""

    def __init__(self, session, swarm: str) -> None:
        self.by_key: dict[str, list[bytes]] = defaultdict(list)
        self.times: list[float] = []
        self.sub = session.declare_subscriber(Keys(swarm).all(), self._on)

    def _on(self, sample) -> None:
        self.by_key[str(sample.key_expr)].append(sample.payload.to_bytes())
        self.times.append(time.monotonic())

    @property
    def count(self) -> int:
        return len(self.times)


def _recorded_by_key(path, start_ns=None, end_ns=None):
    out = defaultdict(list)
    for m in open_log(path).messages(start_ns=start_ns, end_ns=end_ns):
        out[m.topic].append(m.data)
    return out


def test_rekey_keeps_the_layout():
    old, new = Keys("a"), Keys("b-2")
    for key in (old.pose(-3, 4), old.clock(), old.cmd(7), old.status(0), old.param("h_des"),
                old.event("capture"), old.gs("sticks", 2)):
        out = rekey(key, old, new)
        assert out.startswith("mosquito/b-2/") and new.parse(out) == old.parse(key)


def test_bad_windows_and_rates_are_refused():
    with pytest.raises(LogError, match="--rate"):
        ReplayOptions(rate=0)
    with pytest.raises(LogError, match="start"):
        ReplayOptions(start_s=2.0, end_s=1.0)


@pytest.mark.slow
def test_fast_replay_under_a_new_swarm_gives_identical_bytes_in_order(procs, hub, swarm,
                                                                      synthetic):
    path, recorded = synthetic
    new = unique_swarm("re")
    sink = Sink(hub.session, new)
    p = procs.start(["agent.cli", "replay", str(path), "--fast", "--swarm", new,
                     "--connect", hub.endpoint])
    stats = read_json_line(p, "published")
    assert stats["matched"] and stats["published"] == len(recorded)
    wait_for(lambda: sink.count >= len(recorded), 30, "every replayed sample")
    old_keys, new_keys = Keys(swarm), Keys(new)
    expected = {rekey(k, old_keys, new_keys): v for k, v in _recorded_by_key(path).items()}
    assert dict(sink.by_key) == expected  # same bytes, same per-key order, nothing extra


@pytest.mark.slow
def test_rate_and_window_keep_relative_timing(procs, hub, swarm, synthetic):
    path, recorded = synthetic  # 50 ticks, 20 ms apart: 0.98 s of log time
    log = open_log(path)
    sink = Sink(hub.session, swarm)
    p = procs.start(["agent.cli", "replay", str(path), "--rate", "2", "--start", "0.2",
                     "--end", "0.8", "--connect", hub.endpoint])
    stats = read_json_line(p, "published")
    t0, t1 = log.start_ns + 200_000_000, log.start_ns + 800_000_000
    window = _recorded_by_key(path, t0, t1)
    n = sum(len(v) for v in window.values())
    assert stats["published"] == n < len(recorded)
    wait_for(lambda: sink.count >= n, 30, "the window's samples")
    assert dict(sink.by_key) == dict(window)
    spread = sink.times[-1] - sink.times[0]
    span = (max(m.log_time for m in log.messages(start_ns=t0, end_ns=t1)) -
            min(m.log_time for m in log.messages(start_ns=t0, end_ns=t1))) / 1e9
    # 0.58 s of log time at rate 2 takes about 0.29 s; loose bounds (shared, stalling CPUs)
    assert span / 2 * 0.7 < spread < span / 2 + 1.0


@pytest.fixture
def synthetic(tmp_path, swarm):
    from tests.logs.conftest import synthetic_log

    path = tmp_path / "syn.mcap"
    return path, synthetic_log(path, swarm)


@pytest.mark.slow
def test_a_launched_run_replays_whole_under_another_name(procs, hub, recorded_run):
    log = open_log(recorded_run.path)
    new = unique_swarm("again")
    sink = Sink(hub.session, new)
    p = procs.start(["agent.cli", "replay", str(recorded_run.path), "--fast", "--swarm", new,
                     "--connect", hub.endpoint])
    stats = read_json_line(p, "published")
    assert stats["published"] == log.message_count
    wait_for(lambda: sink.count >= log.message_count, 30, "the whole run")
    old = Keys(log.run.swarm)
    expected = {rekey(k, old, Keys(new)): v
                for k, v in _recorded_by_key(recorded_run.path).items()}
    assert dict(sink.by_key) == expected

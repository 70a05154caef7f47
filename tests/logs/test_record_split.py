"""`mosquito record --split-minutes M`: finished parts, nothing lost or twice, read as one run."""

from __future__ import annotations

import json
import os
import signal
from collections import Counter, defaultdict

import pytest
from mcap.reader import make_reader

from agent.errors import LogError
from agent.keys import Keys
from agent.messages import decode
from logs import layout
from logs.reader import open_log, recorder_summary
from logs.recorder import PART_METADATA, Recorder, existing_parts, part_index, part_path
from tests.logs.conftest import CAPTURE_SCENARIO, read_json_line
from tests.logs.publisher import messages
from tests.support import wait_for

SPLIT_S = 1.0
"""parts of the in-process tests [s of log time]"""


def _fill(path, swarm: str, seconds: float = 4.5, tick_ns: int = 10_000_000) -> list[tuple]:
    """A split recording of the publisher module's traffic, one tick every `tick_ns` of log
    time from the recorder's start; the (key, log_time, payload) pushed, in order."""
    keys = Keys(swarm)
    rec = Recorder(path, swarm, {"mode": "realtime"}, split_s=SPLIT_S)
    t0 = int(rec.run_meta["start_time_ns"])
    pushed = []
    for tick in range(int(seconds * 1e9 / tick_ns)):
        for gid in range(2):
            for key, data in messages(gid, tick, keys):
                t = t0 + tick * tick_ns + gid
                rec.push(key, data, t)
                pushed.append((key, t, data))
    summary = rec.close("test")
    assert summary["received"] == summary["written"] == len(pushed)
    return pushed


def test_part_names_are_predictable():
    assert part_path("out/RUN.mcap", 0).as_posix() == "out/RUN-000.mcap"
    assert part_path("RUN.mcap", 1234).name == "RUN-1234.mcap"
    assert part_index("RUN.mcap", "RUN-007.mcap") == 7
    assert part_index("RUN.mcap", "RUN-07.mcap") is None  # fewer than three digits
    assert part_index("RUN.mcap", "OTHER-000.mcap") is None


def test_each_part_is_a_finished_mcap_and_together_they_are_the_run(tmp_path, swarm):
    base = tmp_path / "RUN.mcap"
    pushed = _fill(base, swarm)
    parts = existing_parts(base)
    assert [p.name for p in parts] == [f"RUN-{k:03d}.mcap" for k in range(5)]
    assert not base.exists()
    t0 = pushed[0][1]
    got, run_ids = [], set()
    for k, path in enumerate(parts):
        with open(path, "rb") as f:  # the mcap library: header, summary, footer, metadata
            reader = make_reader(f)
            summary = reader.get_summary()
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            n = sum(1 for _ in reader.iter_messages())
        assert summary.statistics.message_count == n > 0
        assert {c.schema_id for c in summary.channels.values()} <= set(summary.schemas)
        assert meta[layout.RUN_METADATA]["swarm"] == swarm
        part = meta[PART_METADATA]
        run_ids.add(part["run_id"])
        assert part["index"] == str(k) and part["base"] == "RUN.mcap"
        assert part["previous"] == ("" if k == 0 else f"RUN-{k - 1:03d}.mcap")
        rec = meta[layout.RECORDER_METADATA]
        assert rec["written"] == rec["received"] == str(n)
        assert rec["last"] == ("true" if k == 4 else "false")
        assert rec["stop_reason"] == ("test" if k == 4 else "split")

        log = open_log(path)  # alone: what it is, and a warning that says so
        assert log.finished and log.message_count == n
        assert any("part" in w and "RUN.mcap" in w for w in log.warnings), log.warnings
        msgs = list(log.messages())
        lo, hi = int(part["window_start_ns"]), int(part["window_end_ns"])
        assert (lo, hi) == (t0 + k * 10**9, t0 + (k + 1) * 10**9)  # the grid, by log time
        assert all(lo <= m.log_time < hi for m in msgs)
        got += [(m.topic, m.log_time, m.data) for m in msgs]
    assert len(run_ids) == 1
    assert recorder_summary(open_log(parts[-1]))["parts"] == 5
    assert got == pushed  # the union: nothing lost, nothing twice, in order

    whole = open_log(base)  # RUN.mcap itself is absent: its parts, as one run
    assert whole.finished and not whole.warnings, whole.warnings
    assert [(m.topic, m.log_time, m.data) for m in whole.messages()] == pushed
    assert whole.message_count == len(pushed) and whole.files == parts
    assert recorder_summary(whole)["written"] == len(pushed)
    assert whole.metadata[PART_METADATA]["parts"] == "5"
    per_key = defaultdict(list)
    for m in whole.messages():
        per_key[m.topic].append(m.sequence)
    assert all(s == list(range(1, len(s) + 1)) for s in per_key.values())  # across the cuts
    window = list(whole.messages(start_ns=t0 + 900_000_000, end_ns=t0 + 2_100_000_000))
    assert [(m.topic, m.log_time, m.data) for m in window] == [
        x for x in pushed if t0 + 900_000_000 <= x[1] < t0 + 2_100_000_000]


def test_a_missing_part_a_foreign_part_and_old_parts_are_reported(tmp_path, swarm):
    base = tmp_path / "RUN.mcap"
    _fill(base, swarm, seconds=3.5)
    with pytest.raises(LogError, match="RUN-000.mcap exists"):
        Recorder(base, swarm, split_s=SPLIT_S)  # would mix two recordings' parts

    part_path(base, 2).unlink()
    log = open_log(base)
    assert not log.finished
    assert any("parts [2]" in w and "missing" in w for w in log.warnings), log.warnings

    other = tmp_path / "other" / "RUN.mcap"
    _fill(other, swarm, seconds=1.5)
    os.replace(part_path(other, 1), part_path(base, 2))
    with pytest.raises(LogError, match="RUN-002.mcap is not a part of the recording"):
        open_log(base)


@pytest.mark.parametrize("split_s", [None, 60.0], ids=["one-file", "split"])
def test_a_file_full_of_channels_goes_on_in_the_next_part(tmp_path, swarm, split_s):
    """MCAP channel ids are 16 bits: a recording whose keys outgrow a file (65,535 channels;
    10 here) goes on in a new part (the writer used to die at the 65,536th key, with
    struct.error; the 60-minute soak reached 65,533); one not split until then becomes parts,
    its file part 0."""
    keys = Keys(swarm)
    base = tmp_path / "RUN.mcap"
    rec = Recorder(base, swarm, split_s=split_s, max_channels=10)
    t0 = int(rec.run_meta["start_time_ns"])
    pushed = []
    for k in range(35):  # a body crossing a new cell every tick, and the clock
        for key, data in [(keys.pose(k, 0), messages(0, k, keys)[0][1]), (keys.clock(), b"\x80")]:
            rec.push(key, data, t0 + k * 1000)
            pushed.append((key, t0 + k * 1000, data))
    summary = rec.close("test")
    assert summary["received"] == summary["written"] == len(pushed)
    parts = existing_parts(base)
    assert not base.exists() and summary["parts"] == [str(p) for p in parts]
    got = []
    for k, path in enumerate(parts):
        log = open_log(path)
        assert log.finished and len(log.channels) <= 10
        assert log.metadata[PART_METADATA]["index"] == str(k)
        stop = recorder_summary(log)["stop_reason"]
        assert stop == ("test" if k == len(parts) - 1 else "channels")
        got += [(m.topic, m.log_time, m.data) for m in log.messages()]
    assert got == pushed and len(parts) >= 4
    whole = open_log(base)
    assert whole.finished and not whole.warnings, whole.warnings
    assert [(m.topic, m.log_time, m.data) for m in whole.messages()] == pushed


def test_verify_refuses_a_later_part_alone_and_names_the_whole_run(tmp_path, swarm):
    """A part that starts mid-run lacks the memory, parameters and world state its first tick
    follows from: verify refuses it (rather than report false mismatches) and says what to
    verify instead; the first part is not refused."""
    from logs.verify import verify

    base = tmp_path / "RUN.mcap"
    _fill(base, swarm, seconds=2.5)
    parts = existing_parts(base)
    with pytest.raises(LogError, match=r"starts mid-run.*mosquito verify .*RUN\.mcap"):
        verify(open_log(parts[1]))
    try:
        verify(open_log(parts[0]))
    except LogError as exc:
        assert "mid-run" not in str(exc)


def test_too_short_parts_are_refused(tmp_path, swarm):
    with pytest.raises(LogError, match="at least 1 s"):
        Recorder(tmp_path / "r.mcap", swarm, split_s=0.5)


def test_the_cli_refuses_a_split_under_a_second(procs, tmp_path, swarm):
    p = procs.start(["logs.recorder", "--swarm", swarm, "--out", str(tmp_path / "r.mcap"),
                     "--connect", "tcp/127.0.0.1:1", "--split-minutes", "0.001"])
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2
    assert b"--split-minutes 0.001 gives parts of 0.06 s" in err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_a_real_recorder_splits_a_real_publisher_without_loss(procs, hub, swarm, tmp_path):
    """--split-minutes 0.02 (1.2 s parts) against a publisher process for about 4 s: several
    finished parts whose union is exactly what was published, in per-key order."""
    base = tmp_path / "RUN.mcap"
    hub.count(swarm)
    rec = procs.start(["logs.recorder", "--swarm", swarm, "--out", str(base), "--connect",
                       hub.endpoint, "--split-minutes", "0.02"])
    hub.wait_alive(Keys(swarm).alive("recorder", 0))
    pub = procs.start(["tests.logs.publisher", "--swarm", swarm, "--id", "0", "--count", "800",
                       "--rate", "200", "--hold", "--connect", hub.endpoint])
    sent = read_json_line(pub, "sent")
    wait_for(lambda: sum(hub.seen.values()) >= sent["sent"], 60, "the router to route all")
    os.killpg(rec.pid, signal.SIGINT)
    line = read_json_line(rec, "received")
    assert rec.wait(timeout=30) == 0
    assert line["received"] == line["written"] == sent["sent"]

    parts = existing_parts(base)
    assert line["parts"] == [str(p) for p in parts] and len(parts) >= 3
    per_key: Counter[str] = Counter()
    ticks = defaultdict(list)
    for path in parts:
        log = open_log(path)
        assert log.finished and recorder_summary(log) is not None
        for m in log.messages():
            per_key[m.topic] += 1
            ticks[m.topic].append(decode(m.topic.split("/")[2], m.data).tick)
    assert per_key == Counter(sent["per_key"])
    assert all(t == sorted(set(t)) for t in ticks.values())  # no duplicate, in order
    assert open_log(base).message_count == sent["sent"]


@pytest.mark.slow
def test_kill_9_of_a_split_recorder_loses_only_the_last_parts_tail(procs, hub, swarm, tmp_path):
    """The parts already cut are finished files; the open one reads back to its last flush;
    together they are a gap-free prefix of what was sent."""
    base = tmp_path / "RUN.mcap"
    hub.count(swarm)
    rec = procs.start(["logs.recorder", "--swarm", swarm, "--out", str(base), "--connect",
                       hub.endpoint, "--split-minutes", "0.02"])
    hub.wait_alive(Keys(swarm).alive("recorder", 0))
    procs.start(["tests.logs.publisher", "--swarm", swarm, "--id", "0", "--forever", "--rate",
                 "200", "--connect", hub.endpoint])
    wait_for(lambda: len(existing_parts(base)) >= 3, 60, "three parts")
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)
    parts = existing_parts(base)
    assert all(open_log(p).finished for p in parts[:-1])
    assert not open_log(parts[-1]).finished
    whole = open_log(base)
    assert not whole.finished and any("not finished" in w for w in whole.warnings)
    assert recorder_summary(whole) is None  # the run's totals died with the recorder
    cmd = [decode("cmd", m.data).tick for m in whole.messages(topics=[Keys(swarm).cmd(0)])]
    assert len(cmd) > 100 and cmd == list(range(len(cmd)))


@pytest.mark.slow
def test_verify_and_analyze_read_a_split_run_whole(procs, tmp_path, swarm):
    """A lockstep run recorded by a separate `mosquito record --split-minutes` on its router:
    `verify RUN.mcap` re-executes the whole run bit for bit, the first part alone too."""
    from agent.config import load_scenario
    from agent.transport import free_tcp_port
    from tests.support import StreamLines

    scenario = tmp_path / "capture4.toml"
    scenario.write_text(CAPTURE_SCENARIO)
    meta = tmp_path / "meta.json"
    meta.write_text(json.dumps({"scenario": load_scenario(str(scenario)).to_dict(), "seed": 1,
                                "mode": "lockstep", "agents": 4}))
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = procs.start(["agent.cli", "router", "--port", str(port)], text=True)
    StreamLines(router.stdout, router).wait("listening")
    base = tmp_path / "RUN.mcap"
    rec = procs.start(["agent.cli", "record", "--swarm", swarm, "--out", str(base), "--connect",
                       ep, "--split-minutes", "0.02", "--metadata-json", str(meta)])
    _wait_token(ep, Keys(swarm).alive("recorder", 0))
    run = procs.start(["agent.cli", "run", "--scenario", str(scenario), "--seed", "1",
                       "--connect", ep, "--swarm", swarm, "--json"])
    _, err = run.communicate(timeout=180)
    assert run.returncode == 0, err.decode()[-3000:]
    os.killpg(rec.pid, signal.SIGINT)
    line = read_json_line(rec, "received")
    assert rec.wait(timeout=30) == 0 and line["received"] == line["written"]

    v = procs.start(["agent.cli", "verify", str(base), "--json"])
    out, err = v.communicate(timeout=180)
    report = json.loads(out)
    assert v.returncode == 0, err.decode()[-3000:]
    assert report["ok"] and report["commands_checked"] == 4 * 200 and report["poses_checked"]
    first = next(p for p in existing_parts(base) if _first_tick(p) == 0)
    v = procs.start(["agent.cli", "verify", str(first), "--json"])
    out, _ = v.communicate(timeout=180)
    assert json.loads(out)["ok"], "the part that holds tick 0 verifies alone"
    a = procs.start(["agent.cli", "analyze", str(base), "--json"])
    out, err = a.communicate(timeout=180)
    assert a.returncode == 0, err.decode()[-3000:]
    assert json.loads(out)["run"]["ticks"] == 200


def _first_tick(path) -> int | None:
    """The first clock tick in a part, or None."""
    for _, _, m in open_log(path).wire_messages(["clock"]):
        return decode("clock", m.data).tick
    return None


def _wait_token(ep: str, key: str) -> None:
    """Wait for a liveliness token on the router at `ep`."""
    from agent.transport import make_config, open_session

    session = open_session(make_config("client", [ep]))
    try:
        wait_for(lambda: any(r.ok is not None for r in session.liveliness().get(
            key, timeout=1.0)), 60, f"liveliness token {key}")
    finally:
        session.close()

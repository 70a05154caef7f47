"""verify: a recorded run re-executes bit for bit; one altered float is found, and only it."""

from __future__ import annotations

import json
import struct
import subprocess

import msgpack
import pytest

from logs.reader import open_log
from logs.verify import verify
from tests.logs.conftest import rewrite_log


@pytest.fixture
def cli(capsys):
    """`mosquito ARGS` in this process: (exit code, stdout, stderr)."""
    from agent.cli import main

    def run(*args) -> subprocess.CompletedProcess:
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)
    return run


@pytest.mark.slow
def test_recorded_run_verifies_bit_for_bit(recorded_run, cli):
    r = cli("verify", str(recorded_run.path), "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout)
    s = recorded_run.summary
    assert report["mode"] == "lockstep"
    assert report["commands_checked"] == s["agent_totals"]["published"] == 4 * 200
    assert report["poses_checked"] == s["published"]["pose"]
    assert report["command_mismatches"] == report["pose_mismatches"] == 0
    assert report["commands_unverifiable"] == 0 and report["mismatches"] == []
    text = cli("verify", str(recorded_run.path))
    assert text.returncode == 0 and "OK: bit for bit" in text.stdout


def _alter(topic_part: str, tick: int, change):
    def alter(m):
        if topic_part not in m.topic:
            return None
        d = msgpack.unpackb(m.data, raw=False)
        if d["tick"] != tick or not change(d):
            return None
        return msgpack.packb(d, use_bin_type=True)
    return alter


def _nudge_acc(d):
    d["acc"][1] = float(d["acc"][1]) + 2.0 ** -40
    return True


def _nudge_pos(d):
    if not d["ids"]:
        return False
    a = bytearray(d["pos"])
    (x,) = struct.unpack_from("<d", a, 8)
    struct.pack_into("<d", a, 8, x + 1e-9)  # body 0's y
    d["pos"] = bytes(a)
    return True


@pytest.mark.slow
def test_one_altered_command_float_is_reported_alone(recorded_run, tmp_path, cli):
    bad = tmp_path / "cmd.mcap"
    key = open_log(recorded_run.path).run.swarm
    rewrite_log(recorded_run.path, bad, _alter(f"{key}/cmd/2", 120, _nudge_acc))
    r = cli("verify", str(bad), "--json")
    assert r.returncode == 1
    report = json.loads(r.stdout)
    assert report["command_mismatches"] == 1 and report["pose_mismatches"] == 0
    (m,) = report["mismatches"]
    assert (m["kind"], m["key"], m["tick"], m["field"]) == (
        "command", f"mosquito/{key}/cmd/2", 120, "acc")
    assert m["recorded"][1] - m["recomputed"][1] == 2.0 ** -40
    assert "FAILED" in cli("verify", str(bad)).stdout


@pytest.mark.slow
def test_one_altered_pose_float_is_reported_alone(recorded_run, tmp_path):
    log = open_log(recorded_run.path)
    run_key = f"mosquito/{log.run.swarm}/pose/"
    target = next(m for m in log.messages() if m.topic.startswith(run_key)
                  and msgpack.unpackb(m.data)["tick"] == 150)
    bad = tmp_path / "pose.mcap"
    rewrite_log(recorded_run.path, bad, lambda m: _alter(target.topic, 150, _nudge_pos)(m)
                if m.topic == target.topic else None)
    report = verify(open_log(bad))
    assert not report["ok"]
    assert report["pose_mismatches"] == 1 and report["command_mismatches"] == 0
    (m,) = report["mismatches"]
    assert (m["kind"], m["key"], m["tick"], m["field"]) == ("pose", target.topic, 150, "pos")
    assert m["recorded"][0][1] - m["recomputed"][0][1] == pytest.approx(1e-9, rel=1e-3)
    # the agents that used that cell got other bits from it: counted, attributed to the pose
    assert report["commands_affected_by_pose_mismatches"] >= 1


def test_a_log_without_its_scenario_is_refused(tmp_path, swarm, cli):
    from logs.recorder import Recorder

    Recorder(tmp_path / "bare.mcap", swarm, {"mode": "lockstep"}).close()
    r = cli("verify", str(tmp_path / "bare.mcap"))
    assert r.returncode == 2 and "no scenario" in r.stderr and "Traceback" not in r.stderr


def test_nothing_to_check_fails(tmp_path, swarm, cli):
    from agent.config import load_scenario
    from logs.recorder import Recorder

    Recorder(tmp_path / "empty.mcap", swarm, {"scenario": load_scenario("fig5").to_dict(),
                                              "seed": 1, "mode": "lockstep"}).close()
    r = cli("verify", str(tmp_path / "empty.mcap"), "--json")
    assert r.returncode == 1
    report = json.loads(r.stdout)
    assert report["commands_checked"] == report["poses_checked"] == 0 and not report["ok"]
    assert "nothing could be checked" in r.stderr


def test_a_log_from_other_code_is_flagged_but_verified(tmp_path, swarm, cli):
    from agent.config import load_scenario, with_overrides
    from tests.logs.lockstep import simulate_log

    sc = with_overrides(load_scenario("fig5"), {"swarm.n": 2, "timing.duration_s": 0.4})
    path = tmp_path / "old.mcap"
    simulate_log(path, sc, 3, swarm)
    rewrite = tmp_path / "older.mcap"

    def copy_with_version(src, dst):
        from mcap.writer import Writer
        log = open_log(src)
        with open(dst, "wb") as f:
            w = Writer(f)
            w.start(library=log.library)
            meta = dict(log.metadata["mosquito.run"], package_version="0.0.1",
                        git_revision="0123456789abcdef")
            w.add_metadata("mosquito.run", meta)
            ids = {}
            for cid, ch in log.channels.items():
                sid = w.register_schema(ch.schema_name, ch.schema_encoding, b"{}")
                ids[cid] = w.register_channel(ch.topic, ch.message_encoding, sid)
            for m in log.messages():
                w.add_message(ids[m.channel_id], m.log_time, m.data, m.publish_time)
            w.finish()

    copy_with_version(path, rewrite)
    r = cli("verify", str(rewrite))
    assert r.returncode == 0, r.stderr
    assert "mosquito-swarm 0.0.1" in r.stderr and "git revision 0123456789ab" in r.stderr
    assert "OK: bit for bit" in r.stdout


@pytest.mark.slow
def test_statuses_sent_as_guardians_change_cells_verify(tmp_path, cli):
    """A status goes out after the re-subscription of its tick (it shows the new block), also
    when the tick was acted on in the Zenoh callback: with a status every tick, every
    re-subscription of the run meets one, and verify re-derives each."""
    from tests.logs.conftest import CAPTURE_SCENARIO
    from tests.support import Procs, unique_swarm

    scenario = tmp_path / "every-tick.toml"
    scenario.write_text(CAPTURE_SCENARIO + "status_every = 1\n")
    path = tmp_path / "run.mcap"
    procs = Procs()
    try:
        p = procs.start(["agent.cli", "run", "--scenario", str(scenario), "--seed", "3",
                         "--record", str(path), "--swarm", unique_swarm("st1")])
        _out, err = p.communicate(timeout=180)
    finally:
        procs.close()
    assert p.returncode == 0, err.decode()[-3000:]
    last: dict[int, dict] = {}
    for m in open_log(path).wire_messages():
        if m[0] == "status":
            d = msgpack.unpackb(m[2].data, raw=False, strict_map_key=False)
            last[d["id"]] = d
    assert sum(d["counters"]["resubscribes"] for d in last.values()) > 0  # the case is met
    r = cli("verify", str(path), "--json")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    report = json.loads(r.stdout)
    assert report["statuses_checked"] >= 4 * 200 and report["mismatches"] == []

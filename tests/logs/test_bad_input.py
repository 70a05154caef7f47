"""Bad logs: each gets one clear line (exit 2) or a warning with what could still be read."""

from __future__ import annotations

import json

import pytest
from mcap.writer import Writer

from agent.cli import main
from agent.config import load_scenario, with_overrides
from logs.reader import open_log
from tests.logs.lockstep import simulate_log

COMMANDS = ("info", "verify", "analyze", "plot", "replay")


def run_cli(capsys, *args) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    sc = with_overrides(load_scenario("fig5"), {"swarm.n": 3, "timing.duration_s": 1.0})
    path = tmp_path_factory.mktemp("bad") / "good.mcap"
    simulate_log(path, sc, 2, "bad-input", chunk_size=8192)  # several chunks
    return path


def _extra(cmd: str, tmp_path) -> list[str]:
    if cmd == "plot":
        return ["-o", str(tmp_path / "x.png")]
    if cmd == "replay":
        return ["--connect", "tcp/127.0.0.1:9", "--wait", "0"]
    return []


@pytest.mark.parametrize("cmd", COMMANDS)
@pytest.mark.parametrize("content", [b"", b"hello, not a log\n", b"\x89MCAP"])
def test_not_an_mcap(cmd, content, tmp_path, capsys):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    code, _, err = run_cli(capsys, cmd, str(path), *_extra(cmd, tmp_path))
    assert code == 2
    line = one_error_line(err)
    assert "is not an MCAP file" in line and str(path) in line


@pytest.mark.parametrize("cmd", COMMANDS)
def test_missing_file(cmd, tmp_path, capsys):
    code, _, err = run_cli(capsys, cmd, str(tmp_path / "nope.mcap"), *_extra(cmd, tmp_path))
    assert code == 2 and "no such file" in one_error_line(err)


def test_truncated_log_is_read_up_to_its_last_complete_chunk(good_log, tmp_path, capsys):
    data = good_log.read_bytes()
    full = open_log(good_log)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = open_log(cut)
    assert log.recovered and 0 < log.message_count < full.message_count
    code, out, err = run_cli(capsys, "info", str(cut))
    assert code == 0 and "recovered" in out and "not finished" in err
    code, out, err = run_cli(capsys, "verify", str(cut), "--json")
    report = json.loads(out)
    assert code == 0 and report["ok"] and report["commands_checked"] > 0
    assert "recovered from an unfinished file" in err
    code, out, err = run_cli(capsys, "analyze", str(cut))
    assert code == 0 and "not finished" in err


def test_log_cut_inside_its_header(good_log, tmp_path, capsys):
    cut = tmp_path / "head.mcap"
    cut.write_bytes(good_log.read_bytes()[:20])
    code, out, err = run_cli(capsys, "info", str(cut))
    assert code == 0 and "messages  0 on 0 channels" in out and "before its header" in err
    code, _, err = run_cli(capsys, "verify", str(cut))
    assert code == 2 and "nothing of the run is left" in err.splitlines()[-1]


def test_corrupt_chunk_is_skipped_with_a_warning(good_log, tmp_path):
    log = open_log(good_log)
    assert len(log.chunks) >= 2
    data = bytearray(good_log.read_bytes())
    off = log.chunks[0].offset
    data[off + 200] ^= 0xFF  # inside the compressed records of the first chunk
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    out = open_log(bad)
    assert any("corrupt" in w for w in out.warnings)
    assert 0 < out.message_count < log.message_count and out.finished


def _foreign(path):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone-else/1.0")
        sid = w.register_schema("geometry_msgs/Pose", "ros2msg", b"float64 x")
        cid = w.register_channel("/robot/pose", "cdr", sid)
        jid = w.register_channel("/robot/json", "json", 0)
        for i in range(10):
            w.add_message(cid, i, b"\x00\x01\x00\x00" + bytes(8), i)
            w.add_message(jid, i, b'{"a": 1}', i)
        w.finish()


@pytest.mark.parametrize("cmd", ("verify", "analyze", "plot", "replay"))
def test_mcap_of_another_program_is_refused_in_one_line(cmd, tmp_path, capsys):
    path = tmp_path / "ros.mcap"
    _foreign(path)
    code, _, err = run_cli(capsys, cmd, str(path), *_extra(cmd, tmp_path))
    assert code == 2
    last = err.strip().splitlines()[-1]
    assert "no mosquito.run metadata" in last and "not written by `mosquito record`" in last
    assert "Traceback" not in err


def test_info_lists_a_foreign_mcap_with_warnings(tmp_path, capsys):
    path = tmp_path / "ros.mcap"
    _foreign(path)
    code, out, err = run_cli(capsys, "info", str(path))
    assert code == 0 and "/robot/pose" in out and "someone-else/1.0" in out
    assert "not decoded" in err and "cdr" in err


def _with_run_meta(src, dst, **changes):
    log = open_log(src)
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start(library=log.library)
        w.add_metadata("mosquito.run", dict(log.metadata["mosquito.run"], **changes))
        ids = {}
        for cid, ch in log.channels.items():
            ids[cid] = w.register_channel(ch.topic, ch.message_encoding,
                                          w.register_schema(ch.schema_name, "jsonschema", b"{}"))
        for m in log.messages():
            w.add_message(ids[m.channel_id], m.log_time, m.data, m.publish_time)
        w.finish()


@pytest.mark.parametrize("cmd", ("verify", "analyze", "plot", "replay"))
def test_schema_version_from_the_future(cmd, good_log, tmp_path, capsys):
    path = tmp_path / "future.mcap"
    _with_run_meta(good_log, path, schema_version="99")
    code, _, err = run_cli(capsys, cmd, str(path), *_extra(cmd, tmp_path))
    assert code == 2
    last = err.strip().splitlines()[-1]
    assert "schema version 99, from the future" in last and "upgrade mosquito-swarm" in last
    code, out, err = run_cli(capsys, "info", str(path))
    assert code == 0 and "from the future" in err  # info still lists what is there


def test_future_payloads_in_a_current_log_are_counted_not_fatal(good_log, tmp_path, capsys):
    import msgpack

    from tests.logs.conftest import rewrite_log

    path = tmp_path / "mixed.mcap"

    def bump(m):
        if "/status/" in m.topic:
            d = msgpack.unpackb(m.data)
            d["v"] = 99
            return msgpack.packb(d, use_bin_type=True)
        return None

    rewrite_log(good_log, path, bump)
    code, out, _ = run_cli(capsys, "analyze", str(path), "--json")
    assert code == 0 and json.loads(out)["drops"]["undecodable_in_log"] > 0

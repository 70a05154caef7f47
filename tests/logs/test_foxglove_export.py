"""The Foxglove export of a recording, read back with the mcap library's protobuf decoder.

The recording is written by the real recorder from real wire messages of a scripted run whose
every pose, phase and event the test knows (tests/logs/foxglove_runs.py); the export of a real
multi-process run is in test_foxglove_run.py.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from mcap.writer import Writer

from agent.errors import LogError
from agent.keys import Keys
from agent.messages import SCHEMA_VERSION, Param, decode, encode
from agent.perception import Phase
from logs.foxglove import PHASE_COLOURS
from logs.foxglove_export import export
from tests.logs.foxglove_runs import INTRUDER, entity, meta_of, read_export, synthetic_run
from tests.support import ROOT

N = 4


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("fox")
    truth = synthetic_run(d / "run.mcap", "fox-export", n=N, ticks=300)
    summary = export(d / "run.mcap", d / "out.mcap")
    msgs, chans, meta = read_export(d / "out.mcap")
    return truth, summary, msgs, chans, meta


def test_channels_use_foxglove_schemas(exported):
    _, summary, _, chans, meta = exported
    assert chans["/scene"] == ("protobuf", "foxglove.SceneUpdate")
    assert chans["/tf"] == ("protobuf", "foxglove.FrameTransforms")
    assert chans["/events"] == ("protobuf", "foxglove.Log")
    assert chans["/swarm"] == ("json", "mosquito.SwarmSeries")
    for i in range(N):
        assert chans[f"/guardian/{i}"] == ("json", "mosquito.GuardianSeries")
    assert meta["mosquito.export"]["frames"] == "300"
    assert json.loads(meta["mosquito.source_run"]["scenario"])["name"] == "fig5"
    assert summary.frames == 300 and summary.frames_incomplete == 0


def test_every_body_at_its_recorded_pose_and_log_time(exported):
    truth, _, msgs, _, _ = exported
    scenes = msgs["/scene"]
    assert len(scenes) == truth.ticks
    for k, (log_time, scene) in enumerate(scenes):
        assert log_time == truth.log_time[k]  # Foxglove's timeline is the run's
        assert scene.deletions[0].type == 1  # ALL: each update is a full snapshot
        assert entity(scene, "protected_point") is not None
        for body, (x, y) in truth.pos[k].items():
            name = f"intruder/{body}" if body == INTRUDER else f"guardian/{body}"
            e = entity(scene, name)
            assert e is not None, f"{name} missing at tick {k}"
            assert e.frame_id == "world"
            p = e.spheres[0].pose.position
            assert (p.x, p.y, p.z) == (x, y, 0.0)  # float64 end to end: exact
            assert meta_of(e)["tick"] == str(k)


def test_phases_change_when_pursuit_starts(exported):
    truth, _, msgs, _, _ = exported
    k0, who = truth.pursuit_tick, truth.pursuer
    assert k0 is not None and 10 < k0 < truth.ticks - 10
    pursuit_c = PHASE_COLOURS[Phase.PURSUIT]
    swarm_c = PHASE_COLOURS[Phase.SWARMING]
    for k, (_, scene) in enumerate(msgs["/scene"]):
        e = entity(scene, f"guardian/{who}")
        # the tick-k command says "pursuit after tick k": shown from the frame of tick k + 1
        pursuing = k > k0
        assert meta_of(e)["phase"] == ("pursuit" if pursuing else "swarming"), k
        c = e.spheres[0].color
        assert math.isclose(c.r, (pursuit_c if pursuing else swarm_c)[0])
        rings = [ln for ln in e.lines if ln.type == 1]  # LINE_LOOP
        if pursuing:
            radii = sorted(round(math.hypot(ln.points[0].x, ln.points[0].y), 9) for ln in rings)
            assert radii == [0.5, 1.0]  # rho_p and rho_a of fig5 around the pursuer (A2)
            assert rings[0].pose.position.x == e.spheres[0].pose.position.x
            assert meta_of(e)["target"] == str(INTRUDER)
        else:
            assert rings == []
        other = entity(scene, f"guardian/{(who + 1) % N}")
        assert meta_of(other)["phase"] == "swarming"


def test_velocity_arrow_and_five_second_trail(exported):
    truth, _, msgs, _, _ = exported
    k = 280
    _, scene = msgs["/scene"][k]
    e = entity(scene, "guardian/0")
    arrow = e.arrows[0]
    # fig5-like circle of radius 1.5 m at 0.8 rad/s: speed 1.2 m/s, arrow = 0.5 s of travel
    assert math.isclose(arrow.shaft_length, 1.2 * 0.5, rel_tol=1e-9)
    trail = e.lines[0].points
    first, last = (trail[0].x, trail[0].y), (trail[-1].x, trail[-1].y)
    assert last == truth.pos[k][0]
    ticks_back = [j for j in range(k + 1) if truth.pos[j][0] == first]
    assert ticks_back and 5.0 - 0.1 <= (k - ticks_back[0]) * truth.dt <= 5.0 + 1e-9
    assert len(trail) <= 52  # one point per 0.1 s, plus the current position


def test_events_in_the_log_with_recorded_times(exported):
    truth, _, msgs, _, _ = exported
    logs = msgs["/events"]
    texts = [m.message for _, m in logs]
    assert any(t.startswith("pursuit_start") for t in texts)
    cap = [(lt, m) for lt, m in logs if m.message.startswith("capture")]
    assert len(cap) == 1
    lt, m = cap[0]
    assert f"id={truth.pursuer}" in m.message and m.name == "world" and m.level == 2  # INFO
    assert truth.log_time[truth.capture_tick] < lt < truth.log_time[truth.capture_tick + 1]
    assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == lt


def test_series_for_plots(exported):
    truth, _, msgs, _, _ = exported
    rows = msgs["/guardian/1"] if truth.pursuer != 1 else msgs["/guardian/2"]
    for _, row in rows:  # a guardian on the circle r = 1.5 m at omega = 0.8 rad/s
        assert math.isclose(row["r"], 1.5, rel_tol=1e-12)
        assert abs(row["v_radial"]) < 1e-12
        assert math.isclose(row["v_tangential"], 1.2, rel_tol=1e-12)
        assert math.isclose(row["h"], 1.5 * 1.2, rel_tol=1e-12)
        assert row["rho_p"] == 0.5 and row["rho_a"] == 1.0
    pursuer = msgs[f"/guardian/{truth.pursuer}"]
    after = [row for _, row in pursuer if row["tick"] > truth.pursuit_tick]
    assert after and all(math.isclose(r["d_target"], 0.3, rel_tol=1e-9) for r in after)
    swarm = [row for _, row in msgs["/swarm"]]
    assert [r["n_pursuing"] for r in swarm].count(1) == truth.ticks - truth.pursuit_tick - 1
    assert all("d_pursuer" in r for r in swarm if r["n_pursuing"])


def test_layout_names_only_channels_the_export_writes(exported):
    _, _, _, chans, _ = exported
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    kinds = {pid.split("!")[0] for pid in layout["configById"]}
    assert {"3D", "Plot", "RosOut"} <= kinds
    for pid, cfg in layout["configById"].items():
        for path in cfg.get("paths", []):
            topic = path["value"].split(".")[0]
            assert topic in chans, f"{pid} plots {topic}, which the export does not write"
        for topic in cfg.get("topics", {}):
            assert topic in chans
        if "topicToRender" in cfg:
            assert cfg["topicToRender"] in chans


# ---- bad input ------------------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)


def test_not_an_mcap(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_bytes(b"hello, this is not an mcap file at all")
    with pytest.raises(LogError, match="is not an MCAP file"):
        export(bad, tmp_path / "out.mcap")
    r = _cli("export", "--foxglove", str(bad), "-o", str(tmp_path / "out.mcap"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "is not an MCAP file" in lines[0]
    assert not (tmp_path / "out.mcap").exists()


def test_foreign_mcap(tmp_path):
    foreign = tmp_path / "other.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="some-other-tool")
        sid = w.register_schema("pose", "jsonschema", b"{}")
        cid = w.register_channel("/robot/pose", "json", sid)
        w.add_message(cid, 1, b'{"x": 1}', 1)
        w.finish()
    with pytest.raises(LogError, match="not written by `mosquito record`"):
        export(foreign, tmp_path / "out.mcap")


def test_future_schema_version(tmp_path):
    path = tmp_path / "future.mcap"
    with open(path, "wb") as f:  # what a newer mosquito-swarm would write
        w = Writer(f)
        w.start(profile="", library="mosquito-swarm/9.0")
        w.add_metadata("mosquito.run", {"swarm": "fut",
                                        "schema_version": str(SCHEMA_VERSION + 1)})
        sid = w.register_schema("mosquito.clock", "jsonschema", b"{}")
        cid = w.register_channel("mosquito/fut/clock", "msgpack", sid)
        w.add_message(cid, 1, b"\x80", 1)
        w.finish()
    with pytest.raises(LogError, match="from the future"):
        export(path, tmp_path / "out.mcap")


def test_truncated_recording_exports_what_it_can(tmp_path):
    src = tmp_path / "run.mcap"
    truth = synthetic_run(src, "fox-trunc", n=N, ticks=300, chunk_size=16_000)
    data = src.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    s = export(cut, tmp_path / "out.mcap")
    assert s.recovered and any("not finished" in w for w in s.warnings)
    assert 0 < s.frames < truth.ticks
    msgs, _, _ = read_export(tmp_path / "out.mcap")
    _, scene = msgs["/scene"][-1]
    tick = int(meta_of(entity(scene, "guardian/0"))["tick"])
    assert entity(scene, "guardian/0").spheres[0].pose.position.x == truth.pos[tick][0][0]
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:2000])  # cut inside the first chunk
    with pytest.raises(LogError, match="first complete chunk|nothing to show"):
        export(head, tmp_path / "out2.mcap")


def test_output_is_not_overwritten_without_force(tmp_path):
    src = tmp_path / "run.mcap"
    synthetic_run(src, "fox-force", n=2, ticks=20)
    out = tmp_path / "out.mcap"
    out.write_bytes(b"precious")
    with pytest.raises(LogError, match="--force"):
        export(src, out)
    assert out.read_bytes() == b"precious"
    with pytest.raises(LogError, match="is the input file"):
        export(src, src, overwrite=True)
    export(src, out, overwrite=True)
    with pytest.raises(LogError, match="already a Foxglove export"):
        export(out, tmp_path / "again.mcap")


def test_a_live_h_des_change_reaches_the_series(tmp_path):
    src = tmp_path / "run.mcap"
    synthetic_run(src, "fox-param", n=3, ticks=120, h_des_change=(60, -0.8))
    s = export(src, tmp_path / "out.mcap")
    msgs, _, _ = read_export(tmp_path / "out.mcap")
    h = {row["tick"]: row.get("h_des") for _, row in msgs["/swarm"]}
    assert h[30] is None and h[61] is None  # fig5 has no F_angular (h_des = None) ...
    assert all(h[k] == -0.8 for k in range(62, 120))  # ... until guardian 0 applied it
    logs = [m.message for _, m in msgs["/events"]]
    assert "param h_des = -0.8 (seq 1)" in logs
    assert s.frames == 120


def test_a_refused_h_des_change_is_not_shown(tmp_path):
    """The agents' commands say which h_des is in force, not the request."""
    from logs.recorder import Recorder

    src = tmp_path / "run.mcap"
    truth = synthetic_run(src, "fox-refused", n=2, ticks=40)
    # the same run with a Param that no agent applies (its commands keep param_seq 0)
    from logs.reader import open_log

    out = tmp_path / "refused.mcap"
    rec = Recorder(out, "fox-refused", {"scenario": json.loads(
        open_log(src).metadata["mosquito.run"]["scenario"])})
    for m in open_log(src).messages():
        rec.push(m.topic, m.data, m.log_time)
        if m.topic.endswith("/clock") and decode("clock", m.data).tick == 10:
            rec.push(Keys("fox-refused").param("h_des"),
                     encode(Param("h_des", 5.0, 1)), m.log_time + 1)
    rec.close()
    export(out, tmp_path / "out.mcap")
    msgs, _, _ = read_export(tmp_path / "out.mcap")
    assert all("h_des" not in row for _, row in msgs["/swarm"])
    assert len(msgs["/scene"]) == truth.ticks

"""The logs side of several intruders: every intruder and who chases whom, in the API, analyze,
plot, the Foxglove scene and the ROS 2 bag, checked against the recording itself.

One real run (`mosquito run`, lockstep, fig5 with 8 guardians and 3 straight intruders, seed 8:
two of the three intruders are captured, by different guardians) is recorded once for the
module. Positions are checked against the recorded pose cells decoded independently.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest

from agent.messages import INTRUDER_ID, decode
from agent.perception import Phase
from logs.reader import open_log
from tests.support import Procs, unique_swarm

pytestmark = pytest.mark.slow  # a multi-process run

K, GUARDIANS = 3, 8
INTRUDERS = [INTRUDER_ID + j for j in range(K)]


@pytest.fixture(scope="module")
def k3(tmp_path_factory) -> tuple[Path, dict]:
    """(recording, the launcher's --json summary) of one 8 s run with 3 intruders."""
    path = tmp_path_factory.mktemp("k3") / "k3.mcap"
    procs = Procs()
    try:
        p = procs.start(["agent.cli", "run", "--scenario", "fig5", "--agents", str(GUARDIANS),
                         "--seed", "8", "--duration", "8", "--intruders", str(K),
                         "--intruder-strategy", "straight", "--record", str(path), "--json",
                         "--swarm", unique_swarm("mi")])
        out, err = p.communicate(timeout=120)
    finally:
        procs.close()
    assert p.returncode == 0, err.decode()[-3000:]
    lines = [ln for ln in out.decode().splitlines() if ln.startswith("{")]
    return path, json.loads(lines[-1])


def recorded(path: Path):
    """Straight from the file: tick -> body id -> position, and tick -> the (guardian, target)
    pairs the commands of that tick put in pursuit."""
    pos: dict[int, dict[int, tuple]] = defaultdict(dict)
    chasing: dict[int, set] = defaultdict(set)
    for topic, _args, m in open_log(path).wire_messages(("pose", "cmd")):
        msg = decode(topic, m.data)
        if topic == "cmd":
            if msg.phase == Phase.PURSUIT:
                chasing[msg.tick].add((msg.id, msg.target))
            continue
        for i, p in zip(msg.ids, msg.positions.tolist(), strict=True):
            pos[msg.tick][i] = tuple(p)
    return pos, chasing


def test_api_and_analyze_give_each_intruder_and_its_outcome(k3):
    from logs.analyze import analyze, format_analysis
    from logs.api import open_run

    path, summary = k3
    run = open_run(path)
    end = run.capture()["run_end"]
    assert run.intruder_ids.tolist() == INTRUDERS
    assert run.guardian_ids.tolist() == list(range(GUARDIANS))
    pos, _ = recorded(path)
    assert run.intruders_pos.shape == (len(pos), K, 2) == run.intruders_vel.shape
    for n, tick in enumerate(run.ticks.tolist()):
        assert [pos[tick][i] for i in INTRUDERS] == [tuple(p) for p in run.intruders_pos[n]]
    # per intruder, from the capture and closest_approach events: what the world summed up
    per = run.intruder_outcomes()
    assert per == end["intruders"] == summary["intruders"]
    assert [o["id"] for o in per] == INTRUDERS
    assert {o["strategy"] for o in per} == {"straight"}
    caught = [o for o in per if o["captured"]]
    assert 1 <= len(caught) < K  # the seed gives both outcomes
    out = run.capture()
    assert out["intruders"] == per and out["captured_count"] == len(caught) == \
        summary["captured_count"]
    assert {(c["intruder"], c["guardian"]) for c in out["captures"]} >= {
        (o["id"], o["capturer"]) for o in caught}
    # who chased whom: every capturer pursued the intruder it caught
    by = run.pursuit()["by_intruder"]
    assert set(by) == {str(i) for i in INTRUDERS}
    for o in caught:
        assert by[str(o["id"])][str(o["capturer"])] > 0
    starts = {(p["guardian"], p["intruder"]) for p in out["pursuit_starts"]}
    assert starts == {(int(g), int(i)) for i, gs in by.items() for g in gs}
    closest = run.closest_approach()
    assert [c["intruder"] for c in closest["intruders"]] == INTRUDERS
    assert closest["intruders"][0]["closest_m"] == closest["closest_m"]
    a = analyze(run.log, series=False)
    assert a["outcome"]["intruders"] == per
    assert a["outcome"]["captured_count"] == len(caught)
    text = format_analysis(a)
    for o in per:
        assert f"capture   intruder {o['id']} (straight): " + (
            f"guardian {o['capturer']} at t = {o['t_capture_s']:.2f} s" if o["captured"]
            else "none") in text
    assert f"captured  {len(caught)} of {K} intruders" in text


def test_one_intruder_keeps_its_outputs(tmp_path):
    """A one-intruder run gains none of the per-intruder fields (analyze's output unchanged)."""
    import tomllib

    from agent.config import scenario_from_dict
    from logs.api import open_run
    from tests.logs.conftest import CAPTURE_SCENARIO
    from tests.logs.lockstep import simulate_log

    sc = scenario_from_dict(tomllib.loads(CAPTURE_SCENARIO))
    simulate_log(tmp_path / "k1.mcap", sc, 1, unique_swarm("mi1"), ticks=120)
    run = open_run(tmp_path / "k1.mcap")
    assert run.intruder_ids.tolist() == [INTRUDER_ID]
    out = run.capture()
    assert list(out) == ["captured", "captures", "capturer", "t_capture_s", "pursuit_starts",
                         "escapes", "run_end"]
    assert out["pursuit_starts"] and all(list(p) == ["guardian", "t_s"]
                                         for p in out["pursuit_starts"])
    assert "intruders" not in run.closest_approach()
    assert "by_intruder" not in run.pursuit()
    assert run.intruder_outcomes()[0]["id"] == INTRUDER_ID


def test_foxglove_scene_shows_every_intruder_and_who_chases_whom(k3, tmp_path):
    from foxglove import messages as fm
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    from logs.foxglove import intruder_colour
    from logs.foxglove_export import export

    path, _ = k3
    out = tmp_path / "k3.foxglove.mcap"
    s = export(path, out)
    schema = fm.SceneUpdate.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    scene_cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    pos, chasing = recorded(path)
    scenes = lines = 0
    targets: Counter = Counter()
    with open(out, "rb") as f:
        for _schema, _ch, m in make_reader(f).iter_messages(topics=["/scene"]):
            scene = scene_cls.FromString(m.data)
            scenes += 1
            ents = {e.id: e for e in scene.entities}
            tick = int({kv.key: kv.value for kv in ents["guardian/0"].metadata}["tick"])
            assert sorted(i for i in ents if i.startswith("intruder/")) == [
                f"intruder/{i}" for i in INTRUDERS]
            for i in INTRUDERS:  # each intruder where it was, in its own colour
                sphere = ents[f"intruder/{i}"].spheres[0]
                assert (sphere.pose.position.x, sphere.pose.position.y) == pos[tick][i]
                c = sphere.color
                assert (c.r, c.g, c.b) == pytest.approx(intruder_colour(i), abs=1e-6)
            pairs = set()
            for e in scene.entities:
                if not e.id.startswith("pursuit/"):
                    continue
                md = {kv.key: kv.value for kv in e.metadata}
                g, t = int(md["guardian"]), int(md["target"])
                assert e.id == f"pursuit/{g}" and int(md["tick"]) == tick
                a, b = e.lines[0].points
                assert (a.x, a.y) == pos[tick][g]  # from the pursuer ...
                assert (b.x, b.y) == pos[tick][t]  # ... to its target, at that tick
                pairs.add((g, t))
                targets[t] += 1
                lines += 1
            # phases lag the poses by one tick: the commands of tick k - 1 (logs.frames)
            assert pairs == chasing.get(tick - 1, set()), tick
    assert scenes == s.frames == len(pos)
    assert lines == sum(len(chasing.get(k - 1, ())) for k in pos) > 0
    assert len(targets) >= 2  # several intruders chased


def test_plot_draws_every_intruder_and_colours_pursuits_by_target(k3, tmp_path):
    from matplotlib.colors import to_rgba
    from matplotlib.figure import Figure

    from logs.api import open_run
    from logs.plot import intruder_colour, plot_run, pursuit_distance, trajectories

    path, _ = k3
    png = plot_run(open_log(path), tmp_path / "k3.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = open_run(path)
    ax = Figure().add_subplot()
    tail = 5.0
    trajectories(ax, run, tail)
    labels = [ln.get_label() for ln in ax.get_lines() if ln.get_label().startswith("intruder")]
    assert [lb.split(",")[0].split(" (")[0] for lb in labels] == [f"intruder {i}"
                                                                   for i in INTRUDERS]
    k = run.t.size - 1
    lo = int(np.searchsorted(run.t, run.t[k] - tail))
    shown = [iv for iv in run.pursuit_intervals() if max(iv["start"], lo) < min(iv["end"], k + 1)]
    fat = [ln for ln in ax.get_lines() if ln.get_linewidth() == 3.0]
    assert len(fat) == len(shown) > 0
    for ln, iv in zip(fat, shown, strict=True):  # the pursuer's own track, in its target's colour
        a = max(iv["start"], lo)
        assert to_rgba(ln.get_color())[:3] == to_rgba(intruder_colour(iv["target"]))[:3]
        assert ln.get_xydata()[0].tolist() == run.pos[a, run.column(iv["guardian"])].tolist()
    for o in run.intruder_outcomes():  # the legend names who chased each intruder
        chasers = sorted({iv["guardian"] for iv in shown if iv["target"] == o["id"]})
        if chasers:
            assert any(lb.startswith(f"intruder {o['id']}, chased by "
                                     f"{', '.join(map(str, chasers))}") for lb in labels)
    ax = Figure().add_subplot()
    pursuit_distance(ax, run)
    curves = [ln for ln in ax.get_lines() if ln.get_linewidth() == 1.2]
    assert len(curves) == len(run.pursuit_intervals())
    assert {to_rgba(ln.get_color())[:3] for ln in curves} == {
        to_rgba(intruder_colour(iv["target"]))[:3] for iv in run.pursuit_intervals()}


def test_ros2_export_has_a_frame_per_intruder(k3, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from ruamel.yaml import YAML

    from logs.ros2_export import export_ros2

    path, _ = k3
    bag = tmp_path / "k3_ros2"
    s = export_ros2(path, bag)
    pos, chasing = recorded(path)
    frames = {"intruder" if i == INTRUDER_ID else f"intruder_{i}": i for i in INTRUDERS}
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == s.topics
    for name in frames:
        assert counts[f"/mosquito/{name}/odom"] == s.frames == len(pos)
    assert sum(1 for t in counts if t.endswith("/odom")) == GUARDIANS + K
    ticks = sorted(pos)
    odoms: dict[str, list] = defaultdict(list)
    with open(bag / meta["relative_file_paths"][0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        wanted = ["/tf", *(f"/mosquito/{n}/odom" for n in frames)]
        for _sc, ch, _m, msg in reader.iter_decoded_messages(topics=wanted):
            if ch.topic == "/tf":
                children = [t.child_frame_id for t in msg.transforms]
                assert len(children) == len(set(children)) == GUARDIANS + K
                assert set(frames) <= set(children)
            else:
                odoms[ch.topic.split("/")[2]].append(msg)
        f.seek(0)
        reader = make_reader(f)
        summary = reader.get_summary()
        markers = [m for _s, _c, m in reader.iter_messages(topics=["/mosquito/markers"])]
    for name, i in frames.items():
        got = [(o.pose.pose.position.x, o.pose.pose.position.y) for o in odoms[name]]
        assert all(o.child_frame_id == name for o in odoms[name])
        assert got == [pos[k][i] for k in ticks]
    # the scene's pursuit lines as markers (namespace pursuit/<guardian>): every 8th frame (the
    # CDR decoding of markers is slow)
    ch = next(c for c in summary.channels.values() if c.topic == "/mosquito/markers")
    schema = summary.schemas[ch.schema_id]
    dec = DecoderFactory().decoder_for(ch.message_encoding, schema)
    assert len(markers) == len(ticks)
    seen = 0
    for n in range(0, len(ticks), 8):
        got = sorted(mk.ns for mk in dec(markers[n].data).markers if mk.ns.startswith("pursuit/"))
        want = sorted(f"pursuit/{g}" for g, _t in chasing.get(ticks[n] - 1, ()))
        assert got == want, ticks[n]
        seen += len(got)
    assert seen > 0

"""The ROS 2 export of a real recording, read back with an independent CDR decoder.

The recording is the shared 4-guardian lockstep capture run (`mosquito run --record`, the
`recorded_run` fixture). The bag is read with mcap-ros2-support (its own CDR decoder and
ros2msg parser, not rosbags'), metadata.yaml as plain YAML, and every
count, frame, position, velocity, command and the capture event is checked against the
recording itself. (`ros2 bag info` is not installable here: ROS 2 is not packaged for this
machine; this read-back stands in for it.)
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections import Counter, defaultdict

import numpy as np
import pytest

from agent.errors import ConfigError, LogError
from agent.messages import INTRUDER_ID, decode
from agent.perception import Kind, Phase
from logs.foxglove import PHASE_COLOURS
from logs.reader import open_log
from logs.ros2_export import ROS2_LTS, default_distro, export_ros2, ros_distros
from tests.runs import events
from tests.support import ROOT

pytestmark = pytest.mark.slow  # the shared recording is a multi-process run

GUARDIANS = 4
DELETEALL, SPHERE, ARROW, LINE_STRIP, TEXT = 3, 2, 0, 4, 9


def recording(path):
    """What the recording says: per tick its bodies (kind, position, velocity) and the log
    time of its last pose cell; per guardian its commands (log time, acceleration)."""
    bodies: dict[int, dict[int, tuple]] = defaultdict(dict)
    tick_time: dict[int, int] = {}
    cmds: dict[int, list[tuple[int, tuple]]] = defaultdict(list)
    for topic, _args, m in open_log(path).wire_messages(("pose", "cmd")):
        msg = decode(topic, m.data)
        if topic == "cmd":
            cmds[msg.id].append((m.log_time, tuple(msg.acc)))
            continue
        tick_time[msg.tick] = max(tick_time.get(msg.tick, 0), m.log_time)
        for i, k, p, v in zip(msg.ids, msg.kinds, msg.positions.tolist(),
                              msg.velocities.tolist(), strict=True):
            bodies[msg.tick][i] = (k, tuple(p), tuple(v))
    return bodies, tick_time, cmds


def metadata(bag) -> dict:
    from ruamel.yaml import YAML

    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]


def read_bag(bag):
    """(metadata.yaml, {topic: [(log time, message)]}, {topic: (schema, encodings)}) of a bag,
    decoded with mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    meta = metadata(bag)
    out: dict[str, list] = defaultdict(list)
    with open(bag / meta["relative_file_paths"][0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        profile = reader.get_header().profile
        chans = {c.topic: (summary.schemas[c.schema_id].name,
                           summary.schemas[c.schema_id].encoding, c.message_encoding, profile)
                 for c in summary.channels.values()}
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            out[channel.topic].append((message.log_time, msg))
    return meta, out, chans


@pytest.fixture(scope="module")
def bag(recorded_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("ros2") / "run_ros2"
    summary = export_ros2(recorded_run.path, out)
    return recorded_run, summary, out, *read_bag(out), recording(recorded_run.path)


def ns(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def test_metadata_names_mcap_and_the_counts_of_the_recording(bag):
    run, summary, out, meta, msgs, chans, (bodies, _times, cmds) = bag
    ticks = len(bodies)
    assert ticks == run.summary["published"]["clock"] == 200
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    assert meta["custom_data"]["mosquito.ros_distro"] == summary.distro == default_distro()
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == {t: len(v) for t, v in msgs.items()}  # metadata = what the file holds
    assert meta["message_count"] == sum(counts.values()) == summary.messages
    times = [lt for v in msgs.values() for lt, _ in v]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert meta["duration"]["nanoseconds"] == max(times) - min(times)
    n_intruder = sum(INTRUDER_ID in b for b in bodies.values())
    assert n_intruder > 100  # the intruder arrives early in this run
    want = {"/tf": ticks, "/mosquito/poses": ticks, "/mosquito/markers": ticks,
            "/mosquito/intruder/odom": n_intruder,
            "/rosout": len(events(run.path))}
    for g in range(GUARDIANS):
        assert len(cmds[g]) == 200
        want[f"/mosquito/guardian_{g}/odom"] = ticks
        want[f"/mosquito/guardian_{g}/accel_cmd"] = len(cmds[g])
    assert counts == want
    types = {"/tf": "tf2_msgs/msg/TFMessage", "/mosquito/poses": "geometry_msgs/msg/PoseArray",
             "/mosquito/markers": "visualization_msgs/msg/MarkerArray",
             "/rosout": "rcl_interfaces/msg/Log",
             "/mosquito/guardian_0/odom": "nav_msgs/msg/Odometry",
             "/mosquito/guardian_0/accel_cmd": "geometry_msgs/msg/AccelStamped"}
    for topic, typ in types.items():
        assert chans[topic] == (typ, "ros2msg", "cdr", "ros2")


def test_tf_and_poses_are_the_recorded_positions_at_the_recorded_log_times(bag):
    *_, msgs, _chans, (bodies, tick_time, _cmds) = bag
    tick_of = {t: k for k, t in tick_time.items()}
    assert len(tick_of) == len(tick_time)
    for (log_time, tf), (lt2, pa) in zip(msgs["/tf"], msgs["/mosquito/poses"], strict=True):
        k = tick_of[log_time]  # stamped with the log time of the tick's last pose cell
        assert lt2 == log_time and ns(pa.header.stamp) == log_time
        want = bodies[k]
        frames = {t.child_frame_id: t for t in tf.transforms}
        assert set(frames) == {("intruder" if i == INTRUDER_ID else f"guardian_{i}")
                               for i in want}
        for i, (kind, (x, y), (vx, vy)) in want.items():
            t = frames["intruder" if kind == Kind.INTRUDER else f"guardian_{i}"]
            assert t.header.frame_id == "world" and ns(t.header.stamp) == log_time
            v = t.transform.translation
            assert (v.x, v.y, v.z) == (x, y, 0.0)  # float64 end to end: exact
            q = t.transform.rotation
            if math.hypot(vx, vy) > 0:  # x axis along the velocity
                assert 2 * math.atan2(q.z, q.w) == pytest.approx(math.atan2(vy, vx), abs=1e-12)
        assert pa.header.frame_id == "world"
        assert [(p.position.x, p.position.y) for p in pa.poses] == [
            want[i][1] for i in sorted(want)]


def test_odometry_is_each_body_pose_and_velocity(bag):
    *_, msgs, _chans, (bodies, tick_time, _cmds) = bag
    tick_of = {t: k for k, t in tick_time.items()}
    for name, body in [(f"guardian_{g}", g) for g in range(GUARDIANS)] + [
            ("intruder", INTRUDER_ID)]:
        for log_time, od in msgs[f"/mosquito/{name}/odom"]:
            _kind, (x, y), (vx, vy) = bodies[tick_of[log_time]][body]
            assert od.header.frame_id == "world" and od.child_frame_id == name
            p = od.pose.pose.position
            assert (p.x, p.y, p.z) == (x, y, 0.0)
            # REP 105: the twist is in the body frame, whose x axis is the velocity's heading
            q, lin = od.pose.pose.orientation, od.twist.twist.linear
            yaw = 2 * math.atan2(q.z, q.w)
            assert lin.y == lin.z == 0.0
            assert lin.x * math.cos(yaw) == pytest.approx(vx, abs=1e-12)
            assert lin.x * math.sin(yaw) == pytest.approx(vy, abs=1e-12)


def test_one_accel_cmd_per_recorded_command_with_its_acceleration(bag):
    *_, msgs, _chans, (_bodies, _times, cmds) = bag
    for g in range(GUARDIANS):
        got = [(lt, (a.accel.linear.x, a.accel.linear.y), a.header.frame_id, ns(a.header.stamp))
               for lt, a in msgs[f"/mosquito/guardian_{g}/accel_cmd"]]
        assert got == [(lt, acc, "world", lt) for lt, acc in sorted(cmds[g])]


def test_the_capture_is_on_rosout(bag):
    run, *_, msgs, _chans, _rec = bag
    (cap,) = events(run.path, "capture")
    lines = [(lt, m) for lt, m in msgs["/rosout"] if m.msg.startswith("capture ")]
    assert len(lines) == 1
    lt, m = lines[0]
    assert m.msg.startswith(f"capture t={cap.t:.2f} s: guardian={cap.data['guardian']} ")
    assert m.level == 20 and m.name == "world" and ns(m.stamp) == lt  # INFO
    kinds = [m.msg.split(" ")[0] for _, m in msgs["/rosout"]]
    assert kinds == [e.kind for e in events(run.path)]


def test_markers_draw_the_foxglove_scene(bag):
    """Each MarkerArray is a full snapshot: DELETEALL, then per body a sphere at its recorded
    position in its phase colour, an arrow of length speed x 0.5 s plus the head, a trail ending
    at the body, and around a pursuer its rho_p and rho_a rings (A2)."""
    run, _s, _out, _meta, msgs, _chans, (bodies, tick_time, _cmds) = bag
    tick_of = {t: k for k, t in tick_time.items()}
    d = 0.25 * 0.5  # body diameter: 0.25 rho_p
    colours = {tuple(np.float32(PHASE_COLOURS[p])): p for p in Phase}
    pursuing_frames = 0
    for log_time, arr in msgs["/mosquito/markers"]:
        assert arr.markers[0].action == DELETEALL
        by_ns = defaultdict(list)
        for m in arr.markers[1:]:
            assert m.header.frame_id == "world" and ns(m.header.stamp) == log_time
            by_ns[m.ns].append(m)
        assert Counter(m.type for m in by_ns["protected_point"]) == {3: 1, TEXT: 1}
        for i, (kind, (x, y), (vx, vy)) in bodies[tick_of[log_time]].items():
            ms = by_ns[f"intruder/{i}" if kind == Kind.INTRUDER else f"guardian/{i}"]
            (sphere,) = [m for m in ms if m.type == SPHERE]
            assert (sphere.pose.position.x, sphere.pose.position.y) == (x, y)
            (arrow,) = [m for m in ms if m.type == ARROW]
            assert arrow.points[1].x == pytest.approx(math.hypot(vx, vy) * 0.5 + 0.4 * d)
            lines = [m for m in ms if m.type == LINE_STRIP]
            assert (lines[0].points[-1].x, lines[0].points[-1].y) == (x, y)  # the trail
            if kind == Kind.INTRUDER:
                continue
            c = sphere.color
            phase = colours[(np.float32(c.r), np.float32(c.g), np.float32(c.b))]
            rings = lines[1:]
            assert len(rings) == (2 if phase == Phase.PURSUIT else 0)
            for ring, rho in zip(rings, (0.5, 1.0), strict=False):  # rho_p, rho_a
                pts = ring.points
                assert (pts[0].x, pts[0].y) == (pts[-1].x, pts[-1].y)  # closed
                r = {round(math.hypot(p.x, p.y), 9) for p in pts}
                assert r == {rho} and (ring.pose.position.x, ring.pose.position.y) == (x, y)
            pursuing_frames += phase == Phase.PURSUIT
    assert pursuing_frames > 10  # guardian 1 pursues from t = 1.04 s to its capture


def test_distribution_choice_output_dir_and_refusals(recorded_run, tmp_path):
    assert default_distro() == next(d for d in ROS2_LTS if d in ros_distros())
    with pytest.raises(ConfigError, match="choose from .*humble.*jazzy"):
        export_ros2(recorded_run.path, tmp_path / "x", distro="rolling")
    out = tmp_path / "bag"
    s = export_ros2(recorded_run.path, out, distro="humble")
    meta = metadata(out)
    assert meta["version"] == s.bag_version == 8  # before Jazzy: QoS as a YAML string
    assert meta["custom_data"]["mosquito.ros_distro"] == "humble"
    with pytest.raises(LogError, match="--force"):
        export_ros2(recorded_run.path, out)
    export_ros2(recorded_run.path, out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["bag.mcap", "metadata.yaml"]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(LogError, match="not a rosbag2 directory"):
        export_ros2(recorded_run.path, other, overwrite=True)
    assert (other / "keep.txt").read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no leftovers


#: `mosquito` with rosbags not installed
NO_ROSBAGS = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "rosbags":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Block())
from agent.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_cli_one_line_errors(recorded_run, tmp_path):
    def mosquito(*args, script="from agent.cli import main; import sys; sys.exit(main())"):
        return subprocess.run([sys.executable, "-c", script, "export", *map(str, args)],
                              capture_output=True, text=True, cwd=ROOT, timeout=120)

    r = mosquito("--ros2", recorded_run.path, "-o", tmp_path / "b", "--ros-distro", "rolling")
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1
    assert "choose from" in r.stderr and "lyrical" in r.stderr and "Traceback" not in r.stderr
    r = mosquito("--ros2", recorded_run.path, "-o", tmp_path / "b", script=NO_ROSBAGS)
    assert r.returncode == 2 and "pip install 'mosquito-swarm[ros2]'" in r.stderr
    assert not (tmp_path / "b").exists()
    r = mosquito("--ros2", recorded_run.path, "-o", tmp_path / "b", "--json")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "b" / "metadata.yaml").exists() and '"frames": 200' in r.stdout

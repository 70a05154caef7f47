"""`mosquito export --ros2 IN.mcap -o OUT/`: a recorded run as a rosbag2 directory.

The bag (MCAP storage, `metadata.yaml`, CDR messages with their `ros2msg` schemas) is written
with the `rosbags` library and the type store of one ROS 2 distribution (`--ros-distro`, default
the newest LTS rosbags knows). It holds the frames of the Foxglove export
(`logs.foxglove_export.frames_and_notes`: one per world tick or mocap frame), each body's pose
and velocity, the scene the Foxglove export draws (`logs.foxglove.SceneRenderer`, translated
primitive by primitive into markers), every recorded command and every event. All in the frame
`world` (O at its origin), metres, z = 0; the topics and conventions are in docs/logs.md, "ROS 2".

Every message is stamped, in the bag and in its header, with the recording's log time (the
recorder's receive time [ns]), as in the Foxglove export: `ros2 bag play` replays the run at the
pace it was recorded; the simulated time is in each event's text (`t=...`).
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent import __version__
from agent.errors import ConfigError, LogError
from agent.extras import require
from agent.messages import INTRUDER_ID
from agent.perception import Kind
from agent.progress import bar
from logs.foxglove_export import (
    SOURCE_METADATA,
    assembler_for,
    clock_count,
    frames_and_notes,
    open_run,
    view_warnings,
)
from logs.frames import Frame, Note

WORLD = "world"
#: ROS 2 LTS releases, newest first (REP 2000: the May release of every even year, 5 years)
ROS2_LTS = ("lyrical", "jazzy", "humble")
#: the first distribution whose rosbag2 writes metadata version 9 (QoS as a YAML list)
_V9_FROM = "jazzy"
#: rcl_interfaces/msg/Log levels of foxglove.Log's (UNKNOWN, DEBUG, INFO, WARNING, ERROR, FATAL)
_ROS_LEVEL = {0: 20, 1: 10, 2: 20, 3: 30, 4: 40, 5: 50}
_TIME = "builtin_interfaces/msg/Time"
_MARKER = "visualization_msgs/msg/Marker"


# ---- distributions ------------------------------------------------------------------------


def ros_distros() -> list[str]:
    """The ROS 2 distributions rosbags has a type store for, oldest first."""
    stores = require("rosbags.typesys", "ros2").Stores
    return [s.value.removeprefix("ros2_") for s in stores if s.value.startswith("ros2_")]


def default_distro() -> str:
    """The newest LTS rosbags knows (Lyrical Luth, May 2026, with rosbags >= 0.11.9)."""
    known = ros_distros()
    return next((d for d in ROS2_LTS if d in known), known[-1])


def typestore_for(distro: str) -> tuple[Any, int]:
    """(rosbags type store, rosbag2 metadata version) of a distribution; ConfigError listing the
    choices if rosbags has none for it."""
    known = ros_distros()
    if distro not in known:
        raise ConfigError(f"--ros-distro {distro!r}: not a ROS 2 distribution rosbags knows; "
                          f"choose from {', '.join(known)}")
    ts = require("rosbags.typesys", "ros2")
    version = 9 if known.index(distro) >= known.index(_V9_FROM) else 8
    return ts.get_typestore(ts.Stores(f"ros2_{distro}")), version


def body_frame(body_id: int, kind: int) -> str:
    """The tf frame of a body: `guardian_<id>`, `intruder` (the first intruder), `intruder_<id>`."""
    if kind != Kind.INTRUDER:
        return f"guardian_{body_id}"
    return "intruder" if body_id == INTRUDER_ID else f"intruder_{body_id}"


def heading(vx: float, vy: float) -> tuple[float, float]:
    """(z, w) of the yaw quaternion along the velocity, as the Foxglove export's /tf (identity
    at rest): the model is a point mass, its x axis is taken along its velocity."""
    if vx == 0.0 and vy == 0.0:
        return 0.0, 1.0
    half = 0.5 * math.atan2(vy, vx)
    return math.sin(half), math.cos(half)


# ---- messages -----------------------------------------------------------------------------


class RosMessages:
    """The ROS messages of frames, commands, scenes and events, as rosbags objects of one type
    store. `new(type, **fields)` fills the fields a distribution has and the caller leaves out
    with zeros (Marker's texture and mesh_file exist from Humble on, for instance)."""

    def __init__(self, typestore: Any) -> None:
        from rosbags.interfaces import Nodetype

        self.ts = typestore
        self._base, self._name = Nodetype.BASE, Nodetype.NAME
        self._array = Nodetype.ARRAY
        self._defaults: dict[str, dict[str, Any]] = {}
        # the small all-float types every message is made of, built directly (the hot path)
        types = typestore.types
        self._point, self._vector = (types["geometry_msgs/msg/Point"],
                                     types["geometry_msgs/msg/Vector3"])
        self._quaternion = types["geometry_msgs/msg/Quaternion"]
        self._rgba, self._time = types["std_msgs/msg/ColorRGBA"], types[_TIME]

    def new(self, typename: str, **kw: Any) -> Any:
        d = self._defaults.get(typename)
        if d is None:
            d = self._defaults[typename] = {
                name: self._default(desc) for name, desc in self.ts.fielddefs[typename][1]}
        return self.ts.types[typename](**{**d, **kw})

    def _default(self, desc: tuple) -> Any:
        kind, arg = desc
        if kind == self._base:
            typ = arg[0]
            return ("" if "string" in typ else False if typ == "bool"
                    else 0.0 if typ.startswith("float") else 0)
        if kind == self._name:
            return self.new(arg)
        sub, n = arg  # an array (n) or a sequence (empty)
        n = n if kind == self._array else 0
        if sub[0] == self._base and "string" not in sub[1][0]:
            return np.zeros(n, dtype=np.bool_ if sub[1][0] == "bool" else sub[1][0].replace(
                "byte", "uint8").replace("char", "uint8"))
        return [self._default(sub) for _ in range(n)]

    def serialize(self, msg: Any) -> memoryview:
        return self.ts.serialize_cdr(msg, msg.__msgtype__)

    # ---- building blocks ----
    def stamp(self, ns: int) -> Any:
        return self._time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)

    def header(self, ns: int, frame: str = WORLD) -> Any:
        return self.new("std_msgs/msg/Header", stamp=self.stamp(ns), frame_id=frame)

    def pose(self, x: float, y: float, vx: float, vy: float) -> Any:
        z, w = heading(vx, vy)
        return self.new("geometry_msgs/msg/Pose", position=self._point(x=x, y=y, z=0.0),
                        orientation=self._quaternion(x=0.0, y=0.0, z=z, w=w))

    # ---- per frame, per command, per event ----
    def frame_messages(self, frame: Frame) -> tuple[Any, Any, list[tuple[str, Any]]]:
        """(TFMessage, PoseArray, [(body frame, Odometry)]) of one frame. Odometry after
        REP 105: pose in `world`, twist in the body's frame (x along its velocity), so
        twist.linear = (speed, 0, 0); no angular rate (0) and no covariance (zeros)."""
        hdr = self.header(frame.log_time)
        tfs, poses, odoms = [], [], []
        for i, k, (x, y), (vx, vy) in zip(frame.ids.tolist(), frame.kinds.tolist(),
                                          frame.pos.tolist(), frame.vel.tolist(), strict=True):
            child = body_frame(i, k)
            pose = self.pose(x, y, vx, vy)
            poses.append(pose)
            tfs.append(self.new("geometry_msgs/msg/TransformStamped", header=hdr,
                                child_frame_id=child, transform=self.new(
                                    "geometry_msgs/msg/Transform", rotation=pose.orientation,
                                    translation=self._vector(x=x, y=y, z=0.0))))
            twist = self.new("geometry_msgs/msg/Twist", linear=self._vector(
                x=math.hypot(vx, vy), y=0.0, z=0.0))
            odoms.append((child, self.new(
                "nav_msgs/msg/Odometry", header=hdr, child_frame_id=child,
                pose=self.new("geometry_msgs/msg/PoseWithCovariance", pose=pose),
                twist=self.new("geometry_msgs/msg/TwistWithCovariance", twist=twist))))
        return (self.new("tf2_msgs/msg/TFMessage", transforms=tfs),
                self.new("geometry_msgs/msg/PoseArray", header=hdr, poses=poses), odoms)

    def accel(self, log_time: int, acc: tuple[float, float]) -> Any:
        """A command's acceleration [m/s^2, world frame] (eq. (13), before saturation)."""
        return self.new("geometry_msgs/msg/AccelStamped", header=self.header(log_time),
                        accel=self.new("geometry_msgs/msg/Accel",
                                       linear=self._vector(x=acc[0], y=acc[1], z=0.0)))

    def log(self, pb: Any) -> Any:
        """A decoded foxglove.Log (the Foxglove export's event line) as rcl_interfaces/Log."""
        ns = pb.timestamp.seconds * 1_000_000_000 + pb.timestamp.nanos
        return self.new("rcl_interfaces/msg/Log", stamp=self.stamp(ns),
                        level=_ROS_LEVEL.get(pb.level, 20), name=pb.name, msg=pb.message)

    # ---- the scene ----
    def markers(self, pb: Any, text_height: float) -> Any:
        """A decoded foxglove.SceneUpdate as a MarkerArray: a DELETEALL when the update deletes
        everything, then one marker per primitive (namespace: the entity id; id: its index in
        the entity). Spheres, cubes, cylinders, arrows (start and end points: shaft and head
        diameters, head length), lines (a loop closed by its first point) and texts (height
        `text_height` [m]: Foxglove's are sized in pixels)."""
        P, V = self._point, self._vector
        out = [self.new(_MARKER, action=3) for d in pb.deletions if d.type == 1][:1]
        for e in pb.entities:
            hdr = self.header(e.timestamp.seconds * 1_000_000_000 + e.timestamp.nanos,
                              e.frame_id)
            prims: list[tuple[int, Any, Any, Any, dict]] = []
            for typ, shapes in ((2, e.spheres), (1, e.cubes), (3, e.cylinders)):
                prims += [(typ, s.pose, V(x=s.size.x, y=s.size.y, z=s.size.z), s.color, {})
                          for s in shapes]
            for a in e.arrows:
                ends = [P(x=0.0, y=0.0, z=0.0), P(x=a.shaft_length + a.head_length, y=0.0, z=0.0)]
                prims.append((0, a.pose, V(x=a.shaft_diameter, y=a.head_diameter,
                                           z=a.head_length), a.color, {"points": ends}))
            for ln in e.lines:
                pts = [P(x=p.x, y=p.y, z=p.z) for p in ln.points]
                if ln.indices:
                    pts = [pts[i] for i in ln.indices]
                if ln.type == 1 and pts:  # LINE_LOOP
                    pts.append(pts[0])
                prims.append((5 if ln.type == 2 else 4, ln.pose,  # LINE_LIST, LINE_STRIP
                              V(x=ln.thickness, y=0.0, z=0.0), ln.color, {"points": pts}))
            prims += [(9, t.pose, V(x=0.0, y=0.0, z=text_height), t.color, {"text": t.text})
                      for t in e.texts]  # TEXT_VIEW_FACING
            for j, (typ, pose, scale, c, extra) in enumerate(prims):
                p, o = pose.position, pose.orientation
                out.append(self.new(
                    _MARKER, header=hdr, ns=e.id, id=j, type=typ, action=0, scale=scale,
                    pose=self.new("geometry_msgs/msg/Pose", position=P(x=p.x, y=p.y, z=p.z),
                                  orientation=self._quaternion(x=o.x, y=o.y, z=o.z, w=o.w)),
                    color=self._rgba(r=c.r, g=c.g, b=c.b, a=c.a), **extra))
        return self.new("visualization_msgs/msg/MarkerArray", markers=out)


class FoxgloveDecoder:
    """Reads back the Foxglove SDK's messages (opaque objects) through their own protobuf
    schemas, so the bag shows exactly what the Foxglove export shows."""

    def __init__(self) -> None:
        from foxglove import messages as fm
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        def cls(sdk_type: Any) -> Any:
            schema = sdk_type.get_schema()
            pool = descriptor_pool.DescriptorPool()
            for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(f)
            return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))

        self._scene, self._log = cls(fm.SceneUpdate), cls(fm.Log)

    def scene(self, update: Any) -> Any:
        return self._scene.FromString(update.encode())

    def log(self, entry: Any) -> Any:
        return self._log.FromString(entry.encode())


# ---- the export ---------------------------------------------------------------------------


@dataclass
class Ros2Summary:
    input: str
    output: str
    distro: str
    bag_version: int
    topics: dict[str, int] = field(default_factory=dict)
    """messages per topic"""
    frames: int = 0
    events: int = 0
    commands: int = 0
    size_bytes: int = 0
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    recovered: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return sum(self.topics.values())

    @property
    def speedup(self) -> float:
        """Simulated time exported per second of wall time."""
        return self.sim_time_s / self.wall_s if self.wall_s > 0 else float("inf")


def _timeline(run: Any) -> Iterator[tuple[int, int, Any]]:
    """(log time, order, item) of every frame, note and command of the run, by log time: the
    frames and notes of the Foxglove export merged with every recorded command."""
    views = ((x.log_time, 0, x) for x in frames_and_notes(run, assembler_for(run)))

    def commands() -> Iterator[tuple[int, int, Any]]:
        for _topic, log_time, msg in run.stream(("cmd",)):
            yield log_time, 1, msg

    return heapq.merge(views, commands(), key=lambda x: (x[0], x[1]))


def _check_out(out: Path, overwrite: bool) -> None:
    """Refuse an existing OUT, unless --force and it is a bag directory (metadata.yaml and
    storage files only), which is then replaced."""
    if not out.exists():
        return
    if not overwrite:
        raise LogError(f"{out} exists: remove it or pass --force to overwrite it")
    if not out.is_dir() or not (out / "metadata.yaml").exists() or any(
            p.is_dir() or p.suffix not in (".yaml", ".mcap", ".db3", ".zstd")
            for p in out.iterdir()):
        raise LogError(f"{out} exists and is not a rosbag2 directory: not replacing it, even "
                       "with --force; give another -o")


def export_ros2(in_path: str | Path, out_dir: str | Path, *, distro: str | None = None,
                overwrite: bool = False, trail_s: float = 5.0,
                progress: bool | None = False, json_out: bool = False,
                quiet: bool = False) -> Ros2Summary:
    """Write the run at `in_path` as a rosbag2 directory `out_dir`; return what was written."""
    require("rosbags", "ros2")
    require("foxglove", "foxglove")  # the scene is the Foxglove export's, read back through
    require("google.protobuf", "foxglove")  # its protobuf schemas
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    from logs.foxglove import SceneRenderer, ViewStyle, note_log

    distro = distro or default_distro()
    ts, version = typestore_for(distro)
    in_path, out_dir = Path(in_path), Path(out_dir)
    _check_out(out_dir, overwrite)
    t0 = time.perf_counter()
    run = open_run(in_path)
    s = Ros2Summary(str(in_path), str(out_dir), distro, version, recovered=run.log.recovered,
                    warnings=view_warnings(run))
    style = ViewStyle.for_scenario(run.scenario, trail_s=trail_s)
    renderer, fox, ros = SceneRenderer(style), FoxgloveDecoder(), RosMessages(ts)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        writer = Writer(tmp / out_dir.name, version=version,
                        storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        conns: dict[str, Any] = {}
        with writer, bar(clock_count(run) or None, "ros2 export", "frame", enabled=progress,
                         json=json_out, quiet=quiet, leave=False) as pbar:

            def put(topic: str, log_time: int, msg: Any) -> None:
                conn = conns.get(topic)
                if conn is None:
                    conn = conns[topic] = writer.add_connection(topic, msg.__msgtype__,
                                                                typestore=ts)
                writer.write(conn, log_time, ros.serialize(msg))
                s.topics[topic] = s.topics.get(topic, 0) + 1

            t_first = t_last = None
            for log_time, _, item in _timeline(run):
                if isinstance(item, Frame):
                    pbar.update(1)
                    renderer.observe(item)
                    tf, poses, odoms = ros.frame_messages(item)
                    put("/tf", log_time, tf)
                    put("/mosquito/poses", log_time, poses)
                    for child, odom in odoms:
                        put(f"/mosquito/{child}/odom", log_time, odom)
                    put("/mosquito/markers", log_time, ros.markers(
                        fox.scene(renderer.scene(item)), style.body_diameter))
                    s.frames += 1
                    t_first = item.t if t_first is None else t_first
                    t_last = item.t
                elif isinstance(item, Note):
                    put("/rosout", log_time, ros.log(fox.log(note_log(item))))
                    s.events += 1
                else:  # a Command
                    put(f"/mosquito/guardian_{item.id}/accel_cmd", log_time,
                        ros.accel(log_time, item.acc))
                    s.commands += 1
            if s.frames == 0:
                raise LogError(f"{in_path}: no pose frame in the recording: nothing to export")
            meta = run.log.metadata.get("mosquito.run")
            writer.set_custom_data("mosquito.source", in_path.name)
            writer.set_custom_data("mosquito.tool", "mosquito export --ros2")
            writer.set_custom_data("mosquito.package_version", __version__)
            writer.set_custom_data("mosquito.ros_distro", distro)
            if meta:
                writer.set_custom_data(SOURCE_METADATA, json.dumps(meta, sort_keys=True))
        if out_dir.exists():  # --force, checked above to be a bag directory
            shutil.rmtree(out_dir)
        os.replace(tmp / out_dir.name, out_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    s.sim_time_s = 0.0 if t_first is None else t_last - t_first
    s.size_bytes = sum(p.stat().st_size for p in out_dir.iterdir())
    if run.drops.total:
        s.warnings.append(f"warning: {run.drops.total} bad payload(s) skipped "
                          f"({run.drops.last_error})")
    s.wall_s = time.perf_counter() - t0
    return s


def export_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito export --ros2`."""
    out = args.out or args.input.with_name(args.input.stem + "_ros2")
    s = export_ros2(args.input, out, distro=args.ros_distro, overwrite=args.force,
                    trail_s=args.trail, progress=getattr(args, "progress", None),
                    json_out=args.json, quiet=getattr(args, "quiet", False))
    for line in s.warnings:
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps({"input": s.input, "output": s.output, "ros_distro": s.distro,
                          "bag_version": s.bag_version, "topics": s.topics,
                          "messages": s.messages, "frames": s.frames, "events": s.events,
                          "commands": s.commands, "size_bytes": s.size_bytes,
                          "sim_time_s": round(s.sim_time_s, 6), "wall_s": round(s.wall_s, 4),
                          "speedup": round(s.speedup, 2), "recovered": s.recovered}))
    else:
        print(f"{s.output}/: rosbag2 (MCAP, ROS 2 {s.distro}), {len(s.topics)} topics, "
              f"{s.messages} messages ({s.frames} frames, {s.commands} commands, {s.events} "
              f"events), {s.size_bytes / 1e6:.1f} MB; {s.sim_time_s:.1f} s of run exported in "
              f"{s.wall_s:.2f} s; play it with `ros2 bag play {s.output}`")
    return 0

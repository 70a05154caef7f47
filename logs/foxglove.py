"""The one conversion from the project's frames and events to Foxglove's well-known schemas.

Written with the official `foxglove-sdk` (its `foxglove.messages` types, protobuf encoding). The
export (`logs.foxglove_export`) and the live viewer (`logs.foxglove_live`) both build their
messages here, so a recorded run and a live one look the same in Foxglove.

Channels (all in the frame "world"; positions [m], velocities [m/s], z = 0):

    /scene            foxglove.SceneUpdate      one per tick: a full snapshot (deletes, then adds)
    /tf               foxglove.FrameTransforms  world -> guardian_<id> / intruder_<id>
    /events           foxglove.Log              pursuit start, capture, escape, lost, faults, ...
    /swarm            JSON mosquito.SwarmSeries     swarm averages per tick (Fig. 8b, Fig. 9)
    /guardian/<id>    JSON mosquito.GuardianSeries  one guardian per tick (Fig. 8b, Fig. 9)

Scene (Fig. 8a): each guardian a sphere coloured by its phase with an arrow for its velocity
(length = speed x `arrow_s`) and its trail over the last `trail_s` (5 s, as in Fig. 8a); a
pursuing guardian also carries its rho_p and rho_a rings (A2); each intruder with its arrow and
trail (a lone one in red, several each in its own colour, `intruder_colour`); from each pursuer a
line to the body it chases (entity `pursuit/<id>`, in its target's colour: who chases whom); the
protected point O in green. Series: radial speed v_r = v . r / |r| and tangential
speed v_t = (r x v) / |r| about O, angular momentum h = r x v (eq. (16) drives it to h_des),
distance to the intruder, and the h_des in force.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import foxglove
import numpy as np
from foxglove import channels as fc
from foxglove import messages as fm

from agent.config import Scenario
from agent.messages import INTRUDER_ID
from agent.perception import Phase
from logs.frames import Frame, Note

WORLD = "world"

#: colours (r, g, b) in 0..1: Okabe-Ito, readable for colour-blind viewers
PHASE_COLOURS: dict[int, tuple[float, float, float]] = {
    Phase.SWARMING: (0.00, 0.45, 0.70),  # blue
    Phase.PURSUIT: (0.90, 0.62, 0.00),  # orange
    Phase.LOST: (0.60, 0.60, 0.60),  # grey
    Phase.FAILSAFE: (0.80, 0.47, 0.65),  # reddish purple
}
INTRUDER_COLOUR = (0.84, 0.10, 0.11)  # red
#: several intruders: one colour each by id (the first, 1000, red as a lone intruder)
INTRUDER_COLOURS: tuple[tuple[float, float, float], ...] = (
    INTRUDER_COLOUR, (0.58, 0.20, 0.75), (0.55, 0.35, 0.05), (0.10, 0.55, 0.55),
    (0.95, 0.35, 0.60), (0.45, 0.50, 0.05))
PROTECTED_COLOUR = (0.00, 0.62, 0.45)  # bluish green
RHO_P_COLOUR = (0.90, 0.62, 0.00)
RHO_A_COLOUR = (0.95, 0.90, 0.25)
PHASE_NAMES = {int(p): p.name.lower() for p in Phase}

TOPIC_SCENE, TOPIC_TF, TOPIC_EVENTS, TOPIC_SWARM = "/scene", "/tf", "/events", "/swarm"


def guardian_topic(gid: int) -> str:
    return f"/guardian/{int(gid)}"


@dataclass(frozen=True)
class ViewStyle:
    """How the scene is drawn (lengths [m], times [s])."""

    rho_p: float = 0.5
    rho_a: float = 1.0
    trail_s: float = 5.0
    """trail length, as in Fig. 8a"""
    trail_step_s: float = 0.1
    """one trail point per this much simulated time (plus the current position)"""
    arrow_s: float = 0.5
    """velocity arrow length = speed x arrow_s"""
    body_diameter: float = 0.125

    @classmethod
    def for_scenario(cls, scenario: Scenario | None, **kw: Any) -> ViewStyle:
        if scenario is None:
            return cls(**kw)
        p = scenario.perception
        kw.setdefault("body_diameter", 0.25 * p.rho_p)
        return cls(rho_p=p.rho_p, rho_a=p.rho_a, **kw)


def intruder_colour(body_id: int) -> tuple[float, float, float]:
    """The (r, g, b) of an intruder among several, by its id."""
    return INTRUDER_COLOURS[(int(body_id) - INTRUDER_ID) % len(INTRUDER_COLOURS)]


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> fm.Color:
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def timestamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=int(ns) // 1_000_000_000, nsec=int(ns) % 1_000_000_000)


def _yaw_quat(vx: float, vy: float) -> fm.Quaternion:
    if vx == 0.0 and vy == 0.0:
        return fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    half = 0.5 * math.atan2(vy, vx)
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _ring(radius: float, n: int = 64) -> list[fm.Point3]:
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return [fm.Point3(x=float(radius * math.cos(x)), y=float(radius * math.sin(x)), z=0.0)
            for x in a]


@dataclass
class _Trail:
    times: deque = field(default_factory=deque)  # [s], one per trail_step_s
    points: deque = field(default_factory=deque)  # the Point3 of each time
    last_t: float = -math.inf


class SceneRenderer:
    """Frames -> Foxglove messages. `observe` every frame (trails), `render` the ones to show."""

    def __init__(self, style: ViewStyle) -> None:
        self.style = style
        self._trails: dict[int, _Trail] = {}
        self._ring_p = _ring(style.rho_p)
        self._ring_a = _ring(style.rho_a)
        self._identity = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        self._origin = fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=self._identity)
        d = style.body_diameter
        self._body = fm.Vector3(x=d, y=d, z=d)
        self._intruder_body = fm.Vector3(x=1.3 * d, y=1.3 * d, z=1.3 * d)
        self._phase_c = {k: _colour(v) for k, v in PHASE_COLOURS.items()}
        self._trail_c = {k: _colour(v, 0.6) for k, v in PHASE_COLOURS.items()}
        self._intruder_c, self._intruder_trail_c = _colour(INTRUDER_COLOUR), _colour(
            INTRUDER_COLOUR, 0.6)
        self._intruders_c = {n: (_colour(c), _colour(c, 0.6), _colour(c, 0.85))
                             for n, c in enumerate(INTRUDER_COLOURS)}
        self._white = _colour((1.0, 1.0, 1.0), 0.9)
        self._rho_p_c, self._rho_a_c = _colour(RHO_P_COLOUR, 0.9), _colour(RHO_A_COLOUR, 0.7)
        self._protected = self._protected_point()
        self._kv_phase = {k: fm.KeyValuePair(key="phase", value=v) for k, v in PHASE_NAMES.items()}
        self._kv_intruder = fm.KeyValuePair(key="phase", value="intruder")

    # ---- trails (every frame) ------------------------------------------------------------
    def observe(self, frame: Frame) -> None:
        s = self.style
        t = frame.t
        for i, (x, y) in zip(frame.ids.tolist(), frame.pos.tolist(), strict=True):
            tr = self._trails.get(i)
            if tr is None:
                tr = self._trails[i] = _Trail()
            if t < tr.last_t:  # time went back (replay loop): start afresh
                tr.times.clear()
                tr.points.clear()
                tr.last_t = -math.inf
            if t - tr.last_t >= s.trail_step_s - 1e-9:
                tr.times.append(t)
                tr.points.append(fm.Point3(x=x, y=y, z=0.0))
                tr.last_t = t
            while tr.times and tr.times[0] < t - s.trail_s - 1e-9:
                tr.times.popleft()
                tr.points.popleft()

    def _trail_points(self, gid: int, x: float, y: float) -> list[fm.Point3]:
        tr = self._trails.get(gid)
        pts = list(tr.points) if tr else []
        pts.append(fm.Point3(x=x, y=y, z=0.0))
        return pts

    # ---- scene ---------------------------------------------------------------------------
    def scene(self, frame: Frame) -> fm.SceneUpdate:
        s = self.style
        ts = timestamp(frame.log_time)
        tick = fm.KeyValuePair(key="tick", value=str(frame.tick))
        ents = [self._protected_entity(ts)]
        d = s.body_diameter
        arrow_kw = {"shaft_diameter": 0.2 * d, "head_length": 0.4 * d, "head_diameter": 0.45 * d}
        strip, loop = fm.LinePrimitiveLineType.LineStrip, fm.LinePrimitiveLineType.LineLoop
        ids, pos = frame.ids.tolist(), frame.pos.tolist()
        several = int(np.count_nonzero(frame.phase < 0)) > 1
        chases = []
        for gid, ph, tgt, (x, y), (vx, vy) in zip(
                ids, frame.phase.tolist(), frame.target.tolist(), pos, frame.vel.tolist(),
                strict=True):
            intruder = ph < 0
            pose = fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0), orientation=self._identity)
            if intruder and several:
                colour, trail_i, _ = self._of_intruder(gid)
            else:
                colour, trail_i = self._intruder_c, self._intruder_trail_c
            if not intruder:
                colour = self._phase_c.get(ph, self._white)
            speed = math.hypot(vx, vy)
            arrows = []
            if speed > 1e-9:
                arrows.append(fm.ArrowPrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0),
                                 orientation=_yaw_quat(vx, vy)),
                    shaft_length=speed * s.arrow_s, color=colour, **arrow_kw))
            trail_c = trail_i if intruder else self._trail_c.get(ph, self._white)
            lines = [fm.LinePrimitive(type=strip, pose=self._origin, thickness=0.02,
                                      points=self._trail_points(gid, x, y), color=trail_c)]
            if ph == Phase.PURSUIT:  # the ranges of (A2) around a pursuer
                lines.append(fm.LinePrimitive(type=loop, pose=pose, thickness=0.015,
                                              points=self._ring_p, color=self._rho_p_c))
                lines.append(fm.LinePrimitive(type=loop, pose=pose, thickness=0.015,
                                              points=self._ring_a, color=self._rho_a_c))
            if intruder:
                name, label = f"intruder/{gid}", self._kv_intruder
                text = f"T{gid - INTRUDER_ID}" if several else "T"
            else:
                name, text = f"guardian/{gid}", str(gid)
                label = self._kv_phase.get(ph) or fm.KeyValuePair(key="phase", value=str(ph))
            meta = [label, tick]
            if tgt >= 0:
                meta.append(fm.KeyValuePair(key="target", value=str(tgt)))
                chases.append((gid, tgt, x, y))
            texts = [fm.TextPrimitive(
                pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.8 * d), orientation=self._identity),
                billboard=True, font_size=14.0, scale_invariant=True, color=self._white,
                text=text)]
            ents.append(fm.SceneEntity(
                timestamp=ts, frame_id=WORLD, id=name, metadata=meta,
                spheres=[fm.SpherePrimitive(pose=pose, size=self._intruder_body if intruder
                                            else self._body, color=colour)],
                arrows=arrows, lines=lines, texts=texts))
        where = dict(zip(ids, pos, strict=True))
        for gid, tgt, x, y in chases:  # who chases whom
            if tgt in where:
                ents.append(self._chase(ts, tick, gid, tgt, (x, y), where[tgt]))
        return fm.SceneUpdate(
            deletions=[fm.SceneEntityDeletion(timestamp=ts, type=fm.SceneEntityDeletionType.All)],
            entities=ents)

    def _of_intruder(self, gid: int) -> tuple[fm.Color, fm.Color, fm.Color]:
        """body, trail and chase-line colours of an intruder among several"""
        return self._intruders_c[(int(gid) - INTRUDER_ID) % len(INTRUDER_COLOURS)]

    def _chase(self, ts: fm.Timestamp, tick: fm.KeyValuePair, gid: int, tgt: int,
               a: tuple[float, float], b: tuple[float, float]) -> fm.SceneEntity:
        """The line from pursuer gid (at a) to its target tgt (at b), in the target's colour."""
        line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=self._origin,
                                thickness=0.015, color=self._of_intruder(tgt)[2],
                                points=[fm.Point3(x=a[0], y=a[1], z=0.0),
                                        fm.Point3(x=b[0], y=b[1], z=0.0)])
        return fm.SceneEntity(timestamp=ts, frame_id=WORLD, id=f"pursuit/{gid}", lines=[line],
                              metadata=[fm.KeyValuePair(key="guardian", value=str(gid)),
                                        fm.KeyValuePair(key="target", value=str(tgt)), tick])

    def _protected_point(self) -> tuple:
        d = self.style.body_diameter
        return (fm.CylinderPrimitive(pose=self._origin,
                                     size=fm.Vector3(x=1.2 * d, y=1.2 * d, z=0.02),
                                     bottom_scale=1.0, top_scale=1.0,
                                     color=_colour(PROTECTED_COLOUR, 0.9)),
                fm.TextPrimitive(pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=d),
                                              orientation=self._identity),
                                 billboard=True, font_size=14.0, scale_invariant=True,
                                 color=_colour(PROTECTED_COLOUR), text="O"))

    def _protected_entity(self, ts: fm.Timestamp) -> fm.SceneEntity:
        cyl, text = self._protected
        return fm.SceneEntity(timestamp=ts, frame_id=WORLD, id="protected_point",
                              cylinders=[cyl], texts=[text])

    def transforms(self, frame: Frame) -> fm.FrameTransforms:
        ts = timestamp(frame.log_time)
        out = []
        for j, gid in enumerate(frame.ids.tolist()):
            x, y = frame.pos[j].tolist()
            vx, vy = frame.vel[j].tolist()
            child = f"intruder_{gid}" if frame.phase[j] < 0 else f"guardian_{gid}"
            out.append(fm.FrameTransform(timestamp=ts, parent_frame_id=WORLD,
                                         child_frame_id=child,
                                         translation=fm.Vector3(x=x, y=y, z=0.0),
                                         rotation=_yaw_quat(vx, vy)))
        return fm.FrameTransforms(transforms=out)


# ---- series for Plot panels ---------------------------------------------------------------


def series(frame: Frame, style: ViewStyle) -> tuple[dict[int, dict], dict]:
    """Per-guardian rows (topic /guardian/<id>) and the swarm row (/swarm) of one frame.

    About O: r = |r|, radial speed v_r = v . r / |r|, angular momentum h = r x v [m^2/s]
    (eq. (16) drives it to h_des), tangential speed v_t = h / |r| (+: counter-clockwise).
    Plain Python: a frame holds a dozen bodies, too few for numpy to pay off.
    """
    ids, phases, targets = frame.ids.tolist(), frame.phase.tolist(), frame.target.tolist()
    pos, vel = frame.pos.tolist(), frame.vel.tolist()
    where = {i: p for i, p in zip(ids, pos, strict=True)}
    intruders = [p for p, ph in zip(pos, phases, strict=True) if ph < 0]
    h_des, t, tick = frame.h_des, frame.t, frame.tick
    rows: dict[int, dict] = {}
    d_pursuer = d_nearest = None
    sum_vr = sum_vt = sum_h = 0.0
    counts = {Phase.PURSUIT: 0, Phase.LOST: 0, Phase.FAILSAFE: 0}
    for gid, ph, tgt, (x, y), (vx, vy) in zip(ids, phases, targets, pos, vel, strict=True):
        if ph < 0:
            continue
        r = math.hypot(x, y)
        h = x * vy - y * vx
        v_r, v_t = ((x * vx + y * vy) / r, h / r) if r > 1e-12 else (0.0, 0.0)
        row = {"t": t, "tick": tick, "phase": ph, "phase_name": PHASE_NAMES.get(ph, "?"),
               "x": x, "y": y, "r": r, "v_radial": v_r, "v_tangential": v_t,
               "speed": math.hypot(vx, vy), "h": h, "rho_p": style.rho_p, "rho_a": style.rho_a}
        if intruders:
            d = min(math.hypot(x - p[0], y - p[1]) for p in intruders)
            row["d_intruder"] = d
            d_nearest = d if d_nearest is None else min(d, d_nearest)
        if tgt >= 0 and tgt in where:
            p = where[tgt]
            d = math.hypot(x - p[0], y - p[1])
            row["target"], row["d_target"] = tgt, d
            d_pursuer = d if d_pursuer is None else min(d, d_pursuer)
        if h_des is not None:
            row["h_des"] = h_des
        if ph in counts:
            counts[ph] += 1
        sum_vr += abs(v_r)
        sum_vt += abs(v_t)
        sum_h += h
        rows[gid] = row
    n = len(rows)
    swarm = {"t": t, "tick": tick, "n_guardians": n, "n_pursuing": counts[Phase.PURSUIT],
             "n_lost": counts[Phase.LOST], "n_failsafe": counts[Phase.FAILSAFE],
             "rho_p": style.rho_p, "rho_a": style.rho_a}
    if n:
        swarm["v_radial_mean"] = sum_vr / n
        swarm["v_tangential_mean"] = sum_vt / n
        swarm["h_mean"] = sum_h / n
    if intruders:
        swarm["intruder_r"] = math.hypot(*intruders[0])
    if d_nearest is not None:
        swarm["d_nearest"] = d_nearest
    if d_pursuer is not None:
        swarm["d_pursuer"] = d_pursuer
    if h_des is not None:
        swarm["h_des"] = h_des
        swarm["h_des_abs"] = abs(h_des)
    return rows, swarm


_JSON_FORMATS: dict[tuple, str] = {}


def to_json(row: dict) -> bytes:
    """A series row as JSON: finite floats (repr is valid JSON), ints, plain-word strings.

    One cached %-format per key layout: several times faster than json.dumps."""
    keys = tuple(row)
    fmt = _JSON_FORMATS.get(keys)
    if fmt is None:
        fmt = _JSON_FORMATS[keys] = "{" + ",".join(
            f'"{k}":"%s"' if isinstance(row[k], str) else f'"{k}":%r' for k in keys) + "}"
    return (fmt % tuple(row.values())).encode()


def _num(desc: str) -> dict:
    return {"type": "number", "description": desc}


GUARDIAN_SCHEMA = {
    "title": "mosquito.GuardianSeries", "type": "object",
    "properties": {
        "t": _num("simulation time [s]"), "tick": {"type": "integer"},
        "phase": {"type": "integer", "description": "0 swarming, 1 pursuit, 2 lost, 3 failsafe"},
        "phase_name": {"type": "string"}, "x": _num("[m]"), "y": _num("[m]"),
        "r": _num("distance to O [m]"), "v_radial": _num("v . r/|r| [m/s]"),
        "v_tangential": _num("(r x v)/|r| [m/s], + counter-clockwise"),
        "speed": _num("[m/s]"), "h": _num("angular momentum r x v [m^2/s], eq. (16)"),
        "d_intruder": _num("distance to the nearest intruder [m]"),
        "target": {"type": "integer"}, "d_target": _num("distance to the target [m] (pursuit)"),
        "h_des": _num("desired angular momentum in force [m^2/s], eq. (16)"),
        "rho_p": _num("[m]"), "rho_a": _num("[m]"),
    },
}
SWARM_SCHEMA = {
    "title": "mosquito.SwarmSeries", "type": "object",
    "properties": {
        "t": _num("simulation time [s]"), "tick": {"type": "integer"},
        "n_guardians": {"type": "integer"}, "n_pursuing": {"type": "integer"},
        "n_lost": {"type": "integer"}, "n_failsafe": {"type": "integer"},
        "v_radial_mean": _num("mean |v_r| over guardians [m/s], Fig. 8b"),
        "v_tangential_mean": _num("mean |v_t| over guardians [m/s], Fig. 8b"),
        "h_mean": _num("mean angular momentum [m^2/s]"),
        "intruder_r": _num("intruder's distance to O [m]"),
        "d_nearest": _num("nearest guardian to the intruder [m]"),
        "d_pursuer": _num("pursuer to its target [m], Fig. 9"),
        "h_des": _num("[m^2/s]"), "h_des_abs": _num("|h_des| [m^2/s], Fig. 8b"),
        "rho_p": _num("[m]"), "rho_a": _num("[m]"),
    },
}

# ---- events ------------------------------------------------------------------------------

_LEVELS = {
    "capture": fm.LogLevel.Info, "pursuit_start": fm.LogLevel.Info, "encounter": fm.LogLevel.Info,
    "closest_approach": fm.LogLevel.Info, "param": fm.LogLevel.Info,
    "escape": fm.LogLevel.Warning, "agent_lost": fm.LogLevel.Error, "lost": fm.LogLevel.Error,
    "agent_rejoined": fm.LogLevel.Warning, "run_start": fm.LogLevel.Info,
    "run_end": fm.LogLevel.Info,
    "failsafe": fm.LogLevel.Error, "failsafe_on": fm.LogLevel.Error,
    "failsafe_off": fm.LogLevel.Warning,
}


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
    return str(v)


def note_log(note: Note) -> fm.Log:
    """An event as a foxglove.Log line: `capture t=7.42 s: guardian=3 intruder=1000 ...`."""
    level = _LEVELS.get(note.kind)
    if level is None:
        level = fm.LogLevel.Warning if "fault" in note.kind else fm.LogLevel.Info
    when = f" t={note.t:.2f} s" if note.t is not None else ""
    if note.kind == "param":
        text = f"param {note.data['name']} = {note.data['value']} (seq {note.data['seq']})"
    else:
        details = " ".join(f"{k}={_fmt(v)}" for k, v in note.data.items())
        text = f"{note.kind}{when}: {details}" if details else f"{note.kind}{when}"
    return fm.Log(timestamp=timestamp(note.log_time), level=level, message=text, name=note.src,
                  file="", line=0)


# ---- channels ----------------------------------------------------------------------------


class FoxgloveChannels:
    """The channels of one sink (an MCAP file or a WebSocket server), on its own Context."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self.scene = fc.SceneUpdateChannel(TOPIC_SCENE, context=context)
        self.tf = fc.FrameTransformsChannel(TOPIC_TF, context=context)
        self.events = fc.LogChannel(TOPIC_EVENTS, context=context)
        self.swarm = foxglove.Channel(TOPIC_SWARM, schema=SWARM_SCHEMA, context=context)
        self._guardians: dict[int, foxglove.Channel] = {}
        self.counts = {"scene": 0, "events": 0, "series": 0}

    def guardian(self, gid: int) -> foxglove.Channel:
        ch = self._guardians.get(gid)
        if ch is None:
            ch = self._guardians[gid] = foxglove.Channel(guardian_topic(gid),
                                                         schema=GUARDIAN_SCHEMA,
                                                         context=self.context)
        return ch

    def publish_frame(self, renderer: SceneRenderer, frame: Frame, log_time: int | None = None,
                      only_subscribed: bool = False) -> None:
        """Scene, transforms and series of one frame (log time: the frame's, unless given).

        only_subscribed: build nothing for a channel no sink subscribed to (live view)."""
        lt = frame.log_time if log_time is None else log_time

        def wanted(ch) -> bool:
            return not only_subscribed or ch.has_sinks()

        if wanted(self.scene):
            self.scene.log(renderer.scene(frame), log_time=lt)
        if wanted(self.tf):
            self.tf.log(renderer.transforms(frame), log_time=lt)
        gids = [int(frame.ids[j]) for j in frame.guardians]
        chans = [self.guardian(g) for g in gids]  # created (advertised) in any case
        if any(wanted(c) for c in chans) or wanted(self.swarm):
            rows, swarm = series(frame, renderer.style)
            for gid, ch in zip(gids, chans, strict=True):
                if wanted(ch):
                    ch.log(to_json(rows[gid]), log_time=lt)
            if wanted(self.swarm):
                self.swarm.log(to_json(swarm), log_time=lt)
            self.counts["series"] += len(rows) + 1
        self.counts["scene"] += 1

    def publish_note(self, note: Note, log_time: int | None = None) -> None:
        self.events.log(note_log(note), log_time=note.log_time if log_time is None else log_time)
        self.counts["events"] += 1

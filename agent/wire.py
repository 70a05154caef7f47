"""The wire: every key expression and every message schema of mosquito-swarm.

This module is the only place that formats or parses a key string. Every process imports it.

Key layout, under one prefix per swarm (the swarm name isolates runs that share a network)::

    mosquito/<swarm>/pose/<cx>/<cy>      PoseCell  bodies in pose cell (cx, cy) for one tick/frame
    mosquito/<swarm>/clock               Clock     tick k is complete; lists the occupied cells
    mosquito/<swarm>/cmd/<id>            Command   guardian id's acceleration for tick k
    mosquito/<swarm>/status/<id>         Status    phase, target, counters of guardian id
    mosquito/<swarm>/param/<name>        Param     live parameter (h_des, ...)
    mosquito/<swarm>/event/<kind>        Event     ground truth and faults (capture, lost, ...)
    mosquito/<swarm>/gs/<topic>/<id>     GsTelemetry  ground-station telemetry (sticks, serial,
                                                      natnet, failsafe)
    mosquito/<swarm>/alive/<role>/<id>   liveliness tokens (no payload)

Payloads are msgpack maps with a schema version ``v``. `decode` validates types, shapes and
finiteness and raises `WireError` on anything else; callers drop the sample and count it in a
`DropCounter` (never crash). Arrays travel as little-endian float64 bytes, so a payload decodes
to the very same bits it was encoded from (the basis of `mosquito verify`).
"""

from __future__ import annotations

import math
import re
import struct
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

from agent.errors import WireError

#: schema version of every payload this code writes; a higher one is refused as "from the future"
SCHEMA_VERSION = 1
PREFIX = "mosquito"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")
_F8 = np.dtype("<f8")


def now_ns() -> int:
    """Sender stamp: wall-clock time [ns since the epoch]."""
    return time.time_ns()


# ---- keys ------------------------------------------------------------------------------------


def check_name(what: str, name: str) -> str:
    """Swarm names, parameter names, event kinds: letters, digits, '_' and '-' only."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise WireError(f"{what} {name!r} must be letters, digits, '_' or '-' (no '/', '*', ' ')")
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions of one swarm."""

    swarm: str

    def __post_init__(self) -> None:
        check_name("swarm name", self.swarm)

    @property
    def root(self) -> str:
        return f"{PREFIX}/{self.swarm}"

    def all(self) -> str:
        return f"{self.root}/**"

    def pose(self, cx: int, cy: int) -> str:
        return f"{self.root}/pose/{int(cx)}/{int(cy)}"

    def pose_all(self) -> str:
        return f"{self.root}/pose/*/*"

    def clock(self) -> str:
        return f"{self.root}/clock"

    def cmd(self, gid: int) -> str:
        return f"{self.root}/cmd/{int(gid)}"

    def cmd_all(self) -> str:
        return f"{self.root}/cmd/*"

    def status(self, gid: int) -> str:
        return f"{self.root}/status/{int(gid)}"

    def status_all(self) -> str:
        return f"{self.root}/status/*"

    def param(self, name: str) -> str:
        return f"{self.root}/param/{check_name('parameter name', name)}"

    def param_all(self) -> str:
        return f"{self.root}/param/*"

    def event(self, kind: str) -> str:
        return f"{self.root}/event/{check_name('event kind', kind)}"

    def event_all(self) -> str:
        return f"{self.root}/event/*"

    def gs(self, topic: str, vid: int) -> str:
        return f"{self.root}/gs/{check_name('telemetry topic', topic)}/{int(vid)}"

    def gs_all(self) -> str:
        return f"{self.root}/gs/**"

    def alive(self, role: str, ident: int | str = 0) -> str:
        return f"{self.root}/alive/{check_name('role', role)}/{ident}"

    def alive_role(self, role: str) -> str:
        return f"{self.root}/alive/{check_name('role', role)}/*"

    def alive_all(self) -> str:
        return f"{self.root}/alive/**"

    def parse(self, key: str) -> tuple[str, tuple[str, ...]]:
        """Split a key of this swarm into (topic, args): ('pose', ('3', '-1')), ('clock', ())."""
        prefix = self.root + "/"
        if not key.startswith(prefix):
            raise WireError(f"key {key!r} is not under {prefix}")
        parts = key[len(prefix) :].split("/")
        topic, args = parts[0], tuple(parts[1:])
        expected = {"pose": 2, "clock": 0, "cmd": 1, "status": 1, "param": 1, "event": 1,
                    "gs": 2, "alive": 2}
        if topic not in expected or len(args) != expected[topic]:
            raise WireError(f"key {key!r} does not fit the layout of agent/wire.py")
        return topic, args

    def pose_cell(self, key: str) -> Cell | None:
        """The cell (cx, cy) of a pose key of this swarm, or None if `key` is not one."""
        head = self.root + "/pose/"
        if not key.startswith(head):
            return None
        parts = key[len(head) :].split("/")
        if len(parts) != 2:
            return None
        try:
            return (int(parts[0]), int(parts[1]))
        except ValueError:
            return None


# ---- fetching pose cells (the pose source's queryable) ---------------------------------------
#
# Whoever publishes poses (the world, the ground station) also serves them on a queryable
# declared on `Keys.pose_all()`, for an agent that needs a cell it is not subscribed to (after a
# jump, and to find itself at start-up). Selector parameters:
#
#     tick=K        the tick or mocap frame (default: the newest one the source holds)
#     cells=1,2|3,-4  the cells wanted; each is answered on its own pose key, an empty cell with
#                   a PoseCell of no bodies
#     body=I        instead of cells: the one cell that holds body I
#
# An unknown tick, or a body not present, is answered with a reply error.


def fetch_parameters(tick: int | None = None, cells: Iterable[Cell] | None = None,
                     body: int | None = None) -> str:
    """The selector parameters of a pose fetch (see above)."""
    parts = []
    if tick is not None:
        parts.append(f"tick={int(tick)}")
    if cells is not None:
        parts.append("cells=" + "|".join(f"{int(cx)},{int(cy)}" for cx, cy in cells))
    if body is not None:
        parts.append(f"body={int(body)}")
    return ";".join(parts)


def parse_fetch_parameters(params: dict[str, list[str]]
                           ) -> tuple[int | None, list[Cell], int | None]:
    """(tick, cells, body) from a fetch's parameters (name -> values); raise WireError."""
    try:
        tick = int(params["tick"][0]) if params.get("tick") else None
        body = int(params["body"][0]) if params.get("body") else None
        cells = []
        for value in params.get("cells") or []:
            for text in value.split("|"):
                if text:
                    cx, cy = text.split(",")
                    cells.append((int(cx), int(cy)))
    except (ValueError, IndexError):
        raise WireError(
            f"pose fetch parameters {params!r} are not tick=K;cells=x,y|..;body=I") from None
    if body is None and not cells:
        raise WireError("pose fetch names neither cells=... nor body=...")
    return tick, cells, body


# ---- pose cells ------------------------------------------------------------------------------

Cell = tuple[int, int]


def cell_of(pos: np.ndarray, size: float) -> Cell:
    """The pose cell (cx, cy) that contains a position [m]."""
    return (math.floor(float(pos[0]) / size), math.floor(float(pos[1]) / size))


def cells_of(pos: np.ndarray, size: float) -> np.ndarray:
    """(..., 2) int cell indices of (..., 2) positions."""
    return np.floor(np.asarray(pos, dtype=float) / size).astype(np.int64)


def neighbourhood(cell: Cell) -> frozenset[Cell]:
    """The 3 x 3 block of cells around `cell`: it covers any disk of radius <= the cell width
    centred in `cell` (the range-limited subscription of an agent)."""
    cx, cy = cell
    return frozenset((cx + dx, cy + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1))


def cells_for_disk(center: np.ndarray, radius: float, size: float) -> frozenset[Cell]:
    """Every cell that intersects the disk of `radius` around `center`."""
    x, y = float(center[0]), float(center[1])
    out = set()
    for cx in range(math.floor((x - radius) / size), math.floor((x + radius) / size) + 1):
        for cy in range(math.floor((y - radius) / size), math.floor((y + radius) / size) + 1):
            nx = min(max(x, cx * size), (cx + 1) * size)
            ny = min(max(y, cy * size), (cy + 1) * size)
            if (nx - x) ** 2 + (ny - y) ** 2 <= radius * radius:
                out.add((cx, cy))
    return frozenset(out)


# ---- messages --------------------------------------------------------------------------------


def _arr(a: np.ndarray | bytes) -> bytes:
    if isinstance(a, bytes | bytearray):
        return bytes(a)
    return np.ascontiguousarray(a, dtype=_F8).tobytes()


@dataclass(frozen=True)
class PoseCell:
    """The bodies inside one pose cell at one world tick or mocap frame."""

    TOPIC: ClassVar[str] = "pose"
    src: str
    """who measured it: "world" (simulator) or "gs" (ground station, mocap)"""
    tick: int
    """world tick, or mocap frame number"""
    t: float
    """simulation time, or mocap timestamp [s]"""
    cell: tuple[int, int]
    ids: tuple[int, ...]
    """body ids: guardians 0..N-1, intruders from 1000"""
    kinds: tuple[int, ...]
    """perception.Kind of each body (true labels; agents hide them per (A2))"""
    pos: bytes
    """positions [m, world frame], float64 LE, shape (n, 2)"""
    vel: bytes
    """velocities [m/s, world frame], float64 LE, shape (n, 2)"""
    valid: tuple[bool, ...] = ()
    """mocap tracking-valid flag per body (empty: all valid)"""
    stamp: int = field(default_factory=now_ns)
    """sender wall clock [ns]"""

    @property
    def positions(self) -> np.ndarray:
        return np.frombuffer(self.pos, dtype=_F8).reshape(-1, 2)

    @property
    def velocities(self) -> np.ndarray:
        return np.frombuffer(self.vel, dtype=_F8).reshape(-1, 2)

    @classmethod
    def build(cls, src: str, tick: int, t: float, cell: Cell, ids, kinds, pos, vel,
              valid=(), stamp: int | None = None) -> PoseCell:
        return cls(src=src, tick=int(tick), t=float(t), cell=(int(cell[0]), int(cell[1])),
                   ids=tuple(int(i) for i in ids), kinds=tuple(int(k) for k in kinds),
                   pos=_arr(pos), vel=_arr(vel), valid=tuple(bool(v) for v in valid),
                   stamp=now_ns() if stamp is None else stamp)


@dataclass(frozen=True)
class Clock:
    """Tick k is complete: every occupied cell has been published for it."""

    TOPIC: ClassVar[str] = "clock"
    src: str
    tick: int
    t: float
    """simulation time [s]"""
    cells: tuple[tuple[int, int], ...]
    """the occupied cells of this tick"""
    live: tuple[int, ...] = ()
    """guardian ids the world still waits for (not lost)"""
    stamp: int = field(default_factory=now_ns)


@dataclass(frozen=True)
class Command:
    """A guardian's commanded acceleration for one tick, with its provenance."""

    TOPIC: ClassVar[str] = "cmd"
    id: int
    tick: int
    t: float
    acc: tuple[float, float]
    """commanded acceleration [m/s^2, world frame], eq. (13), before the vehicle's saturation"""
    phase: int
    """perception.Phase after this tick"""
    target: int | None
    """the body being pursued (lambda = 1), or None"""
    inputs: tuple[tuple[int, int, int], ...]
    """provenance: (cx, cy, tick) of every pose cell sample the command was computed from"""
    known_in: tuple[int, ...]
    """provenance: ids whose identity was known before this tick (A2 memory)"""
    target_in: int | None
    """provenance: the target before this tick"""
    param_seq: int
    """provenance: sequence number of the last live parameter applied (0: scenario values)"""
    h_des: float | None
    """provenance: h_des in force for this tick"""
    stamp: int = field(default_factory=now_ns)
    gains: dict[str, float] = field(default_factory=dict)
    """provenance: live gain overrides in force besides h_des (`agent.live`), e.g. {"k_avoid":
    2.0}; empty: the scenario's gains"""


@dataclass(frozen=True)
class Status:
    """A guardian's state and counters (every few ticks and on every phase change)."""

    TOPIC: ClassVar[str] = "status"
    id: int
    tick: int
    phase: int
    target: int | None
    cells: tuple[tuple[int, int], ...]
    """the pose cells it is subscribed to now"""
    counters: dict[str, int]
    """received, dropped_<reason>, out_of_range_samples, hidden_identities, resubscribes, ..."""
    stamp: int = field(default_factory=now_ns)


@dataclass(frozen=True)
class Param:
    """A live parameter change (Fig. 8b varies h_des in flight)."""

    TOPIC: ClassVar[str] = "param"
    name: str
    value: float | None
    seq: int
    """increasing per sender; agents apply a change once"""
    src: str = "operator"
    stamp: int = field(default_factory=now_ns)


@dataclass(frozen=True)
class Event:
    """A ground-truth or operational event: capture, escape, pursuit_start, agent_lost, ..."""

    TOPIC: ClassVar[str] = "event"
    kind: str
    tick: int
    t: float
    src: str
    data: dict[str, Any]
    """msgpack-safe details (ids, distances [m], ...)"""
    stamp: int = field(default_factory=now_ns)


@dataclass(frozen=True)
class GsTelemetry:
    """Ground-station telemetry for one vehicle: what it received and what it sent."""

    TOPIC: ClassVar[str] = "gs"
    topic: str
    """"sticks", "serial", "natnet", "failsafe", ..."""
    vid: int
    frame: int
    """mocap frame number this relates to"""
    data: dict[str, Any]
    stamp: int = field(default_factory=now_ns)


MESSAGES: dict[str, type] = {
    cls.TOPIC: cls for cls in (PoseCell, Clock, Command, Status, Param, Event, GsTelemetry)
}


_FIELD_NAMES: dict[type, tuple[str, ...]] = {
    cls: tuple(f.name for f in fields(cls)) for cls in MESSAGES.values()
}


def encode(msg: Any) -> bytes:
    """msgpack bytes of a message, with the schema version.

    Equivalent to msgpack of `dataclasses.asdict` (no message nests a dataclass), without its
    deep copy: this runs for every pose cell and command.
    """
    names = _FIELD_NAMES.get(type(msg))
    if names is None:
        data = {"v": SCHEMA_VERSION}
        data.update(asdict(msg))
    else:
        data = {"v": SCHEMA_VERSION}
        for name in names:
            data[name] = getattr(msg, name)
    return msgpack.packb(data, use_bin_type=True)


def decode(topic: str, payload: bytes | bytearray | memoryview) -> Any:
    """Decode and validate a payload of `topic` (see MESSAGES); raise WireError if bad."""
    cls = MESSAGES.get(topic)
    if cls is None:
        raise WireError(f"no schema for topic {topic!r}")
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise WireError(f"{topic}: not msgpack ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise WireError(f"{topic}: payload is not a map")
    version = data.pop("v", None)
    if not isinstance(version, int) or isinstance(version, bool):
        raise WireError(f"{topic}: missing schema version")
    if version > SCHEMA_VERSION:
        raise WireError(
            f"{topic}: schema version {version} is from the future (this code reads "
            f"<= {SCHEMA_VERSION}); upgrade mosquito-swarm"
        )
    if version < 1:
        raise WireError(f"{topic}: schema version {version} is not valid")
    return _VALIDATORS[topic](cls, data)


# ---- validation ------------------------------------------------------------------------------


_SCHEMA_FIELDS: dict[type, tuple[frozenset[str], tuple[str, ...]]] = {}


def _fields(cls: type, data: dict) -> dict:
    known = _SCHEMA_FIELDS.get(cls)
    if known is None:
        names = frozenset(f.name for f in fields(cls))
        required = tuple(
            f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING
        )
        known = _SCHEMA_FIELDS[cls] = (names, required)
    names, required = known
    if not data.keys() <= names:
        extra = set(data) - names
        raise WireError(f"{cls.TOPIC}: unknown field(s) {sorted(map(str, extra))}")
    missing = [n for n in required if n not in data]
    if missing:
        raise WireError(f"{cls.TOPIC}: missing field(s) {missing}")
    return data


def _int(topic: str, name: str, x: Any) -> int:
    if type(x) is int:  # fast path (a bool is not exactly int)
        return x
    if isinstance(x, bool) or not isinstance(x, int):
        raise WireError(f"{topic}.{name} must be an integer, got {type(x).__name__}")
    return x


def _opt_int(topic: str, name: str, x: Any) -> int | None:
    return None if x is None else _int(topic, name, x)


def _float(topic: str, name: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise WireError(f"{topic}.{name} must be a number, got {type(x).__name__}")
    x = float(x)
    if not math.isfinite(x):
        raise WireError(f"{topic}.{name} = {x} is not finite")
    return x


def _opt_float(topic: str, name: str, x: Any) -> float | None:
    return None if x is None else _float(topic, name, x)


def _str(topic: str, name: str, x: Any) -> str:
    if not isinstance(x, str):
        raise WireError(f"{topic}.{name} must be a string")
    return x


def _ints(topic: str, name: str, x: Any, length: int | None = None) -> tuple[int, ...]:
    if not isinstance(x, list | tuple):
        raise WireError(f"{topic}.{name} must be a list")
    if length is not None and len(x) != length:
        raise WireError(f"{topic}.{name} must have {length} entries, got {len(x)}")
    if all(type(v) is int for v in x):  # fast path
        return tuple(x)
    return tuple(_int(topic, name, v) for v in x)


def _cells(topic: str, name: str, x: Any) -> tuple[tuple[int, ...], ...]:
    if not isinstance(x, list | tuple):
        raise WireError(f"{topic}.{name} must be a list of cells")
    return tuple(_ints(topic, name, c, 2) for c in x)


def _array(topic: str, name: str, x: Any, n: int) -> bytes:
    if not isinstance(x, bytes):
        raise WireError(f"{topic}.{name} must be float64 bytes")
    if len(x) != 16 * n:
        raise WireError(f"{topic}.{name} has {len(x)} bytes, expected {16 * n} for {n} bodies")
    if not all(map(math.isfinite, struct.unpack(f"<{2 * n}d", x))):
        raise WireError(f"{topic}.{name} has a non-finite value")
    return x


def _map(topic: str, name: str, x: Any) -> dict:
    if not isinstance(x, dict) or not all(isinstance(k, str) for k in x):
        raise WireError(f"{topic}.{name} must be a map with string keys")
    return x


def _stamp(cls: type, d: dict) -> int:
    return _int(cls.TOPIC, "stamp", d.get("stamp", 0))


def _v_pose(cls: type, d: dict) -> PoseCell:
    d, t = _fields(cls, d), cls.TOPIC
    ids = _ints(t, "ids", d["ids"])
    n = len(ids)
    kinds = _ints(t, "kinds", d["kinds"], n)
    valid = d.get("valid", [])
    if not isinstance(valid, list | tuple) or (valid and len(valid) != n):
        raise WireError(f"{t}.valid must be empty or one flag per body")
    if not all(isinstance(v, bool) for v in valid):
        raise WireError(f"{t}.valid must hold booleans")
    return _make(PoseCell, {
        "src": _str(t, "src", d["src"]), "tick": _int(t, "tick", d["tick"]),
        "t": _float(t, "t", d["t"]), "cell": _ints(t, "cell", d["cell"], 2), "ids": ids,
        "kinds": kinds, "pos": _array(t, "pos", d["pos"], n), "vel": _array(t, "vel", d["vel"], n),
        "valid": tuple(valid), "stamp": _stamp(cls, d)})


def _v_clock(cls: type, d: dict) -> Clock:
    d, t = _fields(cls, d), cls.TOPIC
    return Clock(src=_str(t, "src", d["src"]), tick=_int(t, "tick", d["tick"]),
                 t=_float(t, "t", d["t"]), cells=_cells(t, "cells", d["cells"]),
                 live=_ints(t, "live", d.get("live", [])), stamp=_stamp(cls, d))


def _make(cls: type, fields_: dict) -> Any:
    """A frozen message without its field-by-field __init__ (validated fields only): the hot
    path of decoding pose cells and commands."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields_)
    return obj


def _triples(topic: str, name: str, x: Any) -> tuple[tuple[int, int, int], ...]:
    if type(x) is list and all(type(c) is list and len(c) == 3 and type(c[0]) is int
                               and type(c[1]) is int and type(c[2]) is int for c in x):
        return tuple(map(tuple, x))  # fast path
    if not isinstance(x, list | tuple):
        raise WireError(f"{topic}.{name} must be a list of [cx, cy, tick]")
    return tuple(_ints(topic, name, c, 3) for c in x)


def _v_cmd(cls: type, d: dict) -> Command:
    d, t = _fields(cls, d), cls.TOPIC
    acc = d["acc"]
    if not isinstance(acc, list | tuple) or len(acc) != 2:
        raise WireError(f"{t}.acc must be [ax, ay]")
    gains = d.get("gains", {})
    return _make(Command, {
        "id": _int(t, "id", d["id"]), "tick": _int(t, "tick", d["tick"]),
        "t": _float(t, "t", d["t"]),
        "acc": (_float(t, "acc", acc[0]), _float(t, "acc", acc[1])),
        "phase": _int(t, "phase", d["phase"]), "target": _opt_int(t, "target", d["target"]),
        "inputs": _triples(t, "inputs", d["inputs"]),
        "known_in": _ints(t, "known_in", d["known_in"]),
        "target_in": _opt_int(t, "target_in", d["target_in"]),
        "param_seq": _int(t, "param_seq", d["param_seq"]),
        "h_des": _opt_float(t, "h_des", d["h_des"]), "stamp": _stamp(cls, d),
        "gains": {k: _float(t, "gains", v) for k, v in _map(t, "gains", gains).items()}
        if gains else {},
    })


def _v_status(cls: type, d: dict) -> Status:
    d, t = _fields(cls, d), cls.TOPIC
    counters = _map(t, "counters", d["counters"])
    return Status(id=_int(t, "id", d["id"]), tick=_int(t, "tick", d["tick"]),
                  phase=_int(t, "phase", d["phase"]), target=_opt_int(t, "target", d["target"]),
                  cells=_cells(t, "cells", d["cells"]),
                  counters={k: _int(t, "counters", v) for k, v in counters.items()},
                  stamp=_stamp(cls, d))


def _v_param(cls: type, d: dict) -> Param:
    d, t = _fields(cls, d), cls.TOPIC
    return Param(name=check_name("parameter name", _str(t, "name", d["name"])),
                 value=_opt_float(t, "value", d["value"]), seq=_int(t, "seq", d["seq"]),
                 src=_str(t, "src", d.get("src", "operator")), stamp=_stamp(cls, d))


def _v_event(cls: type, d: dict) -> Event:
    d, t = _fields(cls, d), cls.TOPIC
    return Event(kind=_str(t, "kind", d["kind"]), tick=_int(t, "tick", d["tick"]),
                 t=_float(t, "t", d["t"]), src=_str(t, "src", d["src"]),
                 data=_map(t, "data", d["data"]), stamp=_stamp(cls, d))


def _v_gs(cls: type, d: dict) -> GsTelemetry:
    d, t = _fields(cls, d), cls.TOPIC
    return GsTelemetry(topic=_str(t, "topic", d["topic"]), vid=_int(t, "vid", d["vid"]),
                       frame=_int(t, "frame", d["frame"]), data=_map(t, "data", d["data"]),
                       stamp=_stamp(cls, d))


_VALIDATORS = {"pose": _v_pose, "clock": _v_clock, "cmd": _v_cmd, "status": _v_status,
               "param": _v_param, "event": _v_event, "gs": _v_gs}


class DropCounter:
    """Counts samples dropped by reason; `decode_or_count` is the one way processes decode."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.last_error: str | None = None

    def decode_or_count(self, topic: str, payload: bytes) -> Any | None:
        try:
            return decode(topic, payload)
        except WireError as exc:
            reason = "future_schema" if "future" in str(exc) else "malformed"
            self.counts[f"dropped_{reason}"] += 1
            self.counts[f"dropped_{topic}"] += 1
            self.last_error = str(exc)
            return None

    def count(self, reason: str, topic: str, message: str) -> None:
        """Count a sample that decoded but is unusable (e.g. a pose key and cell that differ)."""
        self.counts[f"dropped_{reason}"] += 1
        self.counts[f"dropped_{topic}"] += 1
        self.last_error = message

    #: reasons a sample is dropped; `total` sums these (the dropped_<topic> keys count the same
    #: samples again, by topic)
    REASONS = ("dropped_malformed", "dropped_future_schema", "dropped_wrong_cell")

    @property
    def total(self) -> int:
        return sum(v for k, v in self.counts.items() if k in self.REASONS)


def describe_schemas() -> dict[str, dict[str, str]]:
    """Field name -> type text per topic: the MCAP schema text the recorder writes."""
    out = {}
    for topic, cls in MESSAGES.items():
        out[topic] = {"v": "int schema version"}
        out[topic].update({f.name: str(f.type) for f in fields(cls)})
    return out

"""The message schemas of mosquito-swarm: one frozen dataclass per wire topic.

Each field declares its own check (`wired(...)`), so a schema is written once: the dataclass is
at the same time the record, its encoder and its validating decoder, as the mcap library's
records own their read and write. Payloads are msgpack maps with a schema version ``v``;
`decode` validates types, shapes and finiteness and raises `WireError` (`FutureSchemaError` for a
newer schema) on anything else; callers drop the sample and count it in a `DropCounter`. Arrays
travel as little-endian float64 bytes, so a payload decodes to the very bits it was encoded from
(the basis of `mosquito verify`). Key strings are `agent.keys`; the cell grid is `agent.cells`.
"""

from __future__ import annotations

import math
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

from agent.cells import Cell
from agent.errors import FutureSchemaError, WireError
from agent.keys import check_name

#: schema version of every payload this code writes; a higher one is refused as "from the future"
SCHEMA_VERSION = 1
#: body id of the (first) intruder; guardians are 0..N-1
INTRUDER_ID = 1000
_F8 = np.dtype("<f8")


def now_ns() -> int:
    """Sender stamp: wall-clock time [ns since the epoch]."""
    return time.time_ns()


# ---- field checks: (topic, name, value) -> the validated value -------------------------------

Check = Callable[[str, str, Any], Any]


def _int(topic: str, name: str, x: Any) -> int:
    if type(x) is int:  # fast path (a bool is not exactly int)
        return x
    if isinstance(x, bool) or not isinstance(x, int):
        raise WireError(f"{topic}.{name} must be an integer, got {type(x).__name__}")
    return x


def _float(topic: str, name: str, x: Any) -> float:
    if type(x) is float and math.isfinite(x):  # fast path
        return x
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise WireError(f"{topic}.{name} must be a number, got {type(x).__name__}")
    x = float(x)
    if not math.isfinite(x):
        raise WireError(f"{topic}.{name} = {x} is not finite")
    return x


def _str(topic: str, name: str, x: Any) -> str:
    if not isinstance(x, str):
        raise WireError(f"{topic}.{name} must be a string")
    return x


def _optional(check: Check) -> Check:
    return lambda topic, name, x: None if x is None else check(topic, name, x)


def _ints(length: int | None = None) -> Check:
    def check(topic: str, name: str, x: Any) -> tuple[int, ...]:
        if not isinstance(x, list | tuple):
            raise WireError(f"{topic}.{name} must be a list")
        if length is not None and len(x) != length:
            raise WireError(f"{topic}.{name} must have {length} entries, got {len(x)}")
        if all(type(v) is int for v in x):  # fast path
            return tuple(x)
        return tuple(_int(topic, name, v) for v in x)
    return check


_pair = _ints(2)
_any_ints = _ints()


def _cells(topic: str, name: str, x: Any) -> tuple[Cell, ...]:
    if type(x) is list and all(type(c) is list and len(c) == 2 and type(c[0]) is int
                               and type(c[1]) is int for c in x):
        return tuple(map(tuple, x))  # fast path
    if not isinstance(x, list | tuple):
        raise WireError(f"{topic}.{name} must be a list of cells")
    return tuple(_pair(topic, name, c) for c in x)


def _triples(topic: str, name: str, x: Any) -> tuple[tuple[int, int, int], ...]:
    if type(x) is list and all(type(c) is list and len(c) == 3 and type(c[0]) is int
                               and type(c[1]) is int and type(c[2]) is int for c in x):
        return tuple(map(tuple, x))  # fast path
    if not isinstance(x, list | tuple):
        raise WireError(f"{topic}.{name} must be a list of [cx, cy, tick]")
    triple = _ints(3)
    return tuple(triple(topic, name, c) for c in x)


def _vec2(topic: str, name: str, x: Any) -> tuple[float, float]:
    if not isinstance(x, list | tuple) or len(x) != 2:
        raise WireError(f"{topic}.{name} must be [x, y]")
    return (_float(topic, name, x[0]), _float(topic, name, x[1]))


def _map(topic: str, name: str, x: Any) -> dict:
    if not isinstance(x, dict) or not all(isinstance(k, str) for k in x):
        raise WireError(f"{topic}.{name} must be a map with string keys")
    return x


def _map_of(check: Check) -> Check:
    def checked(topic: str, name: str, x: Any) -> dict:
        return {k: check(topic, name, v) for k, v in _map(topic, name, x).items()}
    return checked


def _flags(topic: str, name: str, x: Any) -> tuple[bool, ...]:
    if type(x) is list and not x:  # fast path: no flags (all valid)
        return ()
    if not isinstance(x, list | tuple) or not all(isinstance(v, bool) for v in x):
        raise WireError(f"{topic}.{name} must hold booleans")
    return tuple(x)


#: float64 values read in place from the payload (no copy) where the machine is little-endian
_NATIVE_LE = sys.byteorder == "little"


def _f8_bytes(topic: str, name: str, x: Any) -> bytes:
    if not isinstance(x, bytes):
        raise WireError(f"{topic}.{name} must be float64 bytes")
    if len(x) % 16:
        raise WireError(f"{topic}.{name} has a non-finite value or a partial (x, y) pair")
    values = memoryview(x).cast("d") if _NATIVE_LE else struct.unpack(f"<{len(x) // 8}d", x)
    if not all(map(math.isfinite, values)):
        raise WireError(f"{topic}.{name} has a non-finite value or a partial (x, y) pair")
    return x


def _name(what: str) -> Check:
    return lambda topic, name, x: check_name(what, _str(topic, name, x))


def wired(check: Check, **kw: Any) -> Any:
    """A message field and the check its decoded value must pass (`default=`, `default_factory=`
    as for `dataclasses.field`)."""
    return field(metadata={"check": check}, **kw)


# ---- the schemas -----------------------------------------------------------------------------


class Message:
    """Base of every schema: `TOPIC`, and decoding from a validated msgpack map."""

    TOPIC: ClassVar[str]
    _CHECKS: ClassVar[tuple[tuple[str, Check, bool], ...]]
    _NAMES: ClassVar[frozenset[str]]
    _REQUIRED: ClassVar[frozenset[str]]
    _DEFAULTS: ClassVar[dict[str, Any]]

    @classmethod
    def from_map(cls, d: dict) -> Message:
        """The message of a decoded map (without ``v``); raise WireError."""
        topic = cls.TOPIC
        keys = d.keys()
        if not keys <= cls._NAMES:
            extra = set(d) - cls._NAMES
            raise WireError(f"{topic}: unknown field(s) {sorted(map(str, extra))}")
        if not cls._REQUIRED <= keys:
            missing = [n for n, _c, required in cls._CHECKS if required and n not in d]
            raise WireError(f"{topic}: missing field(s) {missing}")
        obj = cls.__new__(cls)  # frozen: fields go in without the field-by-field __init__
        values = obj.__dict__
        values.update(cls._DEFAULTS)
        for n, check, _required in cls._CHECKS:  # every field's own check, in order
            if n in d:
                values[n] = check(topic, n, d[n])
        obj._validate()
        return obj

    def _validate(self) -> None:
        """Checks across fields, after each field passed its own."""


def schema(cls: type) -> type:
    """Make `cls` a frozen dataclass message and collect its field checks."""
    cls = dataclass(frozen=True)(cls)
    cls._CHECKS = tuple((f.name, f.metadata["check"],
                         f.default is MISSING and f.default_factory is MISSING)
                        for f in fields(cls))
    cls._NAMES = frozenset(f.name for f in fields(cls))
    cls._REQUIRED = frozenset(n for n, _c, required in cls._CHECKS if required)
    # defaults of optional fields a payload may leave out (the sender's stamp is then 0)
    cls._DEFAULTS = {f.name: (0 if f.name == "stamp" else
                              f.default if f.default is not MISSING else f.default_factory())
                     for f in fields(cls)
                     if f.default is not MISSING or f.default_factory is not MISSING}
    return cls


def _f8(a: np.ndarray | bytes) -> bytes:
    if isinstance(a, bytes | bytearray):
        return bytes(a)
    return np.ascontiguousarray(a, dtype=_F8).tobytes()


@schema
class PoseCell(Message):
    """The bodies inside one pose cell at one world tick or mocap frame."""

    TOPIC: ClassVar[str] = "pose"
    src: str = wired(_str)
    """who measured it: "world" (simulator) or "gs" (ground station, mocap)"""
    tick: int = wired(_int)
    """world tick, or mocap frame number"""
    t: float = wired(_float)
    """simulation time, or mocap timestamp [s]"""
    cell: tuple[int, int] = wired(_pair)
    ids: tuple[int, ...] = wired(_any_ints)
    """body ids: guardians 0..N-1, intruders from `INTRUDER_ID`"""
    kinds: tuple[int, ...] = wired(_any_ints)
    """perception.Kind of each body (true labels; agents hide them per (A2))"""
    pos: bytes = wired(_f8_bytes)
    """positions [m, world frame], float64 LE, shape (n, 2)"""
    vel: bytes = wired(_f8_bytes)
    """velocities [m/s, world frame], float64 LE, shape (n, 2)"""
    valid: tuple[bool, ...] = wired(_flags, default=())
    """mocap tracking-valid flag per body (empty: all valid)"""
    stamp: int = wired(_int, default_factory=now_ns)
    """sender wall clock [ns]"""

    def _validate(self) -> None:
        n = len(self.ids)
        if len(self.kinds) != n:
            raise WireError(f"pose.kinds must have {n} entries, got {len(self.kinds)}")
        for name in ("pos", "vel"):
            size = len(getattr(self, name))
            if size != 16 * n:
                raise WireError(f"pose.{name} has {size} bytes, expected {16 * n} for {n} bodies")
        if self.valid and len(self.valid) != n:
            raise WireError("pose.valid must be empty or one flag per body")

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
                   pos=_f8(pos), vel=_f8(vel), valid=tuple(bool(v) for v in valid),
                   stamp=now_ns() if stamp is None else stamp)


@schema
class Clock(Message):
    """Tick k is complete: every occupied cell has been published for it."""

    TOPIC: ClassVar[str] = "clock"
    src: str = wired(_str)
    tick: int = wired(_int)
    t: float = wired(_float)
    """simulation time [s]"""
    cells: tuple[tuple[int, int], ...] = wired(_cells)
    """the occupied cells of this tick"""
    live: tuple[int, ...] = wired(_any_ints, default=())
    """guardian ids the world still waits for (not lost)"""
    stamp: int = wired(_int, default_factory=now_ns)


@schema
class Command(Message):
    """A guardian's commanded acceleration for one tick, with its provenance."""

    TOPIC: ClassVar[str] = "cmd"
    id: int = wired(_int)
    tick: int = wired(_int)
    t: float = wired(_float)
    acc: tuple[float, float] = wired(_vec2)
    """commanded acceleration [m/s^2, world frame], eq. (13), before the vehicle's saturation"""
    phase: int = wired(_int)
    """perception.Phase after this tick"""
    target: int | None = wired(_optional(_int))
    """the body being pursued (lambda = 1), or None"""
    inputs: tuple[tuple[int, int, int], ...] = wired(_triples)
    """provenance: (cx, cy, tick) of every pose cell sample the command was computed from"""
    known_in: tuple[int, ...] = wired(_any_ints)
    """provenance: ids whose identity was known before this tick (A2 memory)"""
    target_in: int | None = wired(_optional(_int))
    """provenance: the target before this tick"""
    param_seq: int = wired(_int)
    """provenance: sequence number of the last live parameter applied (0: scenario values)"""
    h_des: float | None = wired(_optional(_float))
    """provenance: h_des in force for this tick"""
    stamp: int = wired(_int, default_factory=now_ns)
    gains: dict[str, float] = wired(_map_of(_float), default_factory=dict)
    """provenance: live gain overrides in force besides h_des (`agent.live`), e.g. {"k_avoid":
    2.0}; empty: the scenario's gains"""


@schema
class Status(Message):
    """A guardian's state and counters (every few ticks, on every phase change and on every
    switch of target)."""

    TOPIC: ClassVar[str] = "status"
    id: int = wired(_int)
    tick: int = wired(_int)
    phase: int = wired(_int)
    target: int | None = wired(_optional(_int))
    cells: tuple[tuple[int, int], ...] = wired(_cells)
    """the pose cells it is subscribed to now"""
    counters: dict[str, int] = wired(_map_of(_int))
    """received, dropped_<reason>, out_of_range_samples, hidden_identities, resubscribes, ..."""
    stamp: int = wired(_int, default_factory=now_ns)


@schema
class Param(Message):
    """A live parameter change (Fig. 8b varies h_des in flight)."""

    TOPIC: ClassVar[str] = "param"
    name: str = wired(_name("parameter name"))
    value: float | None = wired(_optional(_float))
    seq: int = wired(_int)
    """increasing per sender; agents apply a change once"""
    src: str = wired(_str, default="operator")
    stamp: int = wired(_int, default_factory=now_ns)


@schema
class Event(Message):
    """A ground-truth or operational event: capture, escape, pursuit_start, agent_lost, ..."""

    TOPIC: ClassVar[str] = "event"
    kind: str = wired(_str)
    tick: int = wired(_int)
    t: float = wired(_float)
    src: str = wired(_str)
    data: dict[str, Any] = wired(_map)
    """msgpack-safe details (ids, distances [m], ...)"""
    stamp: int = wired(_int, default_factory=now_ns)


@schema
class GsTelemetry(Message):
    """Ground-station telemetry for one vehicle: what it received and what it sent."""

    TOPIC: ClassVar[str] = "gs"
    topic: str = wired(_str)
    """"sticks", "serial", "natnet", "failsafe", ..."""
    vid: int = wired(_int)
    frame: int = wired(_int)
    """mocap frame number this relates to"""
    data: dict[str, Any] = wired(_map)
    stamp: int = wired(_int, default_factory=now_ns)


MESSAGES: dict[str, type[Message]] = {
    cls.TOPIC: cls for cls in (PoseCell, Clock, Command, Status, Param, Event, GsTelemetry)
}
_FIELD_NAMES: dict[type, tuple[str, ...]] = {
    cls: tuple(f.name for f in fields(cls)) for cls in MESSAGES.values()
}


def encode(msg: Message) -> bytes:
    """msgpack bytes of a message: ``v`` first, then its fields in declaration order."""
    data: dict[str, Any] = {"v": SCHEMA_VERSION}
    for name in _FIELD_NAMES[type(msg)]:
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
        raise FutureSchemaError(
            f"{topic}: schema version {version} is from the future (this code reads "
            f"<= {SCHEMA_VERSION}); upgrade mosquito-swarm"
        )
    if version < 1:
        raise WireError(f"{topic}: schema version {version} is not valid")
    return cls.from_map(data)


class DropCounter:
    """Counts samples dropped by reason; `decode_or_count` is the one way processes decode."""

    #: reasons a sample is dropped; `total` sums these (the dropped_<topic> keys count the same
    #: samples again, by topic)
    REASONS = ("dropped_malformed", "dropped_future_schema", "dropped_wrong_cell",
               "dropped_wrong_id")

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.last_error: str | None = None

    def decode_or_count(self, topic: str, payload: bytes) -> Any | None:
        try:
            return decode(topic, payload)
        except WireError as exc:
            reason = "future_schema" if isinstance(exc, FutureSchemaError) else "malformed"
            self.count(reason, topic, str(exc))
            return None

    def count(self, reason: str, topic: str, message: str) -> None:
        """Count a dropped sample under `reason` (one of REASONS without `dropped_`)."""
        if f"dropped_{reason}" not in self.REASONS:
            raise ValueError(f"drop reason {reason!r} is not one of {self.REASONS}")
        self.counts[f"dropped_{reason}"] += 1
        self.counts[f"dropped_{topic}"] += 1
        self.last_error = message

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

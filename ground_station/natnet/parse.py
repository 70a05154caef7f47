"""NatNet packets (OptiTrack Motive streaming), parsed with bounds checks. Pure stdlib.

Every packet starts with a 4-byte header, u16 message id and u16 payload size (little-endian).
This module reads the messages a client needs: NAT_SERVERINFO (1; the server's NatNet version
and high-resolution clock), NAT_FRAMEOFDATA (7) for NatNet 3.x and 4.x, and recognises the
others by id. The frame-of-data layout, section by section (4.1+ adds a u32 byte count after
every section count, and the asset section)::

    i32 frame number
    marker sets      i32 n [u32 bytes]; n x (name\\0, i32 m, m x 3 f32)
    legacy markers   i32 n [u32 bytes]; n x 3 f32
    rigid bodies     i32 n [u32 bytes]; n x (i32 id, 3 f32 pos, 4 f32 quat qx qy qz qw,
                                             f32 mean marker error [m], i16 params)
                                             params bit 0 = tracking valid
    skeletons        i32 n [u32 bytes]; n x (i32 id, i32 m, m rigid bodies)
    assets (4.1+)    i32 n, u32 bytes;  n x (i32 id, i32 r, r x 38-byte bodies,
                                             i32 m, m x 26-byte markers)
    labeled markers  i32 n [u32 bytes]; n x (i32 id, 3 f32, f32 size, i16 params, f32 residual)
    force plates     i32 n [u32 bytes]; n x (i32 id, i32 c, c x (i32 f, f x f32))
    devices          i32 n [u32 bytes]; same layout as force plates
    suffix           u32 timecode, u32 timecode sub, f64 timestamp [s],
                     u64 camera mid-exposure, u64 data received, u64 transmit [host ticks],
                     (4.x) u32 precision timestamp s, u32 fraction, i16 params, [i32 eod]

Latency: (transmit - data received) / clock frequency is Motive's software latency, and
(transmit - mid-exposure) / clock frequency the system latency (0 when the cameras cannot
measure it); the clock frequency comes from the server info.

The version is not in a frame: it comes from the server info. A client that never got one can
read it from a frame's layout (`detect_version`): 4.1+ frames carry byte counts, 4.0 frames the
precision timestamp, 3.x neither (3.0 and 3.1 frames are laid out alike).

A short, corrupt, oversized or unknown packet raises a `NatNetError` subclass whose `reason`
names a counter; nothing here raises IndexError or struct.error on bad input.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from agent.errors import HardwareError

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100
KNOWN_IDS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 100})

HEADER = struct.Struct("<HH")
MAX_PAYLOAD = 65503
"""MAX_PACKETSIZE of the NatNet SDK [bytes]"""
NAME_LEN = 256
RIGID_BODY_LEN = 38  # i32 + 3 f32 + 4 f32 + f32 + i16
LABELED_MARKER_LEN = 26
ASSET_MARKER_LEN = 26

Version = tuple[int, int]


class NatNetError(HardwareError):
    """A packet that cannot be used; `reason` names the drop counter."""

    reason = "bad"


class TruncatedPacket(NatNetError):
    reason = "truncated"


class CorruptPacket(NatNetError):
    reason = "corrupt"


class OversizedPacket(NatNetError):
    reason = "oversized"


class UnknownMessage(NatNetError):
    reason = "unknown_id"


class UnsupportedVersion(NatNetError):
    reason = "unsupported_version"


def check_version(version: Version) -> Version:
    major, minor = int(version[0]), int(version[1])
    if major not in (3, 4):
        raise UnsupportedVersion(
            f"NatNet {major}.{minor} is not supported: this client reads NatNet 3.x and 4.x "
            "(Motive 2.x and later); update Motive or set its streaming bitstream to 3.1 or 4.1"
        )
    return major, minor


def has_sizes(version: Version) -> bool:
    """NatNet 4.1+ writes a byte count after every section count."""
    return version >= (4, 1)


@dataclass(frozen=True)
class RigidBody:
    id: int
    pos: tuple[float, float, float]
    """position [m, Motive frame]"""
    quat: tuple[float, float, float, float]
    """orientation qx, qy, qz, qw [Motive frame]"""
    mean_error: float
    """mean marker error [m]"""
    params: int

    @property
    def valid(self) -> bool:
        """Tracking valid flag (params bit 0)."""
        return bool(self.params & 0x01)


@dataclass(frozen=True)
class FrameOfData:
    frame: int
    rigid_bodies: tuple[RigidBody, ...]
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: float = 0.0
    """Motive's frame time [s since streaming started]"""
    stamp_mid_exposure: int = 0
    """camera mid-exposure [host clock ticks]; 0 when not measured"""
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_s: int = 0
    precision_frac: int = 0
    params: int = 0
    marker_sets: int = 0
    skeletons: int = 0
    assets: int = 0
    labeled_markers: int = 0
    force_plates: int = 0
    devices: int = 0
    size_mismatches: int = 0
    """4.1+ sections whose byte count disagreed with their walked length (sized skip used)"""

    @property
    def is_recording(self) -> bool:
        return bool(self.params & 0x01)

    @property
    def models_changed(self) -> bool:
        return bool(self.params & 0x02)

    def software_latency_s(self, clock_hz: int) -> float | None:
        if clock_hz <= 0 or self.stamp_transmit < self.stamp_data_received:
            return None
        return (self.stamp_transmit - self.stamp_data_received) / clock_hz

    def system_latency_s(self, clock_hz: int) -> float | None:
        if clock_hz <= 0 or not self.stamp_mid_exposure:
            return None
        if self.stamp_transmit < self.stamp_mid_exposure:
            return None
        return (self.stamp_transmit - self.stamp_mid_exposure) / clock_hz


@dataclass(frozen=True)
class ServerInfo:
    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_hz: int = 0
    """high-resolution clock frequency of the host [ticks/s] (0 if the server did not say)"""
    data_port: int = 0
    multicast: bool = False
    multicast_group: str = ""

    @property
    def version(self) -> Version:
        return self.natnet_version[0], self.natnet_version[1]


@dataclass(frozen=True)
class OtherMessage:
    """A valid packet this client does not interpret (model definitions, responses, requests)."""

    id: int
    payload: bytes


class _Reader:
    """Bounds-checked little-endian reads over `data[start:end]`."""

    __slots__ = ("data", "pos", "end")

    def __init__(self, data: bytes | memoryview, start: int, end: int) -> None:
        self.data, self.pos, self.end = data, start, end

    def need(self, n: int, what: str) -> None:
        if n < 0 or self.pos + n > self.end:
            raise TruncatedPacket(
                f"packet ends inside {what}: needs {n} bytes at offset {self.pos}, "
                f"payload ends at {self.end}"
            )

    def unpack(self, st: struct.Struct, what: str) -> tuple:
        self.need(st.size, what)
        out = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return out

    def skip(self, n: int, what: str) -> None:
        self.need(n, what)
        self.pos += n

    def count(self, what: str, min_item: int) -> int:
        (n,) = self.unpack(_I32, f"{what} count")
        if n < 0:
            raise CorruptPacket(f"{what} count {n} is negative")
        if n * min_item > self.end - self.pos:
            raise TruncatedPacket(
                f"{what} count {n} needs at least {n * min_item} bytes, "
                f"only {self.end - self.pos} left"
            )
        return n

    def cstring(self, what: str) -> str:
        stop = min(self.end, self.pos + NAME_LEN)
        data = bytes(self.data[self.pos : stop])
        k = data.find(b"\0")
        if k < 0:
            raise TruncatedPacket(f"{what} has no terminating NUL within {NAME_LEN} bytes")
        self.pos += k + 1
        return data[:k].decode("utf-8", errors="replace")


_I16 = struct.Struct("<h")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_F32 = struct.Struct("<f")
_RB = struct.Struct("<i3f4ffh")
_SUFFIX3 = struct.Struct("<IIdQQQ")
_PREC = struct.Struct("<II")


def split_header(packet: bytes | memoryview) -> tuple[int, int]:
    """(message id, payload size) after checking the packet's length against the header."""
    if len(packet) < HEADER.size:
        raise TruncatedPacket(f"packet of {len(packet)} bytes is shorter than the 4-byte header")
    if len(packet) > HEADER.size + MAX_PAYLOAD:
        raise OversizedPacket(f"packet of {len(packet)} bytes exceeds NatNet's maximum")
    msg_id, size = HEADER.unpack_from(packet, 0)
    if msg_id not in KNOWN_IDS:
        raise UnknownMessage(f"unknown NatNet message id {msg_id}")
    if size > len(packet) - HEADER.size:
        raise TruncatedPacket(
            f"message {msg_id} declares {size} payload bytes, only {len(packet) - HEADER.size} "
            "arrived"
        )
    if size < len(packet) - HEADER.size:
        raise OversizedPacket(
            f"message {msg_id} carries {len(packet) - HEADER.size - size} bytes beyond its "
            f"declared {size}-byte payload"
        )
    return msg_id, size


def parse(packet: bytes | memoryview, version: Version):
    """FrameOfData, ServerInfo or OtherMessage; raises a NatNetError subclass if unusable."""
    msg_id, size = split_header(packet)
    if msg_id == NAT_FRAMEOFDATA:
        return parse_frame(packet, HEADER.size, HEADER.size + size, check_version(version))
    if msg_id == NAT_SERVERINFO:
        return parse_server_info(packet, HEADER.size, HEADER.size + size)
    return OtherMessage(msg_id, bytes(packet[HEADER.size : HEADER.size + size]))


LAYOUTS: tuple[Version, ...] = ((4, 1), (4, 0), (3, 1))
"""the frame layouts that differ: 4.1+ (section byte counts), 4.0 (precision timestamp), 3.x"""


def is_frame(packet: bytes | memoryview) -> bool:
    """A NAT_FRAMEOFDATA packet (by its header only; nothing else is checked)."""
    return len(packet) >= HEADER.size and HEADER.unpack_from(packet, 0)[0] == NAT_FRAMEOFDATA


def detect_version(packet: bytes | memoryview) -> Version | None:
    """The NatNet version of a frame-of-data packet from its layout alone: the one layout of
    `LAYOUTS` that reads it to its last byte ((3, 1) stands for 3.0 and 3.1), or None when no
    layout or more than one does (a frame too degenerate to tell; try the next one)."""
    fits = []
    for version in LAYOUTS:
        try:
            if isinstance(parse(packet, version), FrameOfData):
                fits.append(version)
        except NatNetError:
            pass
    return fits[0] if len(fits) == 1 else None


def parse_server_info(packet, start: int, end: int) -> ServerInfo:
    r = _Reader(packet, start, end)
    r.need(NAME_LEN + 8, "server info")
    raw = bytes(packet[start : start + NAME_LEN])
    name = raw.split(b"\0", 1)[0].decode("utf-8", errors="replace")
    r.pos += NAME_LEN
    app = tuple(packet[r.pos : r.pos + 4])
    nn = tuple(packet[r.pos + 4 : r.pos + 8])
    r.pos += 8
    clock = port = 0
    multicast, group = False, ""
    if end - r.pos >= 15:  # sSender_Server (NatNet 3.0+)
        (clock,) = r.unpack(struct.Struct("<Q"), "clock frequency")
        port, mc = r.unpack(struct.Struct("<HB"), "data port")
        multicast = bool(mc)
        group = ".".join(str(b) for b in packet[r.pos : r.pos + 4])
    return ServerInfo(name, app, nn, int(clock), int(port), multicast, group)


def _rigid_body(r: _Reader) -> RigidBody:
    rid, x, y, z, qx, qy, qz, qw, err, params = r.unpack(_RB, "rigid body")
    return RigidBody(rid, (x, y, z), (qx, qy, qz, qw), err, params)


def _section(r: _Reader, sized: bool, what: str, min_item: int, walk) -> tuple[int, bool]:
    """Read a section's count (and 4.1+ byte count), walk its items; returns (count, mismatch).

    In 4.1+ the byte count is authoritative for where the next section starts, so a layout
    this client does not know inside one section cannot derail the rest of the frame."""
    n = r.count(what, 0 if sized else min_item)
    if not sized:
        for _ in range(n):
            walk(r)
        return n, False
    (nbytes,) = r.unpack(_U32, f"{what} byte count")
    r.need(nbytes, what)
    end = r.pos + nbytes
    sub = _Reader(r.data, r.pos, end)
    if n * min_item > nbytes:
        raise CorruptPacket(f"{what}: {n} items cannot fit in {nbytes} bytes")
    for _ in range(n):
        walk(sub)
    r.pos = end
    return n, sub.pos != end


def parse_frame(packet, start: int, end: int, version: Version) -> FrameOfData:
    """A NAT_FRAMEOFDATA payload, `packet[start:end]`, in NatNet `version` (3.x or 4.x)."""
    r = _Reader(packet, start, end)
    sized = has_sizes(version)
    (frame,) = r.unpack(_I32, "frame number")
    bodies: list[RigidBody] = []
    skeleton_bodies: list[RigidBody] = []
    mismatches = 0

    def marker_set(s: _Reader) -> None:
        s.cstring("marker set name")
        s.skip(12 * s.count("marker set markers", 12), "marker set markers")

    def rigid_body(s: _Reader) -> None:
        bodies.append(_rigid_body(s))

    def skeleton(s: _Reader) -> None:
        s.skip(4, "skeleton id")
        for _ in range(s.count("skeleton bones", RIGID_BODY_LEN)):
            skeleton_bodies.append(_rigid_body(s))

    def asset(s: _Reader) -> None:
        s.skip(4, "asset id")
        s.skip(RIGID_BODY_LEN * s.count("asset bodies", RIGID_BODY_LEN), "asset bodies")
        s.skip(ASSET_MARKER_LEN * s.count("asset markers", ASSET_MARKER_LEN), "asset markers")

    def channels(s: _Reader) -> None:
        s.skip(4, "device id")
        for _ in range(s.count("channels", 4)):
            s.skip(4 * s.count("channel frames", 4), "channel frames")

    counts = {}
    for name, min_item, walk in (
        ("marker sets", 5, marker_set),
        ("legacy markers", 12, lambda s: s.skip(12, "legacy marker")),
        ("rigid bodies", RIGID_BODY_LEN, rigid_body),
        ("skeletons", 8, skeleton),
        ("assets", 12, asset),
        ("labeled markers", LABELED_MARKER_LEN, lambda s: s.skip(LABELED_MARKER_LEN, "marker")),
        ("force plates", 8, channels),
        ("devices", 8, channels),
    ):
        if name == "assets" and not sized:
            continue
        counts[name], bad = _section(r, sized, name, min_item, walk)
        mismatches += bad
    tc, tc_sub, ts, mid, rx, tx = r.unpack(_SUFFIX3, "frame suffix")
    prec_s = prec_frac = 0
    if version[0] >= 4:
        prec_s, prec_frac = r.unpack(_PREC, "precision timestamp")
    (params,) = r.unpack(_I16, "frame params")
    if end - r.pos not in (0, 4) and version <= (4, 1):  # 4: the end-of-data tag
        raise CorruptPacket(f"{end - r.pos} unexplained bytes after the frame suffix")
    return FrameOfData(
        frame=frame, rigid_bodies=tuple(bodies), timecode=tc, timecode_sub=tc_sub,
        timestamp=ts, stamp_mid_exposure=mid, stamp_data_received=rx, stamp_transmit=tx,
        precision_s=prec_s, precision_frac=prec_frac, params=params & 0xFFFF,
        marker_sets=counts["marker sets"], skeletons=counts["skeletons"],
        assets=counts.get("assets", 0), labeled_markers=counts["labeled markers"],
        force_plates=counts["force plates"], devices=counts["devices"],
        size_mismatches=mismatches,
    )

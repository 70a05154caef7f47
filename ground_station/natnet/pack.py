"""NatNet packets written: client requests, and what a Motive server sends. Pure stdlib.

The inverse of `parse.py` for the fields this project uses, so the fake Motive can stream the
same bytes a Motive server would (see `parse.py` for the layout), and the client can connect.
Only rigid bodies are written; every other section is present with a zero count, as Motive
writes them when nothing of that kind is streamed.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from ground_station.natnet.parse import (
    HEADER,
    NAME_LEN,
    NAT_CONNECT,
    NAT_FRAMEOFDATA,
    NAT_KEEPALIVE,
    NAT_REQUEST,
    NAT_SERVERINFO,
    FrameOfData,
    RigidBody,
    ServerInfo,
    Version,
    check_version,
    has_sizes,
)

CONNECT_PAYLOAD_LEN = 270


def packet(msg_id: int, payload: bytes) -> bytes:
    return HEADER.pack(msg_id, len(payload)) + payload


def connect_request(version: Version = (4, 1)) -> bytes:
    """NAT_CONNECT as OptiTrack's Python sample client sends it: "Ping", zero padding, the
    requested NatNet version at payload bytes 265..268, and a trailing NUL."""
    body = bytearray(CONNECT_PAYLOAD_LEN)
    body[0:4] = b"Ping"
    body[265:269] = bytes((version[0], version[1], 0, 0))
    return packet(NAT_CONNECT, bytes(body) + b"\0")


def requested_version(payload: bytes) -> Version | None:
    """The NatNet version a NAT_CONNECT asks for, or None (old clients send none)."""
    if len(payload) >= 269 and payload[265]:
        return payload[265], payload[266]
    return None


def keepalive_request() -> bytes:
    return packet(NAT_KEEPALIVE, b"\0")


def command_request(command: str) -> bytes:
    return packet(NAT_REQUEST, command.encode() + b"\0")


def server_info(info: ServerInfo) -> bytes:
    name = info.app_name.encode()[: NAME_LEN - 1].ljust(NAME_LEN, b"\0")
    group = bytes(int(x) for x in info.multicast_group.split(".")) if info.multicast_group \
        else bytes(4)
    body = (name + bytes(info.app_version) + bytes(info.natnet_version)
            + struct.pack("<QHB", info.clock_hz, info.data_port, int(info.multicast)) + group)
    return packet(NAT_SERVERINFO, body)


def _section(count: int, items: bytes, sized: bool) -> bytes:
    head = struct.pack("<i", count)
    if sized:
        head += struct.pack("<I", len(items))
    return head + items


def rigid_body(rb: RigidBody) -> bytes:
    return struct.pack("<i3f4ffh", rb.id, *rb.pos, *rb.quat, rb.mean_error, rb.params)


def frame_of_data(frame: FrameOfData, version: Version, end_tag: bool = True) -> bytes:
    """The NAT_FRAMEOFDATA packet of `frame` (its rigid bodies and suffix) in `version`."""
    version = check_version(version)
    sized = has_sizes(version)
    out = [struct.pack("<i", frame.frame)]
    empty = _section(0, b"", sized)
    out += [empty, empty]  # marker sets, legacy markers
    bodies: Sequence[RigidBody] = frame.rigid_bodies
    out.append(_section(len(bodies), b"".join(rigid_body(rb) for rb in bodies), sized))
    out.append(empty)  # skeletons
    if sized:
        out.append(empty)  # assets
    out += [empty, empty, empty]  # labeled markers, force plates, devices
    out.append(struct.pack("<IIdQQQ", frame.timecode, frame.timecode_sub, frame.timestamp,
                           frame.stamp_mid_exposure, frame.stamp_data_received,
                           frame.stamp_transmit))
    if version[0] >= 4:
        out.append(struct.pack("<II", frame.precision_s, frame.precision_frac))
    out.append(struct.pack("<h", frame.params))
    if end_tag:
        out.append(struct.pack("<i", 0))
    return packet(NAT_FRAMEOFDATA, b"".join(out))

"""NatNet parsing against hand-built 3.x and 4.x packets, and every way a packet can be bad."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground_station.natnet import pack
from ground_station.natnet import parse as natnet
from ground_station.natnet.parse import (
    CorruptPacket,
    FrameOfData,
    NatNetError,
    OversizedPacket,
    ServerInfo,
    TruncatedPacket,
    UnknownMessage,
)

# ---- a hand-built frame, field by field (independent of natnet.pack) -------------------------


def i32(x):
    return struct.pack("<i", x)


def section(count, items, sized):
    return i32(count) + (struct.pack("<I", len(items)) if sized else b"") + items


def rb(rid, pos, quat, err, params):
    return struct.pack("<i3f4ffh", rid, *pos, *quat, err, params)


def hand_frame(version, frame=4711):
    """A frame with two marker sets, a legacy marker, three rigid bodies (one not tracked), a
    skeleton of two bones, an asset (4.1), two labeled markers, a force plate and a device."""
    sized = version >= (4, 1)
    ms = (b"drone1\0" + i32(2) + struct.pack("<6f", *range(6))
          + b"all\0" + i32(1) + struct.pack("<3f", 1, 2, 3))
    bodies = (rb(1, (0.5, 1.0, -0.25), (0.0, 0.0, 0.0, 1.0), 0.0004, 1)
              + rb(2, (-1.0, 0.8, 2.0), (0.0, 0.7071068, 0.0, 0.7071068), 0.0011, 1)
              + rb(7, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0))  # tracking lost
    skel = i32(3) + i32(2) + rb(100, (1, 1, 1), (0, 0, 0, 1), 0, 1) + rb(101, (2, 2, 2),
                                                                          (0, 0, 0, 1), 0, 1)
    asset = (i32(9) + i32(1) + rb(200, (0, 1, 0), (0, 0, 0, 1), 0.001, 1)
             + i32(1) + struct.pack("<i3ffhf", 5, 0.1, 0.2, 0.3, 0.014, 0, 0.0002))
    lm = b"".join(struct.pack("<i3ffhf", (1 << 16) | k, 0.1 * k, 0.2, 0.3, 0.014, 0, 0.0001)
                  for k in range(2))
    plate = i32(1) + i32(2) + i32(3) + struct.pack("<3f", 1, 2, 3) + i32(1) + struct.pack("<f", 4)
    device = i32(2) + i32(1) + i32(2) + struct.pack("<2f", 5, 6)
    out = i32(frame)
    out += section(2, ms, sized)
    out += section(1, struct.pack("<3f", 9, 9, 9), sized)
    out += section(3, bodies, sized)
    out += section(1, skel, sized)
    if sized:
        out += section(1, asset, sized)
    out += section(2, lm, sized)
    out += section(1, plate, sized)
    out += section(1, device, sized)
    out += struct.pack("<IIdQQQ", 123, 4, 17.25, 1_000_000, 1_002_000, 1_003_000)
    if version[0] >= 4:
        out += struct.pack("<II", 55, 66)
    out += struct.pack("<h", 0x02)  # tracked models changed
    out += i32(0)  # end-of-data tag
    return struct.pack("<HH", 7, len(out)) + out


VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]


@pytest.mark.parametrize("version", VERSIONS)
def test_hand_built_frame(version):
    f = natnet.parse(hand_frame(version), version)
    assert isinstance(f, FrameOfData)
    assert f.frame == 4711
    assert [b.id for b in f.rigid_bodies] == [1, 2, 7]
    b1, b2, b7 = f.rigid_bodies
    assert b1.pos == (0.5, 1.0, -0.25) and b1.quat == (0.0, 0.0, 0.0, 1.0)
    assert abs(b1.mean_error - 0.0004) < 1e-9 and b1.valid
    assert abs(b2.quat[1] - 0.7071068) < 1e-7 and b2.valid
    assert not b7.valid
    assert (f.marker_sets, f.skeletons, f.labeled_markers, f.force_plates, f.devices) == (
        2, 1, 2, 1, 1)
    assert f.assets == (1 if version >= (4, 1) else 0)
    assert (f.timecode, f.timecode_sub, f.timestamp) == (123, 4, 17.25)
    assert (f.precision_s, f.precision_frac) == ((55, 66) if version[0] >= 4 else (0, 0))
    assert f.models_changed and not f.is_recording
    # latencies from the host clock (1 MHz here): 1 ms in Motive, 3 ms since mid-exposure
    assert f.software_latency_s(1_000_000) == pytest.approx(0.001)
    assert f.system_latency_s(1_000_000) == pytest.approx(0.003)
    assert f.size_mismatches == 0


def test_version_matters():
    # a 4.1 frame read as 3.1 misreads the byte counts: an error, never garbage or IndexError
    with pytest.raises(NatNetError):
        natnet.parse(hand_frame((4, 1)), (3, 1))
    with pytest.raises(natnet.UnsupportedVersion):
        natnet.parse(hand_frame((3, 1)), (2, 9))


@pytest.mark.parametrize("version", [(3, 1), (4, 1)])
def test_every_truncation_is_refused(version):
    pkt = hand_frame(version)
    for n in range(len(pkt) - 4):  # everything shorter than the end-of-data tag
        cut = pkt[:n]
        with pytest.raises(TruncatedPacket):
            natnet.parse(cut, version)  # header says more than arrived
        if n >= 4:
            fixed = struct.pack("<HH", 7, n - 4) + cut[4:]
            with pytest.raises((TruncatedPacket, CorruptPacket)):
                natnet.parse(fixed, version)  # consistent header, payload ends early


def test_oversized_and_unknown():
    pkt = hand_frame((4, 1))
    with pytest.raises(OversizedPacket):
        natnet.parse(pkt + b"\0\0", (4, 1))  # bytes beyond the declared payload
    with pytest.raises(OversizedPacket):
        natnet.parse(struct.pack("<HH", 7, 0) + bytes(70000), (4, 1))
    with pytest.raises(UnknownMessage):
        natnet.parse(struct.pack("<HH", 999, 0), (4, 1))
    with pytest.raises(TruncatedPacket):
        natnet.parse(b"\x07", (4, 1))


def test_corrupt_counts():
    body = i32(1) + i32(-5)  # frame 1, marker set count -5
    with pytest.raises(CorruptPacket):
        natnet.parse(struct.pack("<HH", 7, len(body)) + body, (3, 1))
    body = i32(1) + i32(0) + i32(0) + i32(1_000_000)  # a million rigid bodies in a few bytes
    with pytest.raises(TruncatedPacket):
        natnet.parse(struct.pack("<HH", 7, len(body)) + body, (3, 1))
    name = b"x" * 300  # a marker set name without a NUL
    body = i32(1) + i32(1) + name
    with pytest.raises(TruncatedPacket):
        natnet.parse(struct.pack("<HH", 7, len(body)) + body, (3, 1))


@settings(max_examples=300)
@given(st.binary(max_size=400), st.sampled_from(VERSIONS))
def test_fuzzed_payloads_only_raise_natnet_errors(payload, version):
    pkt = struct.pack("<HH", 7, len(payload)) + payload
    try:
        natnet.parse(pkt, version)
    except NatNetError:
        pass


@given(st.integers(0, 399), st.integers(0, 7), st.sampled_from(VERSIONS))
def test_bit_flips_in_a_real_frame(pos, bit, version):
    pkt = bytearray(hand_frame(version))
    pos %= len(pkt)
    pkt[pos] ^= 1 << bit
    try:
        natnet.parse(bytes(pkt), version)
    except NatNetError:
        pass


def test_server_info():
    name = b"Motive".ljust(256, b"\0")
    body = (name + bytes([3, 1, 0, 0]) + bytes([4, 1, 0, 0])
            + struct.pack("<QHB", 10_000_000, 1511, 1) + bytes([239, 255, 42, 99]))
    info = natnet.parse(struct.pack("<HH", 1, len(body)) + body, (3, 0))
    assert info == ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), 10_000_000, 1511, True,
                              "239.255.42.99")
    assert info.version == (4, 1)
    old = natnet.parse(struct.pack("<HH", 1, 264) + body[:264], (3, 0))  # NatNet 2 sSender
    assert old.version == (4, 1) and old.clock_hz == 0
    with pytest.raises(TruncatedPacket):
        natnet.parse(struct.pack("<HH", 1, 100) + body[:100], (3, 0))


@pytest.mark.parametrize("version", VERSIONS)
def test_the_version_is_read_from_a_frame_s_layout(version):
    """Without a server info the client tells 3.x, 4.0 and 4.1 frames apart by their layout
    (3.0 and 3.1 frames are the same bytes); a 3.0 frame read as the 4.1 it would have been
    assumed to be is refused, never misread."""
    layout = (3, 1) if version[0] == 3 else version
    assert natnet.detect_version(hand_frame(version)) == layout
    for k in range(5):  # frames as the fake Motive writes them, a few bodies each
        f = FrameOfData(frame=k, rigid_bodies=tuple(
            natnet.RigidBody(i, (0.1 * i, 1.0, -0.2), (0.0, 0.0, 0.0, 1.0), 0.0, 1)
            for i in range(k)), timestamp=0.01 * k)
        assert natnet.detect_version(pack.frame_of_data(f, version)) == layout
    if version[0] == 3:
        with pytest.raises(NatNetError, match="legacy markers count|count|ends inside"):
            natnet.parse(hand_frame(version), (4, 1))
    assert natnet.detect_version(b"\x07\x00\x04\x00" + bytes(4)) is None  # fits no layout
    assert natnet.is_frame(hand_frame(version)) and not natnet.is_frame(b"\x01\x00")

"""The serial frame: exact bytes, CRC, streaming decoder, resync (property tests)."""

from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from ground_station import framing
from ground_station.framing import Decoder, Frame, FrameType, StatusFlag


def crc_ccitt_false_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE the slow way: poly 0x1021, init 0xFFFF, MSB first, no final xor."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def test_crc_check_value():
    # the catalogue check value of CRC-16/CCITT-FALSE
    assert framing.crc16(b"123456789") == 0x29B1 == crc_ccitt_false_bitwise(b"123456789")


def test_channels_frame_exact_bytes():
    frame = framing.encode_channels(7, [1500, 1000, 2000])
    # A5 5A | type 01 | seq 07 | n 03 | 1500 = 0x05DC, 1000 = 0x03E8, 2000 = 0x07D0 (LE) | CRC LE
    body = bytes([0x01, 0x07, 0x03, 0xDC, 0x05, 0xE8, 0x03, 0xD0, 0x07])
    assert frame[:2] == b"\xa5\x5a"
    assert frame[2:-2] == body
    assert frame[-2:] == struct.pack("<H", crc_ccitt_false_bitwise(body))
    assert len(frame) == 5 + 2 * 3 + 2


def test_sequence_wraps_and_limits():
    assert framing.encode_channels(256 + 3, [1500])[3] == 3
    for bad in ([], [1500] * 9, [70000], [-1]):
        try:
            framing.encode_channels(0, bad)
        except ValueError:
            pass
        else:  # pragma: no cover
            raise AssertionError(f"{bad} accepted")


def test_status_frame_fields():
    raw = framing.encode_status(42, StatusFlag.READY | StatusFlag.ARMED, drops=3)
    (f,) = Decoder().feed(raw)
    assert f.type == FrameType.STATUS and f.seq == 42
    assert f.flags == StatusFlag.READY | StatusFlag.ARMED and f.arduino_drops == 3
    assert StatusFlag.FAILSAFE not in f.flags


words = st.lists(st.integers(0, 0xFFFF), min_size=1, max_size=8)
types = st.sampled_from([int(t) for t in FrameType])


@given(types, st.integers(0, 255), words)
def test_round_trip(ftype, seq, ws):
    assert Decoder().feed(framing.encode(ftype, seq, ws)) == [Frame(ftype, seq, tuple(ws))]


@given(st.lists(st.tuples(types, st.integers(0, 255), words), min_size=1, max_size=6),
       st.data())
def test_stream_split_anywhere(frames, data):
    stream = b"".join(framing.encode(*f) for f in frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    dec, out, last = Decoder(), [], 0
    for c in [*cuts, len(stream)]:
        out += dec.feed(stream[last:c])
        last = c
    assert out == [Frame(t, s, tuple(w)) for t, s, w in frames]
    assert dec.counts.dropped == 0 and dec.counts.skipped_bytes == 0


@settings(max_examples=300)
@given(types, st.integers(0, 255), words, st.data())
def test_every_single_bit_error_is_detected(ftype, seq, ws, data):
    good = framing.encode(ftype, seq, ws)
    bit = data.draw(st.integers(0, 8 * len(good) - 1))
    bad = bytearray(good)
    bad[bit // 8] ^= 1 << (bit % 8)
    after = framing.encode_channels(9, [1234, 1500])
    dec = Decoder()
    out = dec.feed(bytes(bad) + after + bytes(framing.MAX_FRAME_LEN))
    # the corrupted frame never comes out; the frame after it always does
    assert out == [Frame(FrameType.CHANNELS, 9, (1234, 1500))]
    if bit >= 16:  # past the start bytes: the decoder saw a frame and refused it
        assert dec.counts.crc_errors + dec.counts.length_errors >= 1


@given(st.binary(max_size=64), words)
def test_resync_after_garbage(garbage, ws):
    frame = framing.encode_channels(5, ws)
    out = Decoder().feed(garbage + frame + bytes(framing.MAX_FRAME_LEN))
    assert out and out[-1] == Frame(FrameType.CHANNELS, 5, tuple(ws))


def test_false_start_does_not_swallow_a_frame():
    # a header claiming 8 words, cut short, directly followed by a real frame
    false_start = b"\xa5\x5a\x01\x00\x08\x01\x02"
    frame = framing.encode_channels(1, [1600, 1400])
    dec = Decoder()
    out = dec.feed(false_start + frame + bytes(framing.MAX_FRAME_LEN))
    assert out == [Frame(FrameType.CHANNELS, 1, (1600, 1400))]
    assert dec.counts.crc_errors == 1


def test_counts_bad_length_and_unknown_type():
    dec = Decoder()
    zero_words = b"\xa5\x5a\x01\x00\x00"
    unknown = framing.encode(0x55, 0, [1])
    assert dec.feed(zero_words + unknown + framing.encode_arm(1, True)) == [
        Frame(FrameType.ARM, 1, (1,))]
    assert dec.counts.length_errors == 1 and dec.counts.unknown_type == 1

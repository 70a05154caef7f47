"""The serial frame between the ground station and the Arduino Nano. Pure stdlib.

One frame per vehicle per update, little-endian::

    byte 0-1   A5 5A                start bytes
    byte 2     type                 0x01 channels, 0x02 arm/disarm, 0x03 config, 0x81 status
    byte 3     seq                  u8, wrapping; a status frame echoes the last one received
    byte 4     n                    number of 16-bit words, 1..8
    byte 5..   n x u16              channel pulse widths [us] (or the words of the type below)
    last 2     CRC-16/CCITT-FALSE   poly 0x1021, init 0xFFFF, no reflection, no final xor,
                                    over bytes 2 .. last word byte, as u16 little-endian
                                    (`binascii.crc_hqx(data, 0xFFFF)`)

Words per type (the firmware `firmware/ppm.c` implements the same table):

- 0x01 channels: n pulse widths [us] for channels 1..n, Spektrum order THRO, AILE, ELEV, RUDD,
  then aux. Channels beyond n keep their last value.
- 0x02 arm: one word, 1 = arm (PPM follows the channel frames), 0 = disarm (PPM holds the
  failsafe values).
- 0x03 config: n failsafe pulse widths [us] for channels 1..n.
- 0x81 status (Arduino -> host): word 0 = flags (`StatusFlag`: FAILSAFE, ARMED, READY), word 1 =
  frames dropped by the Arduino's parser (bad CRC or length), wrapping u16.

`Decoder` is a byte-wise streaming decoder: it hunts for the start bytes, checks the length and
the CRC, and after any bad frame resumes the hunt one byte after the false start, so a frame that
follows garbage is never lost. Every dropped byte or frame is counted by reason.
"""

from __future__ import annotations

import binascii
import enum
import struct
from dataclasses import dataclass, field

START = b"\xa5\x5a"
HEADER_LEN = 5
CRC_LEN = 2
MAX_WORDS = 8
MAX_FRAME_LEN = HEADER_LEN + 2 * MAX_WORDS + CRC_LEN


class FrameType(enum.IntEnum):
    CHANNELS = 0x01
    ARM = 0x02
    CONFIG = 0x03
    STATUS = 0x81


class StatusFlag(enum.IntFlag):
    """Bits of word 0 of a status frame."""

    FAILSAFE = 0x01  # the PPM output holds the failsafe values (silence > 100 ms, or disarmed)
    ARMED = 0x02
    READY = 0x04  # the sketch has booted (set in every status frame it sends)


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    words: tuple[int, ...]

    @property
    def channels(self) -> tuple[int, ...]:
        """Pulse widths [us] of a CHANNELS frame."""
        return self.words

    @property
    def flags(self) -> StatusFlag:
        """Flags of a STATUS frame."""
        return StatusFlag(self.words[0] & 0x07) if self.words else StatusFlag(0)

    @property
    def arduino_drops(self) -> int:
        """Frames the Arduino's parser dropped (word 1 of a STATUS frame)."""
        return self.words[1] if len(self.words) > 1 else 0


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection (check("123456789") = 0x29B1)."""
    return binascii.crc_hqx(bytes(data), 0xFFFF)


def encode(ftype: int, seq: int, words: tuple[int, ...] | list[int]) -> bytes:
    """The bytes of one frame; raises ValueError on a bad type, count or word value."""
    words = tuple(int(w) for w in words)
    if not 0 <= int(ftype) <= 0xFF:
        raise ValueError(f"frame type {ftype} is not a byte")
    if not 1 <= len(words) <= MAX_WORDS:
        raise ValueError(f"a frame carries 1..{MAX_WORDS} words, got {len(words)}")
    if any(not 0 <= w <= 0xFFFF for w in words):
        raise ValueError(f"words must be u16, got {words}")
    body = struct.pack(f"<BBB{len(words)}H", int(ftype), int(seq) & 0xFF, len(words), *words)
    return START + body + struct.pack("<H", crc16(body))


def encode_channels(seq: int, channels) -> bytes:
    return encode(FrameType.CHANNELS, seq, tuple(channels))


def encode_arm(seq: int, armed: bool) -> bytes:
    return encode(FrameType.ARM, seq, (1 if armed else 0,))


def encode_config(seq: int, failsafe) -> bytes:
    return encode(FrameType.CONFIG, seq, tuple(failsafe))


def encode_status(seq: int, flags: int, drops: int = 0) -> bytes:
    return encode(FrameType.STATUS, seq, (int(flags) & 0xFFFF, int(drops) & 0xFFFF))


@dataclass
class DecoderCounts:
    frames: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    unknown_type: int = 0
    skipped_bytes: int = 0
    """bytes discarded while hunting for the start bytes"""

    @property
    def dropped(self) -> int:
        return self.crc_errors + self.length_errors + self.unknown_type


@dataclass
class Decoder:
    """Byte-wise streaming decoder; `feed` returns the frames completed by the new bytes."""

    types: frozenset[int] = frozenset(int(t) for t in FrameType)
    counts: DecoderCounts = field(default_factory=DecoderCounts)
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[Frame]:
        out: list[Frame] = []
        for b in bytes(data):
            self._buf.append(b)
            self._advance(out)
        return out

    def _advance(self, out: list[Frame]) -> None:
        buf = self._buf
        while buf:
            if buf[0] != START[0] or (len(buf) >= 2 and buf[1] != START[1]):
                self._resync()
                continue
            if len(buf) < HEADER_LEN:
                return
            n = buf[4]
            if not 1 <= n <= MAX_WORDS:
                self.counts.length_errors += 1
                self._resync()
                continue
            total = HEADER_LEN + 2 * n + CRC_LEN
            if len(buf) < total:
                return
            body = bytes(buf[2 : total - CRC_LEN])
            (crc,) = struct.unpack_from("<H", buf, total - CRC_LEN)
            if crc != crc16(body):
                self.counts.crc_errors += 1
                self._resync()
                continue
            ftype, seq = body[0], body[1]
            del buf[:total]
            if ftype not in self.types:
                self.counts.unknown_type += 1
                continue
            words = struct.unpack_from(f"<{n}H", body, 3)
            self.counts.frames += 1
            out.append(Frame(ftype, seq, tuple(words)))

    def _resync(self) -> None:
        """Drop the first byte and hunt for the next start byte (a false start is never
        allowed to swallow a real frame that begins inside it)."""
        buf = self._buf
        nxt = buf.find(START[0], 1)
        dropped = len(buf) if nxt < 0 else nxt
        self.counts.skipped_bytes += dropped
        del buf[:dropped]

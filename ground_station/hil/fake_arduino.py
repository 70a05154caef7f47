"""`mosquito fake-arduino --port PTY_OR_URL [--print]`: the firmware's behaviour, in Python.

An Arduino Nano running `ground_station/firmware/ppm.c`, emulated behind a real serial port,
so the ground station's serial side runs unchanged without hardware:

- `--port pty` creates a pseudo-terminal pair (`os.openpty`), keeps the master end and prints
  the slave's path (the port the ground station opens with `serial.serial_for_url`); any other
  value is opened with `serial.serial_for_url` (a device, another pty's slave, ...);
- frames are decoded with `framing.Decoder` (resync, length and CRC checks; bad frames counted);
- every valid frame is answered with a status frame (type 0x81) echoing its sequence, with the
  flags FAILSAFE / ARMED / READY and the count of dropped frames; one READY status at start and
  one whenever the failsafe state changes, as the firmware does;
- a 22.5 ms PPM frame loop: channel values are double-buffered and swapped only at the frame
  boundary; disarmed, or without a valid channels frame for 100 ms, the frame carries the
  failsafe values (type 0x03 config frames set them);
- `--ppm-udp HOST:PORT` sends each PPM frame as a JSON datagram ({"vid", "channels", "failsafe",
  "armed"}) - the trainer-port signal, as the HIL plant's transmitter input.

Standard output, one JSON object per line: {"event": "listening", "port": PATH} once the port is
open; with `--print`, {"seq", "type", "channels"} for every decoded frame (`channels` holds the
frame's words), and {"event": "failsafe", "on": BOOL} on every change.
"""

from __future__ import annotations

import json
import os
import select
import socket
import sys
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from ground_station import framing
from ground_station.framing import FrameType, StatusFlag

FRAME_S = 0.0225
FAILSAFE_S = 0.100
US_MIN, US_MAX = 800, 2200
DEFAULT_FAILSAFE = (1000, 1500, 1500, 1500, 1500, 1500, 1500, 1500)


def clamp(us: int) -> int:
    return min(max(int(us), US_MIN), US_MAX)


class PtyPort:
    """The device end of a fresh pseudo-terminal pair."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes pass untouched
        self.name = os.ttyname(self.slave)
        # the slave stays open here too, so the master never sees a hang-up between clients

    def read(self, timeout: float) -> bytes:
        ready, _, _ = select.select([self.master], [], [], timeout)
        if not ready:
            return b""
        try:
            return os.read(self.master, 256)
        except OSError:
            return b""

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class UrlPort:
    """A port opened with `serial.serial_for_url` (a device, a pty slave, socket://...)."""

    def __init__(self, url: str, baud: int = 115200) -> None:
        import serial

        self.name = url
        self.port = serial.serial_for_url(url, baudrate=baud, timeout=0.02)

    def read(self, timeout: float) -> bytes:
        return self.port.read(256)

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def close(self) -> None:
        self.port.close()


@dataclass
class ArduinoState:
    """What ppm.c keeps between frames."""

    n: int = 8
    pending: list[int] = field(default_factory=lambda: list(DEFAULT_FAILSAFE))
    pending_fresh: bool = False
    active: list[int] = field(default_factory=lambda: list(DEFAULT_FAILSAFE))
    failsafe: list[int] = field(default_factory=lambda: list(DEFAULT_FAILSAFE))
    armed: bool = False
    in_failsafe: bool = True
    last_valid: float = 0.0
    last_seq: int = 0


class FakeArduino:
    """The emulated board behind one port; `run` until `stop()`."""

    def __init__(self, port, *, channels: int = 8,
                 on_frame: Callable[[framing.Frame], None] | None = None,
                 on_ppm: Callable[[list[int], bool, bool], None] | None = None,
                 on_failsafe: Callable[[bool], None] | None = None) -> None:
        self.port = port
        self.s = ArduinoState(n=channels, pending=list(DEFAULT_FAILSAFE[:channels]),
                              active=list(DEFAULT_FAILSAFE[:channels]),
                              failsafe=list(DEFAULT_FAILSAFE[:channels]))
        self.decoder = framing.Decoder()
        self.on_frame, self.on_ppm, self.on_failsafe = on_frame, on_ppm, on_failsafe
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self.ppm_frames = 0

    # ---- serial side ---------------------------------------------------------------------------
    def _status(self) -> None:
        s = self.s
        flags = StatusFlag.READY
        if s.in_failsafe:
            flags |= StatusFlag.FAILSAFE
        if s.armed:
            flags |= StatusFlag.ARMED
        c = self.decoder.counts
        drops = c.crc_errors + c.length_errors
        try:
            self.port.write(framing.encode_status(s.last_seq, flags, drops))
        except OSError:
            pass

    def handle(self, f: framing.Frame, now: float) -> None:
        s = self.s
        with self.lock:
            if f.type == FrameType.CHANNELS:
                for i, us in enumerate(f.words[: s.n]):
                    s.pending[i] = clamp(us)
                s.pending_fresh = True
                s.last_valid = now
            elif f.type == FrameType.ARM:
                s.armed = f.words[0] != 0
                s.last_valid = now
            elif f.type == FrameType.CONFIG:
                for i, us in enumerate(f.words[: s.n]):
                    s.failsafe[i] = clamp(us)
            else:
                return
            s.last_seq = f.seq
            self._status()
        if self.on_frame:
            self.on_frame(f)

    def _serial_loop(self) -> None:
        while not self._stop.is_set():
            data = self.port.read(0.05)
            if data:
                now = time.monotonic()
                for f in self.decoder.feed(data):
                    self.handle(f, now)

    # ---- PPM side ------------------------------------------------------------------------------
    def frame_boundary(self, now: float) -> tuple[list[int], bool]:
        """The sync gap: swap the double buffer or fall back to failsafe; the next frame."""
        s = self.s
        changed = False
        with self.lock:
            fs = not s.armed or now - s.last_valid >= FAILSAFE_S
            if fs:
                s.active = list(s.failsafe)
            elif s.pending_fresh or s.in_failsafe:
                s.active = list(s.pending)
                s.pending_fresh = False
            if fs != s.in_failsafe:
                s.in_failsafe = fs
                changed = True
                self._status()
            out = (list(s.active), fs)
        if changed and self.on_failsafe:
            self.on_failsafe(fs)
        return out

    def _ppm_loop(self) -> None:
        t_next = time.monotonic()
        while not self._stop.is_set():
            t_next += FRAME_S
            channels, fs = self.frame_boundary(time.monotonic())
            self.ppm_frames += 1
            if self.on_ppm:
                self.on_ppm(channels, fs, self.s.armed)
            delay = t_next - time.monotonic()
            if delay < -FRAME_S:  # we were stalled: do not emit a burst of stale frames
                t_next = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)

    def run(self) -> None:
        with self.lock:
            self._status()  # READY at boot
        ppm = threading.Thread(target=self._ppm_loop, daemon=True)
        ppm.start()
        try:
            self._serial_loop()
        finally:
            self._stop.set()
            ppm.join(1.0)

    def stop(self) -> None:
        self._stop.set()


def _udp_sender(target: str, vid: int) -> Callable[[list[int], bool, bool], None]:
    host, _, port = target.rpartition(":")
    addr = (host or "127.0.0.1", int(port))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(channels: list[int], failsafe: bool, armed: bool) -> None:
        msg = {"vid": vid, "channels": channels, "failsafe": failsafe, "armed": armed}
        try:
            sock.sendto(json.dumps(msg).encode(), addr)
        except OSError:
            pass

    return send


def main(args) -> int:
    import signal

    from agent.errors import HardwareError

    out_lock = threading.Lock()

    def emit(obj: dict) -> None:
        with out_lock:
            sys.stdout.write(json.dumps(obj) + "\n")
            sys.stdout.flush()

    try:
        port = PtyPort() if args.port == "pty" else UrlPort(args.port, args.baud)
    except Exception as exc:  # serial.SerialException and OSError
        raise HardwareError(f"cannot open {args.port!r}: {exc}; give a serial URL or 'pty'"
                            ) from None
    on_frame = on_failsafe = None
    if args.print:
        def on_frame(f: framing.Frame) -> None:
            emit({"seq": f.seq, "type": f.type, "channels": list(f.words)})

        def on_failsafe(on: bool) -> None:
            emit({"event": "failsafe", "on": on})
    on_ppm = _udp_sender(args.ppm_udp, args.vid) if args.ppm_udp else None
    board = FakeArduino(port, channels=args.channels, on_frame=on_frame, on_ppm=on_ppm,
                        on_failsafe=on_failsafe)
    signal.signal(signal.SIGINT, lambda *_: board.stop())
    signal.signal(signal.SIGTERM, lambda *_: board.stop())
    emit({"event": "listening", "port": port.name})
    try:
        board.run()
    finally:
        port.close()
    c = board.decoder.counts
    print(f"fake-arduino: {c.frames} frames, {c.crc_errors} bad CRC, {c.length_errors} bad "
          f"length, {board.ppm_frames} PPM frames", file=sys.stderr)
    return 0


def add_args(parser) -> None:
    parser.add_argument("--port", required=True, metavar="PTY_OR_URL",
                        help="'pty' to create a pseudo-terminal (its path is printed), or a "
                        "serial URL/device to open")
    parser.add_argument("--print", action="store_true",
                        help="print one JSON line per decoded frame: seq, type, channels")
    parser.add_argument("--baud", type=int, default=115200)
    parser.add_argument("--channels", type=int, default=8, choices=range(1, 9),
                        metavar="N", help="PPM channels (default 8)")
    parser.add_argument("--ppm-udp", default=None, metavar="HOST:PORT",
                        help="send every PPM frame as a JSON datagram (the HIL plant's input)")
    parser.add_argument("--vid", type=int, default=0, help="vehicle id put in the datagrams")


if __name__ == "__main__":
    from agent.cli import module_main

    sys.exit(module_main("python -m ground_station.hil.fake_arduino", __doc__.split("\n")[0],
                         add_args, main, "fake-arduino"))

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

Faults at the source (`mosquito hil --faults`): with `--swarm S --connect EP` it follows the
ground station's `event/fault` announcements for its `--vid` (`inject.FaultFollower`):

- serial_unplug: on "start" the pty is closed (both ends) and `--link` removed, as a USB device
  vanishes; the board is unpowered (no status, no PPM). On "end" a new pty appears behind the
  same `--link` path and the board boots (USB powers a Nano);
- arduino_reset: the board reboots at once.

A boot (`--boot-s`, no answer and no PPM meanwhile) ends in the firmware's start state: the
failsafe values back to its defaults, disarmed, in failsafe, and a READY status with sequence 0.

Standard output, one JSON object per line: {"event": "listening", "port": PATH, "pty": TTY}
once the port is open (PATH: `--link` if given, else the pty's own path); with `--print`,
{"seq", "type", "channels", "mono"} for every decoded frame (`channels` holds the frame's words,
`mono` is time.monotonic() when it was decoded), and {"event": "failsafe", "on": BOOL, "mono"}
on every change; {"event": "fault", "fault", "phase", "index", "mono"} when it applies a fault
and {"event": "booted", "mono"} when a boot ends.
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

from agent.faults import Fault
from ground_station import framing
from ground_station.framing import FrameType, StatusFlag

FRAME_S = 0.0225
FAILSAFE_S = 0.100
US_MIN, US_MAX = 800, 2200
DEFAULT_FAILSAFE = (1000, 1500, 1500, 1500, 1500, 1500, 1500, 1500)


def clamp(us: int) -> int:
    return min(max(int(us), US_MIN), US_MAX)


class PtyPort:
    """The device end of a fresh pseudo-terminal pair; with `link`, a symlink at that path
    names its slave (a stable device path, as /dev/serial/by-id/... is for a USB Arduino)."""

    def __init__(self, link: str | None = None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes pass untouched
        # the slave stays open here too, so the master never sees a hang-up between clients
        self.tty = os.ttyname(self.slave)
        self.link = link
        if link:
            tmp = f"{link}.new"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.tty, tmp)
            os.replace(tmp, link)  # atomic: the path never names a dead pty
        self.name = link or self.tty

    def read(self, timeout: float) -> bytes:
        try:
            ready, _, _ = select.select([self.master], [], [], timeout)
            return os.read(self.master, 256) if ready else b""
        except (OSError, ValueError):  # closed
            time.sleep(timeout)
            return b""

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        """Close both ends (a reader of the slave sees the device gone) and remove the link."""
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.master = self.slave = -1
        try:
            if self.link and os.readlink(self.link) == self.tty:
                os.unlink(self.link)
        except OSError:
            pass


class UrlPort:
    """A port opened with `serial.serial_for_url` (a device, a pty slave, socket://...)."""

    def __init__(self, url: str, baud: int = 115200) -> None:
        import serial

        self.name = self.tty = url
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
    """The emulated board behind one port; `run` until `stop()`. `reopen()` gives a new port
    after an unplug (None: this port cannot be unplugged); `emit` prints the fault lines."""

    def __init__(self, port, *, channels: int = 8,
                 on_frame: Callable[[framing.Frame], None] | None = None,
                 on_ppm: Callable[[list[int], bool, bool], None] | None = None,
                 on_failsafe: Callable[[bool], None] | None = None,
                 reopen: Callable[[], object] | None = None, boot_s: float = 0.05,
                 emit: Callable[[dict], None] | None = None) -> None:
        self.port = port
        self.n = channels
        self.s = self._boot_state()
        self.decoder = framing.Decoder()
        self.on_frame, self.on_ppm, self.on_failsafe = on_frame, on_ppm, on_failsafe
        self.reopen, self.boot_s, self.emit = reopen, boot_s, emit or (lambda obj: None)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self.ppm_frames = 0
        self.plugged = True
        self.powered = True
        """False while unplugged or booting: no status, no PPM"""
        self.boot_until: float | None = None
        self.boots = 0
        self._faults: list[tuple[Fault, str]] = []
        self._faults_lock = threading.Lock()

    def _boot_state(self) -> ArduinoState:
        """What ppm.c starts with: its default failsafe values, disarmed, in failsafe."""
        fs = DEFAULT_FAILSAFE[: self.n]
        return ArduinoState(n=self.n, pending=list(fs), active=list(fs), failsafe=list(fs))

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
            self._apply_faults()
            if not self.plugged:
                self._stop.wait(0.02)
                continue
            data = self.port.read(0.02)
            if not self.powered:
                self._maybe_booted()
                continue  # a booting board answers nothing
            if data:
                now = time.monotonic()
                for f in self.decoder.feed(data):
                    self.handle(f, now)

    # ---- faults (applied on the serial thread, between reads) --------------------------------
    def fault(self, fault: Fault, phase: str) -> None:
        """A fault announced for this board (any thread): applied by the serial loop."""
        with self._faults_lock:
            self._faults.append((fault, phase))

    def _apply_faults(self) -> None:
        with self._faults_lock:
            items, self._faults = self._faults, []
        for f, phase in items:
            say = {"event": "fault", "fault": f.kind, "phase": phase, "index": f.index}
            if f.kind == "serial_unplug" and phase == "start" and self.plugged:
                if self.reopen is None:
                    self.emit(say | {"error": "serial_unplug needs --port pty"})
                    continue
                self.port.close()  # the device vanishes: its reader sees it gone
                self.plugged = False
                self.emit(say | {"mono": time.monotonic()})
                self._power_off()
            elif f.kind == "serial_unplug" and phase == "end" and not self.plugged:
                self.port = self.reopen()
                self.plugged = True
                self.decoder = framing.Decoder()
                self._boot()
                self.emit(say | {"mono": time.monotonic(), "port": self.port.name,
                                 "pty": self.port.tty})
            elif f.kind == "arduino_reset" and phase == "start" and self.plugged:
                self.emit(say | {"mono": time.monotonic()})
                self._power_off()
                self._boot()

    def _power_off(self) -> None:
        """The power goes (unplugged, or a reset): no output; the state is lost."""
        with self.lock:
            was_failsafe = self.s.in_failsafe
            self.powered = False
            self.s = self._boot_state()
        if not was_failsafe and self.on_failsafe:
            self.on_failsafe(True)

    def _boot(self) -> None:
        self.powered = False
        self.boot_until = time.monotonic() + self.boot_s

    def _maybe_booted(self) -> None:
        if self.boot_until is None or time.monotonic() < self.boot_until:
            return
        with self.lock:
            self.boot_until = None
            self.powered = True
            self.boots += 1
            self._status()  # READY at boot, sequence 0
        self.emit({"event": "booted", "mono": time.monotonic()})

    # ---- PPM side ------------------------------------------------------------------------------
    def frame_boundary(self, now: float) -> tuple[list[int], bool]:
        """The sync gap: swap the double buffer or fall back to failsafe; the next frame."""
        changed = False
        with self.lock:
            s = self.s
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
            if self.powered:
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

    if args.link and args.port != "pty":
        raise HardwareError("--link names a pty's stable path: give --port pty with it")

    def make_port():
        return PtyPort(args.link) if args.port == "pty" else UrlPort(args.port, args.baud)

    try:
        port = make_port()
    except Exception as exc:  # serial.SerialException and OSError
        raise HardwareError(f"cannot open {args.port!r}: {exc}; give a serial URL or 'pty'"
                            ) from None
    on_frame = on_failsafe = None
    if args.print:
        def on_frame(f: framing.Frame) -> None:
            emit({"seq": f.seq, "type": f.type, "channels": list(f.words),
                  "mono": time.monotonic()})

        def on_failsafe(on: bool) -> None:
            emit({"event": "failsafe", "on": on, "mono": time.monotonic()})
    on_ppm = _udp_sender(args.ppm_udp, args.vid) if args.ppm_udp else None
    board = FakeArduino(port, channels=args.channels, on_frame=on_frame, on_ppm=on_ppm,
                        on_failsafe=on_failsafe, boot_s=args.boot_s, emit=emit,
                        reopen=make_port if args.port == "pty" else None)
    follower = None
    if args.swarm:
        from ground_station.hil.inject import FaultFollower

        def mine(fault: Fault, phase: str) -> None:
            if args.vid in fault.vehicles:
                board.fault(fault, phase)

        follower = FaultFollower(args, mine)
    signal.signal(signal.SIGINT, lambda *_: board.stop())
    signal.signal(signal.SIGTERM, lambda *_: board.stop())
    emit({"event": "listening", "port": port.name, "pty": port.tty,
          "following": follower is not None})
    try:
        board.run()
    finally:
        if follower is not None:
            follower.close()
        board.port.close()
    c = board.decoder.counts
    print(f"fake-arduino: {c.frames} frames, {c.crc_errors} bad CRC, {c.length_errors} bad "
          f"length, {board.ppm_frames} PPM frames, {board.boots} reboots", file=sys.stderr)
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
    parser.add_argument("--vid", type=int, default=0,
                        help="vehicle id put in the datagrams (and whose faults it follows)")
    parser.add_argument("--link", default=None, metavar="PATH",
                        help="with --port pty: a symlink at PATH names the pty (a stable path "
                        "that survives serial_unplug, as /dev/serial/by-id/... does)")
    parser.add_argument("--boot-s", type=float, default=0.05, metavar="S",
                        help="how long a reboot (arduino_reset, replug) stays silent [s]")
    from ground_station.hil.inject import add_fault_args

    add_fault_args(parser)


if __name__ == "__main__":
    from agent.cli import module_main

    sys.exit(module_main("python -m ground_station.hil.fake_arduino", __doc__.split("\n")[0],
                         add_args, main, "fake-arduino"))

"""One vehicle's serial link to its Arduino: frames out, status frames in, and the link's faults.
Node module.

Ports are opened only with `serial.serial_for_url` (a device path, a pty, `socket://`, `loop://`,
`spy://...`). Opening a real Nano's port resets it (DTR), and the boot READY status may be lost
(pyserial flushes the input on open), so `open` pings until a status frame with the READY flag
arrives, or raises `HardwareError` after `ready_timeout_s`. The link's thread decodes the status
frames the firmware sends back (every valid frame is acknowledged with its sequence number;
flags FAILSAFE / ARMED / READY; the firmware's count of dropped frames).

Never blocking the caller: a frame goes to a device or pty with one non-blocking write, whole
or not at all (`LinkBusy` when the port's buffer is full: an Arduino that does not read); a
frame cut short by a full buffer is finished before the next one, so the Arduino never sees a
torn frame. `socket://` and `loop://` ports use pyserial's write with a short timeout.

Faults (`on_fault(vid, fault, data)`):
- "unplugged": a read or write fails (the USB cable pulled, the pty closed). The link's thread
  closes the port; `send` raises `LinkDown` at once until it is back; the thread reopens the
  same URL every `retry_s`, waits for READY, re-sends the failsafe values and re-arms if armed:
  "replugged".
- "arduino_reset": a status echoing sequence 0 (the firmware's boot status; the host's
  sequence skips 0) or ARMED clearing while armed (the firmware never disarms by itself): the
  link re-sends the failsafe values and re-arms if armed.
`unplug(hold_s)` and `reset_pulse()` inject those faults (`mosquito ground-station --faults`).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from agent.errors import HardwareError
from ground_station import framing
from ground_station.framing import FrameType, StatusFlag


class LinkDown(HardwareError):
    """The link is down (unplugged, reopening): nothing was written."""


class LinkBusy(HardwareError):
    """The port's output buffer is full (the Arduino does not read): the frame was dropped."""


@dataclass
class LinkCounts:
    sent: int = 0
    status: int = 0
    acked: int = 0
    """status frames that echoed the sequence of a frame sent in the last 255"""
    write_errors: int = 0
    busy: int = 0
    """frames dropped whole because the port's output buffer was full"""
    skipped_down: int = 0
    """frames not written because the link was down"""
    unplugged: int = 0
    replugged: int = 0
    resets: int = 0
    """Arduino resets seen (boot status, or ARMED lost while armed)"""
    reopen_failed: int = 0
    rtt_ms_max: float = 0.0
    """longest write -> acknowledgement round trip seen [ms]"""
    rtt_ms_last: float = 0.0


class SerialLink:
    """Frames to one Arduino; thread-safe `send` that never waits on the port."""

    def __init__(self, url: str, baud: int = 115200, vid: int = 0,
                 on_status: Callable[[int, framing.Frame, float], None] | None = None,
                 on_fault: Callable[[int, str, dict], None] | None = None,
                 retry_s: float = 0.5) -> None:
        self.url, self.baud, self.vid = url, baud, vid
        self.on_status, self.on_fault = on_status, on_fault
        self.retry_s = retry_s
        self.port = None
        self.seq = 0
        self.decoder = framing.Decoder(types=frozenset({int(FrameType.STATUS)}))
        self.counts = LinkCounts()
        self.last_status: framing.Frame | None = None
        self.ready = threading.Event()
        self.ready_timeout_s = 5.0
        self.failsafe: tuple[int, ...] | None = None
        """the failsafe values last configured (re-sent after a reconnect or a reset)"""
        self.armed = False
        """what the host last asked for (re-sent after a reconnect or a reset)"""
        self.up = False
        """READY seen and the failsafe values and arming restored: sticks may flow"""
        self._sent_at: dict[int, int] = {}
        """seq -> perf_counter_ns of its write, for the acknowledgement round trip"""
        self._pending = b""
        """the unwritten end of a frame a full buffer cut short (written before the next)"""
        self._seen_armed = False
        self._watching = False
        """READY seen on this port: a boot status from now on is a reset"""
        self._broken: str | None = None
        """why a write or an injected unplug broke the port (the link's thread closes it)"""
        self._hold_until = -math.inf
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- opening -----------------------------------------------------------------------------
    def _open_port(self):
        import serial

        try:
            return serial.serial_for_url(self.url, baudrate=self.baud, timeout=0.05,
                                         write_timeout=0.05)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise HardwareError(
                f"vehicle {self.vid}: cannot open serial port {self.url!r} ({exc}); check the "
                "USB cable and the `serial` URL in the vehicles file") from None

    def open(self, ready_timeout_s: float = 5.0) -> framing.Frame:
        """Open the port, start the link's thread, and wait for a READY status (pinging)."""
        self.ready_timeout_s = ready_timeout_s
        self.port = self._open_port()
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"serial-{self.vid}")
        self._thread.start()
        deadline = time.monotonic() + ready_timeout_s
        while not self.ready.wait(0.2):
            if time.monotonic() > deadline:
                self.close()
                raise HardwareError(
                    f"vehicle {self.vid}: no READY status from the Arduino on {self.url!r} "
                    f"within {ready_timeout_s:g} s: is ground_station/firmware/ppm.c flashed, "
                    f"and the baud rate {self.baud}?")
            self._ping()
        self._watching = self.up = True
        return self.last_status

    def _ping(self) -> None:
        """A harmless frame the firmware answers: the failsafe values if known, else disarm."""
        try:
            if self.failsafe is not None:
                self.send(FrameType.CONFIG, self.failsafe)
            else:
                self.send(FrameType.ARM, (1 if self.armed else 0,))
        except HardwareError:
            pass

    # ---- the link's thread: read status frames, reopen a port that failed ----------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            why = self._read_until_broken()
            if self._stop.is_set():
                return
            self._drop_port(why)
            self._reopen()

    def _read_until_broken(self) -> str:
        while not self._stop.is_set():
            if self._broken is not None:
                return self._broken
            try:
                data = self.port.read(256)
            except Exception as exc:  # the port went away (unplugged, closed)
                return f"read failed: {exc}"
            if data:
                self._feed(data)
        return "stopped"

    def _feed(self, data: bytes) -> None:
        now = time.monotonic()
        for f in self.decoder.feed(data):
            self.last_status = f
            self.counts.status += 1
            sent = self._sent_at.pop(f.seq, None)
            if sent is not None:
                rtt = (time.perf_counter_ns() - sent) / 1e6
                self.counts.acked += 1
                self.counts.rtt_ms_last = rtt
                self.counts.rtt_ms_max = max(self.counts.rtt_ms_max, rtt)
            if StatusFlag.READY in f.flags:
                self.ready.set()
            if self._watching and self._is_reset(f):
                self._reset_seen(f)
            elif StatusFlag.ARMED in f.flags and self.armed:
                self._seen_armed = True
            if self.on_status:
                self.on_status(self.vid, f, now)

    def _is_reset(self, f: framing.Frame) -> bool:
        return f.seq == 0 or (self.armed and self._seen_armed and
                              StatusFlag.ARMED not in f.flags)

    def _reset_seen(self, f: framing.Frame) -> None:
        self.counts.resets += 1
        self._seen_armed = False
        self._restore()
        self._fault("arduino_reset", {"seq": f.seq, "flags": int(f.flags),
                                      "rearmed": self.armed})

    def _restore(self) -> None:
        """Re-send the failsafe values, and re-arm if the host had armed."""
        try:
            if self.failsafe is not None:
                self.send(FrameType.CONFIG, self.failsafe)
            if self.armed:
                self.send(FrameType.ARM, (1,))
        except HardwareError:
            pass

    def _drop_port(self, why: str) -> None:
        with self._lock:
            port, self.port, self.up = self.port, None, False
            self._pending, self._broken = b"", None
            self._sent_at.clear()
        self.ready.clear()
        self._watching = self._seen_armed = False
        try:
            port.close()
        except Exception:
            pass
        self.counts.unplugged += 1
        self._fault("unplugged", {"error": why, "url": self.url})

    def _reopen(self) -> None:
        """Reopen the same URL until it answers READY (or the link is closed)."""
        while not self._stop.is_set():
            wait = self._hold_until - time.monotonic()
            if wait > 0:
                self._stop.wait(min(wait, 0.05))
                continue
            try:
                port = self._open_port()
            except HardwareError:
                self.counts.reopen_failed += 1
                self._stop.wait(self.retry_s)
                continue
            with self._lock:
                self.port, self._broken = port, None
            if self._await_ready():
                self._watching = True
                self._restore()
                self.up = True
                self.counts.replugged += 1
                self._fault("replugged", {"url": self.url, "rearmed": self.armed})
                return
            with self._lock:
                self.port = None
            try:
                port.close()
            except Exception:
                pass
            self.counts.reopen_failed += 1

    def _await_ready(self) -> bool:
        """(the link's thread) Read and ping until READY, for at most ready_timeout_s."""
        deadline = time.monotonic() + self.ready_timeout_s
        next_ping = 0.0
        while not self._stop.is_set() and time.monotonic() < deadline:
            if self._broken is not None:
                return False
            if time.monotonic() >= next_ping:
                self._ping()
                next_ping = time.monotonic() + 0.2
            try:
                data = self.port.read(256)
            except Exception:
                return False
            if data:
                self._feed(data)
            if self.ready.is_set():
                return True
        return False

    def _fault(self, fault: str, data: dict) -> None:
        if self.on_fault:
            self.on_fault(self.vid, fault, data)

    # ---- sending ------------------------------------------------------------------------------
    def send(self, ftype: int, words) -> tuple[int, bytes, int]:
        """Write one frame now; returns (seq, bytes, time.perf_counter_ns() after the write).
        Raises LinkDown (down: nothing written), LinkBusy (buffer full: dropped whole) or
        HardwareError (the write failed: the link goes down)."""
        with self._lock:
            if self.port is None or self._broken is not None:
                self.counts.skipped_down += 1
                raise LinkDown(f"vehicle {self.vid}: serial link {self.url!r} is down")
            seq = self.seq % 255 + 1  # 1..255: a status echoing 0 is the firmware's boot status
            raw = framing.encode(ftype, seq, tuple(words))
            try:
                written = self._write(raw)
            except Exception as exc:  # OSError, SerialException, SerialTimeoutException
                self.counts.write_errors += 1
                self._broken = f"write failed: {exc}"
                raise HardwareError(f"vehicle {self.vid}: write to {self.url!r} failed: {exc}"
                                    ) from None
            if not written:
                self.counts.busy += 1
                raise LinkBusy(f"vehicle {self.vid}: {self.url!r} is not reading (output "
                               "buffer full): frame dropped")
            self.seq = seq
            self.counts.sent += 1
            t = time.perf_counter_ns()
            self._sent_at[seq] = t
            if len(self._sent_at) > 255:
                self._sent_at.pop(next(iter(self._sent_at)))
            return seq, raw, t

    def _write(self, raw: bytes) -> bool:
        """(self._lock held) Write a whole frame without waiting: True if written (its end may
        still be pending), False if nothing of it was."""
        fd = getattr(self.port, "fd", None)  # a device or pty opened by pyserial: O_NONBLOCK
        if fd is None:
            self.port.write(raw)  # socket://, loop://: bounded by the write timeout
            return True
        if self._pending:
            self._pending = self._pending[_write_some(fd, self._pending):]
            if self._pending:
                return False
        n = _write_some(fd, raw)
        self._pending = raw[n:]
        return n > 0

    def channels(self, values) -> tuple[int, bytes, int]:
        """Stick values; LinkDown until the link is up (READY, failsafe values and arming
        restored)."""
        if not self.up:
            self.counts.skipped_down += 1
            raise LinkDown(f"vehicle {self.vid}: serial link {self.url!r} is not up")
        return self.send(FrameType.CHANNELS, values)

    def arm(self, armed: bool) -> tuple[int, bytes, int]:
        """Arm or disarm; remembered, so a reconnect or a reset restores it."""
        self.armed = armed
        if not armed:
            self._seen_armed = False
        return self.send(FrameType.ARM, (1 if armed else 0,))

    def config(self, failsafe) -> tuple[int, bytes, int]:
        """Set the Arduino's failsafe values; remembered, so a reconnect or a reset restores
        them."""
        self.failsafe = tuple(int(x) for x in failsafe)
        return self.send(FrameType.CONFIG, self.failsafe)

    @property
    def flags(self) -> StatusFlag:
        return self.last_status.flags if self.last_status else StatusFlag(0)

    # ---- injected faults (drills) ---------------------------------------------------------------
    def unplug(self, hold_s: float) -> None:
        """Close the port as if unplugged; reopen it no sooner than `hold_s` from now."""
        self._hold_until = time.monotonic() + hold_s
        with self._lock:
            if self.port is not None and self._broken is None:
                self._broken = "unplugged by a fault injection"

    def replug(self) -> None:
        """End an injected unplug: the port may be reopened now."""
        self._hold_until = -math.inf

    def reset_pulse(self) -> str:
        """Pulse DTR, which resets a real Nano (the link then sees its boot status); returns
        what was done (a pty or a socket has no DTR: nothing)."""
        with self._lock:
            port = self.port
        if port is None:
            return "the link is down: nothing to reset"
        if getattr(port, "fd", None) is None or _is_pty(self.url):
            return f"{self.url} has no DTR line (a pty or socket): nothing done"
        try:
            port.dtr = False
            port.dtr = True
        except Exception as exc:
            return f"DTR pulse on {self.url} failed: {exc}"
        return f"DTR pulsed on {self.url}"

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        with self._lock:
            port, self.port, self.up = self.port, None, False
        if port is not None:
            try:
                port.close()
            except Exception:
                pass


def _write_some(fd: int, data: bytes) -> int:
    """Bytes of `data` a non-blocking write took (0 when the buffer is full)."""
    try:
        return os.write(fd, data)
    except BlockingIOError:
        return 0


def _is_pty(url: str) -> bool:
    try:
        return os.path.realpath(url).startswith("/dev/pts/")
    except (OSError, ValueError):
        return False

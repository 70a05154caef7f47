"""One vehicle's serial link to its Arduino: frames out, status frames in. Node module.

Ports are opened only with `serial.serial_for_url` (a device path, a pty, `socket://`, `loop://`,
`spy://...`). Opening a real Nano's port resets it (DTR), and the boot READY status may be lost
(pyserial flushes the input on open), so `open` pings with disarm frames until a status frame
with the READY flag arrives, or raises `HardwareError` after `ready_timeout_s`. A reader thread
decodes the status frames the firmware sends back (every valid frame is acknowledged with its
sequence number; flags FAILSAFE / ARMED / READY; the firmware's count of dropped frames).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from agent.errors import HardwareError
from ground_station import framing
from ground_station.framing import FrameType, StatusFlag


@dataclass
class LinkCounts:
    sent: int = 0
    status: int = 0
    acked: int = 0
    """status frames that echoed the sequence of a frame sent in the last 255"""
    write_errors: int = 0
    rtt_ms_max: float = 0.0
    """longest write -> acknowledgement round trip seen [ms]"""
    rtt_ms_last: float = 0.0


class SerialLink:
    """Frames to one Arduino; thread-safe `send`."""

    def __init__(self, url: str, baud: int = 115200, vid: int = 0,
                 on_status: Callable[[int, framing.Frame, float], None] | None = None) -> None:
        self.url, self.baud, self.vid = url, baud, vid
        self.on_status = on_status
        self.port = None
        self.seq = 0
        self.decoder = framing.Decoder(types=frozenset({int(FrameType.STATUS)}))
        self.counts = LinkCounts()
        self.last_status: framing.Frame | None = None
        self._sent_at: dict[int, int] = {}
        """seq -> perf_counter_ns of its write, for the acknowledgement round trip"""
        self.ready = threading.Event()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None

    def open(self, ready_timeout_s: float = 5.0) -> framing.Frame:
        """Open the port, start the reader, and wait for a READY status (pinging meanwhile)."""
        import serial

        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0.05,
                                              write_timeout=0.5)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise HardwareError(
                f"vehicle {self.vid}: cannot open serial port {self.url!r} ({exc}); check the "
                "USB cable and the `serial` URL in the vehicles file") from None
        self._reader = threading.Thread(target=self._read_loop, daemon=True,
                                        name=f"serial-{self.vid}")
        self._reader.start()
        deadline = time.monotonic() + ready_timeout_s
        while not self.ready.wait(0.2):
            if time.monotonic() > deadline:
                self.close()
                raise HardwareError(
                    f"vehicle {self.vid}: no READY status from the Arduino on {self.url!r} "
                    f"within {ready_timeout_s:g} s: is ground_station/firmware/ppm.c flashed, "
                    f"and the baud rate {self.baud}?")
            self.arm(False)  # harmless ping: the firmware answers every valid frame
        return self.last_status

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.port.read(256)
            except Exception:  # the port went away (unplugged, closed)
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if not data:
                continue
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
                if self.on_status:
                    self.on_status(self.vid, f, now)

    def send(self, ftype: int, words) -> tuple[int, bytes, int]:
        """Write one frame; returns (seq, bytes, time.perf_counter_ns() after the write)."""
        with self._lock:
            self.seq = (self.seq + 1) & 0xFF
            raw = framing.encode(ftype, self.seq, tuple(words))
            try:
                self.port.write(raw)
                self.counts.sent += 1
                self._sent_at[self.seq] = time.perf_counter_ns()
            except Exception as exc:  # SerialTimeoutException, OSError
                self.counts.write_errors += 1
                raise HardwareError(f"vehicle {self.vid}: write to {self.url!r} failed: {exc}"
                                    ) from None
            return self.seq, raw, time.perf_counter_ns()

    def channels(self, values) -> tuple[int, bytes, int]:
        return self.send(FrameType.CHANNELS, values)

    def arm(self, armed: bool) -> tuple[int, bytes, int]:
        return self.send(FrameType.ARM, (1 if armed else 0,))

    def config(self, failsafe) -> tuple[int, bytes, int]:
        return self.send(FrameType.CONFIG, failsafe)

    @property
    def flags(self) -> StatusFlag:
        return self.last_status.flags if self.last_status else StatusFlag(0)

    def close(self) -> None:
        self._stop.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(1.0)
        if self.port is not None:
            try:
                self.port.close()
            except Exception:
                pass

"""The NatNet frame stream as the station sees it: frame numbers -> ticks and times on the wire,
and what went wrong with the stream (lost frames, bursts, late datagrams, Motive restarts).
Pure (stdlib). The station runs `FrameStream.accept` on every frame `natnet.client` delivers
(after the drill's injected faults, `ground_station.drill`).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

RESTART_GAP = 1000
"""a frame number this far below the last one means Motive restarted, not a late datagram"""
REORDER = 8
"""a backwards frame followed within this many numbers by the next one starts a new count"""
BURST_FRACTION = 0.25
"""frames received closer than this fraction of the frame period belong to one burst"""
BURST_MIN = 3
"""frames in a burst worth an event"""
LOST_EVERY_S = 1.0
"""frames_lost events are merged over this long [s]"""


@dataclass(frozen=True)
class Accepted:
    """A frame to process: its tick and time on the wire, and whether Motive restarted."""

    tick: int
    """tick on the wire: Motive's frame number, plus an offset after a restart"""
    t: float
    """mocap time on the wire [s since the first frame], continuous across restarts"""
    restart: bool = False


@dataclass
class FrameStream:
    """Motive's frame numbers, timestamps and receive times -> the ticks and times put on the
    wire, and what went wrong with the stream, as `natnet_fault` event data. Pure.

    - frames_lost: the frame number jumps (count = frames missing; merged over LOST_EVERY_S);
    - burst: BURST_MIN or more frames received within BURST_FRACTION of the frame period of
      each other (count = frames in it; reported when it ends);
    - server_restart: the numbers go back and either a server info came since the last frame,
      or the drop exceeds RESTART_GAP, or the next frame continues from the backwards one
      (a single late datagram does not); or the server info changed. Ticks then continue from
      the last one + 1 and the time from the last one plus the wall time elapsed, so both stay
      monotonic on the wire and whatever depends on frame numbers starts over;
    - a late or repeated frame (numbers back without a restart) is not delivered (counted)."""

    counts: Counter = field(default_factory=Counter)
    last: int | None = None
    """Motive frame number of the last frame delivered"""
    last_ts: float | None = None
    last_rx: float | None = None
    period: float | None = None
    """frame period estimate [s], from Motive's timestamps"""
    tick: int = 0
    t: float = 0.0
    mono: float = 0.0
    _offset: int = 0
    _origin: float | None = None
    _back: int | None = None
    _run: int = 1
    _run_tick: int = 0
    _run_rx: float = 0.0
    _lost: int = 0
    _lost_gaps: int = 0
    _lost_tick: int = 0
    _lost_at: float = -math.inf

    def accept(self, frame: int, timestamp: float, rx_s: float, mono: float,
               new_info: bool = False, changed_info: bool = False
               ) -> tuple[Accepted | None, list[dict[str, Any]]]:
        """One frame (Motive's number and timestamp [s], its receive time [s] and the monotonic
        time now [s]; whether a server info, or a changed one, came since the last frame):
        (what to process or None, the natnet_fault data of this frame)."""
        faults: list[dict[str, Any]] = []
        self.counts["frames"] += 1
        if self.last is None:
            return self._take(frame, timestamp, rx_s, mono, False), faults
        gap = frame - self.last
        restart = changed_info or (gap < 0 and (
            new_info or gap < -RESTART_GAP
            or (self._back is not None and 0 < frame - self._back <= REORDER)))
        if not restart and gap <= 0:
            self._back = frame if gap < 0 else self._back
            self.counts["frames_late"] += 1
            return None, faults
        self._back = None
        if restart:
            self._end_burst(faults)
            self.counts["restarts"] += 1
            reason = "server info changed" if changed_info else "frame numbers went back"
            faults.append({"fault": "server_restart", "frame": self.tick + 1, "count": 1,
                           "motive_frame": frame, "last_motive_frame": self.last,
                           "reason": reason})
            self.period = self.last_ts = None
            return self._take(frame, timestamp, rx_s, mono, True), faults
        if self.last_ts is not None and timestamp > self.last_ts:
            p = (timestamp - self.last_ts) / gap
            self.period = p if self.period is None else self.period + 0.1 * (p - self.period)
        if gap > 1:
            self.counts["frames_missed"] += gap - 1
            if not self._lost:
                self._lost_tick = self.tick + 1
            self._lost += gap - 1
            self._lost_gaps += 1
        if self.period is not None and self.last_rx is not None and \
                rx_s - self.last_rx < BURST_FRACTION * self.period:
            if self._run == 1:  # the previous frame starts the burst
                self._run_tick, self._run_rx = self.tick, self.last_rx
            self._run += 1
        else:
            self._end_burst(faults)
        accepted = self._take(frame, timestamp, rx_s, mono, False)
        if self._lost and rx_s - self._lost_at >= LOST_EVERY_S:
            faults.append({"fault": "frames_lost", "frame": self._lost_tick,
                           "count": self._lost, "gaps": self._lost_gaps})
            self._lost = self._lost_gaps = 0
            self._lost_at = rx_s
        return accepted, faults

    def _end_burst(self, faults: list) -> None:
        """The frame being accepted is not part of a burst: report the one it ends, if any."""
        if self._run >= BURST_MIN:
            self.counts["bursts"] += 1
            faults.append({"fault": "burst", "frame": self._run_tick, "count": self._run,
                           "span_ms": (self.last_rx - self._run_rx) * 1e3})
        self._run = 1

    def _take(self, frame: int, ts: float, rx_s: float, mono: float, restart: bool
              ) -> Accepted:
        if self._origin is None:
            self._origin = ts
        elif restart:  # continue after the last tick and time: monotonic on the wire
            t = self.t + max(mono - self.mono, 1e-6)
            self._origin = ts - t
            self._offset = self.tick + 1 - frame
        self.last, self.last_ts, self.last_rx, self.mono = frame, ts, rx_s, mono
        self.tick, self.t = frame + self._offset, ts - self._origin
        return Accepted(self.tick, self.t, restart)

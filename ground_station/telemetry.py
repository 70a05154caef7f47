"""The ground station's telemetry: one thread that encodes and publishes, off the hot path.

Producers (the NatNet thread, the Zenoh command callback, the serial readers, the watchdog) only
put tuples on a queue; this thread builds the `GsTelemetry` and `Event` messages and puts them
on `Keys.gs(topic, vehicle)` and `Keys.event(kind)`. Events are stamped with the poses' clock
(mocap time since the first frame) and carry `mission_t`. Node module (zenoh).
"""

from __future__ import annotations

import queue
import sys
import threading
from collections import Counter
from collections.abc import Callable

import numpy as np
import zenoh

from agent.keys import Keys
from agent.messages import Event, GsTelemetry, encode

BLOCK = zenoh.CongestionControl.BLOCK
HIST_BIN_MS, HIST_BINS = 0.1, 500
SHOWN = ("capture", "failsafe", "run_end", "serial_error", "fault", "mocap_fault",
         "natnet_fault", "serial_fault")
"""event kinds also printed on the station's log"""
FAULT_SHOWN = ("index", "fault", "phase", "bodies", "vehicles", "at_s", "until_s", "early")
"""the keys of an `event/fault` worth a log line"""


class Telemetry:
    """Queue + publishing thread. `clock()` returns (mocap time now, mission start or None)."""

    def __init__(self, session: zenoh.Session, keys: Keys,
                 clock: Callable[[], tuple[float, float | None]], log=None) -> None:
        self.session, self.keys, self.clock = session, keys, clock
        self.log = log or sys.stderr
        self.c: Counter[str] = Counter()
        self.last_error = ""
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._thread = threading.Thread(target=self._loop, daemon=True, name="gs-telemetry")
        self._thread.start()

    # ---- producers (any thread) -----------------------------------------------------------------
    def serial(self, vid: int, frame: int, seq: int, raw: bytes, channels, why: str,
               cmd: tuple | None = None) -> None:
        """A frame written; `cmd` = (acc, roll, pitch, latency_ns or None) for a command."""
        self._q.put(("serial", vid, frame, seq, raw, channels, why, cmd))

    def tele(self, topic: str, vid: int, frame: int, data: dict) -> None:
        self._q.put(("tele", topic, vid, frame, data))

    def event(self, kind: str, data: dict) -> None:
        self._q.put(("event", kind, data))

    # ---- the thread -----------------------------------------------------------------------------
    def _pub(self, key: str) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key, congestion_control=BLOCK)
            self._pubs[key] = pub
        return pub

    def _loop(self) -> None:
        while (item := self._q.get()) is not None:
            try:
                self._publish(item)
                self.c["telemetry"] += 1
            except Exception as exc:  # never let telemetry take the station down
                self.c["telemetry_errors"] += 1
                self.last_error = str(exc)

    def _publish(self, item: tuple) -> None:
        if item[0] == "serial":  # one per frame written: sticks and bytes
            _, vid, frame, seq, raw, channels, why, cmd = item
            data = {"seq": seq, "bytes": raw.hex(), "channels": list(channels), "why": why}
            if cmd is not None:
                acc, roll, pitch, lat = cmd
                data.update(acc=list(acc), roll=float(roll), pitch=float(pitch),
                            latency_ms=None if lat is None else lat / 1e6)
            msg = GsTelemetry(topic="serial", vid=vid, frame=frame, data=data)
            self._pub(self.keys.gs("serial", vid)).put(encode(msg))
        elif item[0] == "tele":
            _, topic, vid, frame, data = item
            msg = GsTelemetry(topic=topic, vid=vid, frame=frame, data=data)
            self._pub(self.keys.gs(topic, vid)).put(encode(msg))
        else:
            _, kind, data = item
            t, t0 = self.clock()
            data = dict(data)
            data.setdefault("mission_t", None if t0 is None else t - t0)
            ev = Event(kind=kind, tick=int(data.get("frame", -1)), t=t, src="gs",
                       data=plain(data))
            self._pub(self.keys.event(kind)).put(encode(ev))
            if kind in SHOWN:
                self._show(kind, t, data)

    def _show(self, kind: str, t: float, data: dict) -> None:
        shown = {k: v for k, v in data.items() if k not in ("latency_ms", "mission_t", "frame")}
        if kind == "run_end":
            shown = {k: shown.get(k) for k in ("captured", "capturer", "t_capture_s", "reason")}
        elif kind == "fault":
            shown = {k: shown[k] for k in FAULT_SHOWN if shown.get(k) not in (None, [])}
        mt = data["mission_t"]
        when = f"mission t = {mt:.2f} s" if mt is not None else f"t = {t:.2f} s"
        print(f"ground-station: {when}: {kind} {shown}", file=self.log, flush=True)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join(2.0)


def latency_stats(latencies_ns: list[int]) -> dict:
    """p50, p99, max [ms] and a 0.1 ms histogram up to 50 ms (last bin open), so runs can be
    pooled exactly to 0.1 ms (bench/bench_gs_latency.py)."""
    lat = np.asarray(latencies_ns, dtype=float) / 1e6
    if lat.size == 0:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    hist = np.bincount(np.minimum((lat / HIST_BIN_MS).astype(int), HIST_BINS),
                       minlength=HIST_BINS + 1)
    return {"n": int(lat.size), "p50_ms": float(np.percentile(lat, 50)),
            "p99_ms": float(np.percentile(lat, 99)), "max_ms": float(lat.max()),
            "hist_bin_ms": HIST_BIN_MS, "hist": [int(x) for x in hist]}


def plain(x):
    """msgpack-safe copy (numpy scalars, tuples, int keys)."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x

"""The rig's faults at the source (`mosquito hil --faults`): following the station's schedule.

The ground station announces every fault of the schedule as an `event/fault` at the mission
time it starts and ends (`ground_station.drill`); the fakes follow those announcements
(`FaultFollower`, a Zenoh client; `add_fault_args` gives them its flags), so the schedule lives
in one place. The fake Motive applies the mocap kinds to what it streams (`SourceFaults`); the
fake Arduino applies serial_unplug and arduino_reset to its emulated board
(`fake_arduino.FakeArduino.fault`).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable

from agent.faults import Fault
from agent.keys import Keys
from ground_station.natnet.parse import RigidBody


class FaultFollower:
    """The rig's side of the fault schedule: the ground station's `event/fault` announcements
    on swarm `args.swarm` (a Zenoh client of `args.connect`), each handed to
    `on_fault(fault, phase)` as the `agent.faults.Fault` it announces, phase "start" or "end".
    The fake Motive and the fake Arduinos apply their kinds when the station says so, so the
    schedule lives in one place. The station's `run_end` ends every window still open (one
    that outlasts the mission is never announced as ended). A malformed announcement is
    dropped and counted."""

    def __init__(self, args, on_fault) -> None:
        import zenoh

        from agent.messages import DropCounter
        from agent.transport import make_config, open_session

        self.on_fault = on_fault
        self.drops = DropCounter()
        self.open: dict[int, object] = {}
        """schedule index -> a started fault whose end has not come"""
        self._lock = threading.Lock()
        keys = Keys(args.swarm)
        self.session = open_session(make_config("client", args.connect, args.listen,
                                                args.zenoh_config))
        self.subs = [self.session.declare_subscriber(
            keys.event(kind), zenoh.handlers.Callback(self._on, indirect=False))
            for kind in ("fault", "run_end")]

    def _on(self, sample) -> None:
        ev = self.drops.decode_or_count("event", sample.payload.to_bytes())
        if ev is None or ev.src != "gs":  # only the station's schedule
            return
        if ev.kind == "run_end":
            with self._lock:
                still, self.open = list(self.open.values()), {}
            for fault in still:
                self.on_fault(fault, "end")
            return
        phase = ev.data.get("phase")
        try:
            if phase not in ("start", "end"):
                raise ValueError(f"phase {phase!r} is not start or end")
            fault = Fault.from_event_data(ev.data)
        except ValueError as exc:
            self.drops.count("malformed", "event", str(exc))
            return
        with self._lock:
            if phase == "start" and fault.has_end:
                self.open[fault.index] = fault
            elif phase == "end":
                self.open.pop(fault.index, None)
        self.on_fault(fault, phase)

    def close(self) -> None:
        try:
            for sub in self.subs:
                sub.undeclare()
        finally:
            self.session.close()


def add_fault_args(parser) -> None:
    """--swarm and the Zenoh flags: follow that swarm's `event/fault` announcements."""
    from agent.transport import add_transport_args

    parser.add_argument("--swarm", default=None, metavar="S",
                        help="follow the ground station's fault announcements on swarm S "
                        "(with --connect) and apply this fake's faults at the source")
    add_transport_args(parser)


MOTIVE_KINDS = ("freeze", "body_missing", "body_untracked", "frames_lost", "frames_burst",
                "motive_restart")
"""the fault kinds the fake Motive applies at the source"""


class SourceFaults:
    """The mocap faults applied to what the fake Motive streams. `on_fault` (any thread: the
    Zenoh follower) queues a start or end; the frame loop applies them at its next frame
    (`apply`), then asks `bodies` and `release` per frame. `emit` prints the JSON lines."""

    def __init__(self, rigid_bodies: dict[int, int], emit: Callable[[dict], None]) -> None:
        self.rb = rigid_bodies
        """guardian id -> its rigid body id (the vehicles file)"""
        self.emit = emit
        self.active: dict[int, Fault] = {}
        """schedule index -> fault, while it holds"""
        self.held: dict[int, RigidBody] = {}
        """rigid body id -> the sample a freeze repeats"""
        self.queue: list[bytes] = []
        """packets a burst holds back"""
        self.lost: dict[int, list[int]] = {}
        self.bursts: dict[int, list[int]] = {}
        self.counts: Counter[str] = Counter()
        self._pending: list[tuple[Fault, str]] = []
        self._lock = threading.Lock()

    def on_fault(self, fault: Fault, phase: str) -> None:
        if fault.kind in MOTIVE_KINDS:
            with self._lock:
                self._pending.append((fault, phase))

    def say(self, f: Fault, phase: str, frame: int, **extra) -> None:
        self.emit({"event": "fault", "fault": f.kind, "phase": phase, "index": f.index,
                   "bodies": list(f.bodies), "frame": frame, "mono": time.monotonic(), **extra})

    def apply(self, frame: int) -> tuple[Fault | None, list[bytes]]:
        """Start and end what was announced, before frame `frame` is built: a motive_restart
        to perform (or None), and packets a burst's end releases."""
        with self._lock:
            items, self._pending = self._pending, []
        restart, flushed = None, []
        for f, phase in items:
            if f.kind == "motive_restart":
                if phase == "start":
                    restart = f
                continue
            if phase == "start" and f.index not in self.active:
                self.active[f.index] = f
                self.say(f, "start", frame)
            elif phase == "end" and f.index in self.active:
                del self.active[f.index]
                extra: dict = {}
                if f.kind == "freeze":
                    for gid in f.bodies:
                        self.held.pop(self.rb[gid], None)
                elif f.kind == "frames_lost":
                    extra["lost_frames"] = self.lost.pop(f.index, [])
                elif f.kind == "frames_burst":
                    if self.queue:
                        self.bursts.setdefault(f.index, []).append(len(self.queue))
                    flushed, self.queue = flushed + self.queue, []
                    extra["bursts"] = self.bursts.pop(f.index, [])
                self.say(f, "end", frame, **extra)
        return restart, flushed

    def _of(self, kind: str) -> list[Fault]:
        return [f for f in self.active.values() if f.kind == kind]

    def bodies(self, bodies: list[RigidBody]) -> list[RigidBody]:
        """The rigid bodies of a frame as the faults show them: absent, untracked, frozen."""
        missing = {self.rb[g] for f in self._of("body_missing") for g in f.bodies}
        untracked = {self.rb[g] for f in self._of("body_untracked") for g in f.bodies}
        frozen = {self.rb[g] for f in self._of("freeze") for g in f.bodies}
        out = []
        for b in bodies:
            if b.id in missing:
                continue
            if b.id in frozen:
                b = self.held.setdefault(b.id, b)
            if b.id in untracked:
                b = RigidBody(b.id, b.pos, b.quat, b.mean_error, b.params & ~0x01)
            out.append(b)
        return out

    def release(self, frame: int, raw: bytes) -> list[bytes]:
        """What leaves now of frame `frame`'s packet: nothing if lost or held in a burst."""
        lost = [f for f in self._of("frames_lost") if f.loses_frame(frame)]
        if lost:
            self.lost.setdefault(lost[0].index, []).append(frame)
            self.counts["frames_lost"] += 1
            return []
        burst = self._of("frames_burst")
        if not burst:
            return [raw]
        self.queue.append(raw)
        if len(self.queue) < burst[0].burst:
            return []
        out, self.queue = self.queue, []
        self.bursts.setdefault(burst[0].index, []).append(len(out))
        self.counts["bursts"] += 1
        return out

"""Frames of a run: the wire messages of one swarm, assembled into one snapshot per world tick.

Pure (numpy and the standard library, plus the message classes of `agent.messages`): the Foxglove
export, the live viewer and `mosquito animate` feed it the same samples and so see the same
frames. A frame is every body of one tick or mocap frame (`PoseCell`s merged), with each
guardian's phase and target as the agents last reported them (`Command`, `Status`), overridden by
ground truth (`agent_lost` events: LOST until `agent_rejoined`; the ground station's `failsafe`
events: FAILSAFE while "on"), and the h_des in force (eq. (16): the agents' provenance, from
their commands, else the scenario's).

Assembly rule. The world publishes tick k's cells, then a `Clock` for tick k that lists the
occupied cells: the frame is complete (and emitted) when the clock and every cell it lists have
arrived. A source without clocks (mocap), or a tick whose cells were dropped, is emitted when the
next tick of the same source starts. The frame's log time is the latest log time of its cells,
so a frame shows exactly the poses recorded at that log time.

Phases lag the poses by one tick: in lockstep the commands of tick k (and the phase they report,
"after this tick") arrive before the poses of tick k + 1 and after those of tick k.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.messages import Clock, Command, Event, Param, PoseCell, Status
from agent.perception import Kind, Phase

#: wire topics the views are made of (gs telemetry carries the ground station's failsafe)
VIEW_TOPICS = ("pose", "clock", "cmd", "status", "event", "param", "gs")
#: event kinds that put a guardian in the LOST or FAILSAFE phase (data names its id)
LOST_KINDS = frozenset({"agent_lost", "lost"})
REJOIN_KINDS = frozenset({"agent_rejoined"})
FAILSAFE_KINDS = frozenset({"failsafe", "failsafe_on"})
FAILSAFE_OFF_KINDS = frozenset({"failsafe_off", "failsafe_clear"})
_ID_KEYS = ("id", "gid", "guardian", "vid", "agent")


@dataclass(frozen=True)
class Frame:
    """Every body at one tick (simulation) or mocap frame (ground station)."""

    src: str
    """"world" or "gs" """
    tick: int
    t: float
    """simulation time or mocap timestamp [s]"""
    log_time: int
    """latest log (receive) time of the frame's pose cells [ns]"""
    ids: np.ndarray
    """(M,) body ids, sorted: guardians 0..N-1, intruders from 1000"""
    kinds: np.ndarray
    """(M,) perception.Kind (true labels)"""
    pos: np.ndarray
    """(M, 2) positions [m, world frame]"""
    vel: np.ndarray
    """(M, 2) velocities [m/s, world frame]"""
    valid: np.ndarray
    """(M,) mocap tracking-valid flags (True in simulation)"""
    phase: np.ndarray
    """(M,) perception.Phase of each guardian; -1 for intruders"""
    target: np.ndarray
    """(M,) id each guardian pursues, -1 for none"""
    h_des: float | None
    """desired angular momentum in force, eq. (16) [m^2/s]; None: F_angular off"""
    complete: bool
    """False if some cell the clock listed never arrived (dropped)"""

    @property
    def guardians(self) -> np.ndarray:
        return np.flatnonzero(self.kinds != Kind.INTRUDER)

    @property
    def intruders(self) -> np.ndarray:
        return np.flatnonzero(self.kinds == Kind.INTRUDER)


@dataclass(frozen=True)
class Note:
    """A discrete happening to show in an event log: an Event, a Param change, a failsafe."""

    log_time: int
    src: str
    kind: str
    t: float | None
    tick: int | None
    data: dict[str, Any]


@dataclass
class _Pending:
    cells: dict[tuple[int, int], PoseCell] = field(default_factory=dict)
    clock: Clock | None = None
    log_time: int = 0

    def complete(self) -> bool:
        return self.clock is not None and all(tuple(c) in self.cells for c in self.clock.cells)


def event_guardian(data: dict[str, Any]) -> int | None:
    """The guardian id an event's data names, if any."""
    for key in _ID_KEYS:
        v = data.get(key)
        if isinstance(v, int) and not isinstance(v, bool):
            return v
    return None


class FrameAssembler:
    """Feed wire messages in log-time order; get `Frame`s and `Note`s back."""

    def __init__(self, h_des: float | None = None) -> None:
        self._pending: dict[str, dict[int, _Pending]] = {}
        self._last_tick: dict[str, int] = {}
        self._phase: dict[int, tuple[int, int, int | None]] = {}  # id -> (tick, phase, target)
        self._lost: set[int] = set()
        self._failsafe: set[int] = set()
        self.h_des = h_des
        self._h_des_seq = -1
        self.frames_incomplete = 0
        self.frames_late = 0

    # ---- input ----------------------------------------------------------------------------
    def feed(self, log_time: int, msg: Any) -> list[Frame | Note]:
        if isinstance(msg, PoseCell):
            return self._pose(log_time, msg)
        if isinstance(msg, Clock):
            return self._clock(log_time, msg)
        if isinstance(msg, Command):
            self._report(msg.id, msg.tick, msg.phase, msg.target)
            self._set_h_des(msg.h_des, msg.param_seq)  # the h_des the agent used (provenance)
            return []
        if isinstance(msg, Status):
            self._report(msg.id, msg.tick, msg.phase, msg.target)
            return []
        if isinstance(msg, Event):
            return self._event(log_time, msg)
        if isinstance(msg, Param):  # a request: the agents' commands say when it applies
            data = {"name": msg.name, "value": msg.value, "seq": msg.seq}
            return [Note(log_time, msg.src, "param", None, None, data)]
        return []  # GsTelemetry (sticks, serial, arduino): not shown

    def flush(self) -> list[Frame]:
        """Emit every frame still pending (end of the log)."""
        out: list[Frame] = []
        for src in list(self._pending):
            for tick in sorted(self._pending[src]):
                out.append(self._emit(src, tick))
        return out

    # ---- poses ----------------------------------------------------------------------------
    def _pose(self, log_time: int, msg: PoseCell) -> list[Frame | Note]:
        src = msg.src
        if msg.tick <= self._last_tick.get(src, -(2**62)):
            self.frames_late += 1  # a cell of a tick already shown: drop it
            return []
        pend = self._pending.setdefault(src, {})
        out = self._flush_older(src, msg.tick)
        p = pend.setdefault(msg.tick, _Pending())
        p.cells[tuple(msg.cell)] = msg
        p.log_time = max(p.log_time, log_time)
        if p.complete():
            out.append(self._emit(src, msg.tick))
        return out

    def _clock(self, log_time: int, msg: Clock) -> list[Frame | Note]:
        src = msg.src
        if msg.tick <= self._last_tick.get(src, -(2**62)):
            return []
        pend = self._pending.setdefault(src, {})
        out = self._flush_older(src, msg.tick)
        p = pend.setdefault(msg.tick, _Pending())
        p.clock = msg
        if not msg.cells:  # nothing occupied: an empty frame
            p.log_time = max(p.log_time, log_time)
        if p.complete():
            out.append(self._emit(src, msg.tick))
        return out

    def _flush_older(self, src: str, tick: int) -> list[Frame | Note]:
        pend = self._pending[src]
        return [self._emit(src, k) for k in sorted(k for k in pend if k < tick)]

    def _emit(self, src: str, tick: int) -> Frame:
        p = self._pending[src].pop(tick)
        self._last_tick[src] = tick
        complete = p.complete()
        if not complete:
            self.frames_incomplete += 1
        cells = list(p.cells.values())
        if cells:
            ids = np.concatenate([np.asarray(c.ids, dtype=np.int64) for c in cells])
            kinds = np.concatenate([np.asarray(c.kinds, dtype=np.int64) for c in cells])
            pos = np.concatenate([c.positions for c in cells])
            vel = np.concatenate([c.velocities for c in cells])
            valid = np.concatenate([np.asarray(c.valid, dtype=bool) if c.valid
                                    else np.ones(len(c.ids), dtype=bool) for c in cells])
            t = cells[0].t
        else:
            ids = kinds = np.zeros(0, np.int64)
            pos = vel = np.zeros((0, 2))
            valid = np.zeros(0, bool)
            t = p.clock.t if p.clock is not None else 0.0
        order = np.argsort(ids, kind="stable")
        ids, kinds, pos, vel, valid = ids[order], kinds[order], pos[order], vel[order], valid[order]
        phase = np.full(len(ids), -1, dtype=np.int64)
        target = np.full(len(ids), -1, dtype=np.int64)
        for j, (i, k) in enumerate(zip(ids.tolist(), kinds.tolist(), strict=True)):
            if k == Kind.INTRUDER:
                continue
            _, ph, tg = self._phase.get(i, (0, int(Phase.SWARMING), None))
            if i in self._failsafe:
                ph = int(Phase.FAILSAFE)
            elif i in self._lost:
                ph = int(Phase.LOST)
            phase[j] = ph
            target[j] = -1 if tg is None or ph != Phase.PURSUIT else tg
        return Frame(src, tick, float(t), p.log_time, ids, kinds, pos, vel, valid, phase, target,
                     self.h_des, complete)

    # ---- agents' reports and ground truth ---------------------------------------------------
    def _report(self, gid: int, tick: int, phase: int, target: int | None) -> None:
        prev = self._phase.get(gid)
        if prev is None or tick >= prev[0]:
            self._phase[gid] = (tick, phase, target)

    def _set_h_des(self, value: float | None, seq: int) -> None:
        if seq >= self._h_des_seq:
            self._h_des_seq = seq
            self.h_des = value

    def _event(self, log_time: int, msg: Event) -> list[Frame | Note]:
        gid = event_guardian(msg.data)
        if gid is not None:
            if msg.kind in LOST_KINDS:
                self._lost.add(gid)
            elif msg.kind in REJOIN_KINDS:
                self._lost.discard(gid)
            elif msg.kind in FAILSAFE_KINDS:  # the ground station: {"vid", "on", "reason"}
                if msg.data.get("on", msg.data.get("active", True)):
                    self._failsafe.add(gid)
                else:
                    self._failsafe.discard(gid)
            elif msg.kind in FAILSAFE_OFF_KINDS:
                self._failsafe.discard(gid)
        return [Note(log_time, msg.src, msg.kind, msg.t, msg.tick, dict(msg.data))]


class CommandGate:
    """Which commands are worth decoding for a view: only those after a `Param` change, until
    every guardian heard from has a command with that param_seq (the h_des it applied).

    Statuses carry the phase and target of every phase change, so the other commands would
    change nothing shown; skipping them halves the decoding of a 12-agent run."""

    def __init__(self) -> None:
        self.guardians: set[int] = set()
        self.pending: int | None = None
        self.confirmed: set[int] = set()

    @property
    def open(self) -> bool:
        return self.pending is not None

    def see(self, topic: str, msg: Any) -> None:
        if topic == "status":
            self.guardians.add(msg.id)
        elif topic == "param":
            self.pending, self.confirmed = msg.seq, set()
        elif topic == "cmd" and self.pending is not None:
            self.guardians.add(msg.id)
            if msg.param_seq >= self.pending:
                self.confirmed.add(msg.id)
            if self.confirmed >= self.guardians:
                self.pending = None

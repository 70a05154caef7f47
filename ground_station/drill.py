"""`mosquito ground-station --faults FILE`: the station's fault drill. Pure (stdlib).

`Drill` runs the ground kinds of an `agent.faults.FaultPlan` on the station: it announces each
fault as an `event/fault` at the mission time it starts and ends (as the world does; faults
still on when the mission ends get an early "end"), injects the serial kinds on the vehicles'
links (serial_unplug: the port closed until the fault's "end"; arduino_reset: a DTR pulse) and
the mocap kinds on the frames between the NatNet client and the frame handler (`FrameFaults`).
With `at_source` (`--faults-at-source`, HIL: the fakes inject) it only announces.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from ground_station.natnet.parse import FrameOfData, RigidBody

FRAME_KINDS = ("freeze", "body_missing", "body_untracked", "frames_lost", "frames_burst")
"""the `agent.faults` kinds `FrameFaults` applies"""


class FrameFaults:
    """Scheduled mocap faults (`agent.faults.Fault`: kind, bodies, active_at, loses_frame, burst)
    applied to frames as they arrive, by mission time:

    - freeze: each body's sample at the fault's start, repeated in every frame;
    - body_missing: the body left out of the frame; body_untracked: its tracking flag cleared;
    - frames_lost: the frames `Fault.loses_frame` names, dropped;
    - frames_burst: frames held back and handed on `burst` at a time (and the rest when the
      window ends).

    `bodies` are guardian ids; `rigid_bodies` maps them to Motive's rigid-body ids."""

    def __init__(self, faults: Iterable, rigid_bodies: Mapping[int, int]) -> None:
        self.faults = tuple(f for f in faults if f.kind in FRAME_KINDS)
        self.rigid_bodies = dict(rigid_bodies)
        self.held: dict[tuple[int, int], RigidBody] = {}
        """(fault index, rigid body id) -> the sample a freeze repeats"""
        self.queue: list[FrameOfData] = []
        """frames a burst holds back"""
        self.counts: Counter[str] = Counter()

    def apply(self, frame: FrameOfData, t: float | None) -> list[tuple[FrameOfData, bool]]:
        """The frames to hand on now for `frame` received at mission time `t` [s] (None: no
        mission, nothing applies): (frame, released from a burst)."""
        active = [f for f in self.faults if t is not None and f.active_at(t)]
        for key in [k for k in self.held if k[0] not in {f.index for f in active}]:
            del self.held[key]
        if any(f.kind == "frames_lost" and f.loses_frame(frame.frame) for f in active):
            self.counts["frames_lost"] += 1
            return self._release()
        frame = self._bodies(frame, active)
        burst = next((f for f in active if f.kind == "frames_burst"), None)
        if burst is None:
            return [*self._release(), (frame, False)]
        self.queue.append(frame)
        self.counts["frames_held"] += 1
        return self._release() if len(self.queue) >= burst.burst else []

    def _release(self) -> list[tuple[FrameOfData, bool]]:
        out, self.queue = [(f, True) for f in self.queue], []
        return out

    def _bodies(self, frame: FrameOfData, active: list) -> FrameOfData:
        body = [f for f in active if f.kind in ("freeze", "body_missing", "body_untracked")]
        if not body:
            return frame
        out = []
        for rb in frame.rigid_bodies:
            mine = {f.kind: f for f in body
                    if rb.id in {self.rigid_bodies.get(b) for b in f.bodies}}
            for kind in mine:
                self.counts[kind] += 1
            if "body_missing" in mine:  # absent wins over the others
                continue
            if "freeze" in mine:
                rb = self.held.setdefault((mine["freeze"].index, rb.id), rb)
            if "body_untracked" in mine:
                rb = dataclasses.replace(rb, params=rb.params & ~0x01)
            out.append(rb)
        return dataclasses.replace(frame, rigid_bodies=tuple(out))


class Drill:
    """A plan's ground faults on the station. `step` (the main loop) announces and injects the
    serial kinds; `frames` (the NatNet thread) injects the mocap kinds.

    `rigid_bodies`: guardian id -> Motive rigid-body id; `event(kind, data)`: the station's
    Event; `link(vid)`: a vehicle's `serial_link.SerialLink` (opened after the drill is made)."""

    def __init__(self, plan, rigid_bodies: Mapping[int, int], at_source: bool,
                 event: Callable[[str, dict], None], link: Callable[[int], Any],
                 log=None) -> None:
        self.plan, self.at_source = plan, at_source
        self.event, self.link = event, link
        self.log = log or sys.stderr
        self.frame_faults = None if at_source else FrameFaults(plan.ground(), rigid_bodies)
        self._t = 0.0
        """mission time up to which the schedule is announced [s]"""
        self._over = False

    def frames(self, frame: FrameOfData, mission_t: float | None
               ) -> list[tuple[FrameOfData, bool]]:
        """The frames to hand on for `frame` at mission time `mission_t` [s] (None: not in the
        mission): (frame, released from a burst)."""
        if self.frame_faults is None:
            return [(frame, False)]
        return self.frame_faults.apply(frame, mission_t)

    def step(self, mission_t: float | None, in_mission: bool) -> None:
        """Announce the faults that start or end by mission time `mission_t` [s] (None: before
        the mission) and inject the serial kinds; once the mission is over, end the faults
        still on."""
        if mission_t is None or self._over:
            return
        if in_mission:
            for t, d in self.plan.ground_events(self._t, mission_t):
                self._announce(d, t, mission_t)
            self._t = max(self._t, mission_t)
            return
        self._over = True
        for f in self.plan.ground():
            if f.has_end and f.at_s < self._t < f.until_s:
                self._announce(dict(f.event_data("end"), early=True), self._t, mission_t)
        if self.frame_faults is not None:
            self.frame_faults.faults = ()

    def _announce(self, d: dict, t: float, mission_t: float) -> None:
        """`event/fault` of a fault due at mission time `t`, announced at `mission_t` [s]; in a
        drill, the serial kinds are injected here (the mocap kinds by `FrameFaults`)."""
        self.event("fault", dict(d, t=t, mission_t=mission_t))
        if self.at_source:
            return
        kind, start = d["fault"], d["phase"] == "start"
        for vid in d.get("vehicles", ()):
            link = self.link(vid)
            if kind == "serial_unplug":  # closed until its "end" (mission time, not wall)
                link.unplug(math.inf) if start else link.replug()
            elif kind == "arduino_reset" and start:
                print(f"ground-station: fault {d['index']}: arduino_reset of vehicle {vid}: "
                      f"{link.reset_pulse()}", file=self.log, flush=True)

    def summary(self) -> dict[str, Any]:
        """{"faults_injected": counts} when the station injects the mocap kinds, else {}."""
        if self.frame_faults is None:
            return {}
        return {"faults_injected": dict(self.frame_faults.counts)}

"""The ground station's flight sequencer: wait, arm, take off, hover, mission, land.

WAITING (every vehicle tracked, every serial link up, every agent's liveliness token up) ->
arm -> TAKEOFF (altitude hold to z_des and position hold where each vehicle stands) -> after
`hover_hold_s` within `hover_tol_m` of z_des and below `hover_vz`: MISSION (t = 0: the virtual
intruders start, unless the flight has none, the agents' commands fly, `run_start`) -> after the
mission length `run_end` (which also stops the agents) -> LANDING (z_des descends at
`land_rate`) -> below `landed_z`, or after `land_timeout_s`: throttle cut, disarm, DONE. The
settings are the vehicles file's `[flight]` (`vehicles.FlightConfig`). The station holds one
`FlightSequencer` and drives it through `step`, `hold_frame` and `land`; the sequencer acts on
the vehicles through `FlightHost`."""

from __future__ import annotations

import dataclasses
import enum
import threading
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np

from agent.config import Scenario
from ground_station import sticks
from ground_station.poses import Pose
from ground_station.referee import Referee, SwarmStats
from ground_station.vehicles import FlightConfig


class FlightPhase(enum.StrEnum):
    WAITING = "waiting"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    LANDING = "landing"
    DONE = "done"


class FlightHost(Protocol):
    """What the sequencer needs of the station that holds it. `v` is a `station.Vehicle`; the
    methods marked (v.lock held) are called with its lock held."""

    def fresh_pose(self, v: Any, now: float) -> Pose | None:
        """v's pose if valid and younger than the mocap timeout at monotonic time `now`."""

    def send(self, v: Any, channels: tuple[int, ...], why: str, frame: int) -> object:
        """(v.lock held) Write a channels frame to v's Arduino."""

    def set_failsafe(self, v: Any, reason: str | None) -> None:
        """(v.lock held) Enter (`reason`) or leave (None) the host failsafe."""

    def arm_all(self, armed: bool) -> None:
        """Arm or disarm every vehicle's Arduino."""

    def event(self, kind: str, data: dict) -> None:
        """Publish an Event of the flight."""

    def summary(self, reason: str) -> dict[str, Any]:
        """The station's summary (the `run_end` event's data)."""


class FlightSequencer:
    """The phase machine of one flight; `phase`, `t0`, `referee` (None without an intruder) and
    `stats` are read by the station."""

    def __init__(self, host: FlightHost, vehicles: Mapping[int, Any],
                 clock: Callable[[], float], scenario: Scenario, cfg: FlightConfig, *,
                 seed: int, intruder: bool, duration_s: float, takeoff: bool,
                 takeoff_timeout_s: float, wait_agents: bool, log) -> None:
        """`vehicles`: the station's id -> Vehicle map (filled when the links open); `clock()`:
        mocap time now [s]; `wait_agents`: arm only once every guardian's token is up."""
        self.host, self.vehicles, self.clock = host, vehicles, clock
        self.scenario, self.cfg = scenario, cfg
        self.seed, self.intruder, self.duration = seed, intruder, duration_s
        self.takeoff, self.takeoff_timeout_s = takeoff, takeoff_timeout_s
        self.wait_agents, self.log = wait_agents, log
        self.n = scenario.swarm.n
        self.phase = FlightPhase.WAITING
        self.phase_lock = threading.Lock()
        self.t0: float | None = None
        """mocap time at the start of the mission [s]"""
        self.t_land: float | None = None
        """mocap time at the start of the landing [s]"""
        self.hover_since: float | None = None
        self.referee: Referee | None = None
        """the intruders' referee, from the mission's start; never without intruders"""
        self.stats = SwarmStats()
        self.done = threading.Event()

    # ---- per mocap frame ------------------------------------------------------------------------
    def hold_frame(self, phase: FlightPhase, t: float, frame: int, now: float) -> None:
        """Take-off and landing (`phase`, read when frame `frame` at mocap time `t` arrived):
        position and altitude hold of every tracked vehicle; landing lowers z_des."""
        if phase not in (FlightPhase.TAKEOFF, FlightPhase.LANDING):
            return
        z_des = None
        if phase is FlightPhase.LANDING:
            z_des = max(0.0, self.z_des() - self.cfg.land_rate * (t - (self.t_land or t)))
        for v in self.vehicles.values():
            with v.lock:
                pose = self.host.fresh_pose(v, now)
                if pose is not None:
                    self._hold(v, pose, z_des, frame)

    def z_des(self) -> float:
        """The hover height of the flight: the lowest of the vehicles' z_des [m]."""
        return min(v.cfg.altitude.z_des for v in self.vehicles.values())

    def _hold(self, v, pose: Pose, z_des: float | None, frame: int) -> None:
        """(v.lock held) Position and altitude hold (takeoff, landing)."""
        c = self.cfg
        if v.hold is None:
            v.hold = np.array(pose.pos)
        acc = -c.hold_kp * (np.array(pose.pos) - v.hold) - c.hold_kd * np.array(pose.vel)
        norm = float(np.hypot(*acc))
        if norm > c.hold_max:
            acc *= c.hold_max / norm
        cfg = v.cfg
        if z_des is not None:
            cfg = dataclasses.replace(cfg, altitude=dataclasses.replace(cfg.altitude,
                                                                        z_des=z_des))
        dt = max(0.0, pose.t - v.alt_t) if v.alt_t is not None else 0.0
        st = sticks.mix(cfg, acc, pose.yaw, pose.z, pose.vz, v.alt, dt)
        v.alt, v.alt_t = st.alt, pose.t
        self.host.send(v, st.channels, self.phase.value, frame)

    # ---- the phases -----------------------------------------------------------------------------
    def _start_mission(self) -> None:
        t0 = self.clock()
        start = {"agents": self.n, "seed": self.seed, "t0": t0, "src": "gs",
                 "intruder": self.intruder, "duration_s": self.duration}
        if self.intruder:
            poses = [self.vehicles[i].pose for i in range(self.n)]
            pos0 = np.array([p.pos for p in poses])
            vel0 = np.array([p.vel for p in poses])
            ref = Referee.draw(self.scenario, self.seed, pos0, vel0, [p.valid for p in poses])
            self.referee = ref
            r0, v = ref.course
            start.update(intruder_r0=list(map(float, r0[0])), intruder_v=list(map(float, v[0])))
            if ref.k > 1:
                start["intruders"] = [
                    {"id": int(iid), "strategy": spec.strategy.name,
                     "r0": list(map(float, r0[j])), "v": list(map(float, v[j]))}
                    for j, (iid, spec) in enumerate(zip(ref.ids, ref.fleet.specs, strict=True))]
        self.t0 = t0
        with self.phase_lock:
            self.phase = FlightPhase.MISSION
        self.host.event("run_start", start)
        print(f"ground-station: mission started at mocap t = {t0:.2f} s for "
              f"{self.duration:g} s{'' if self.intruder else ', no intruder'}", file=self.log,
              flush=True)

    def _all_hovering(self, now: float) -> bool:
        c = self.cfg
        for v in self.vehicles.values():
            p = self.host.fresh_pose(v, now)
            if p is None or abs(p.z - v.cfg.altitude.z_des) > c.hover_tol_m or \
                    abs(p.vz) > c.hover_vz:
                return False
        return True

    def _all_landed(self) -> bool:
        return all((p := v.pose) is None or p.z < self.cfg.landed_z
                   for v in self.vehicles.values())

    def step(self, now: float, t_phase: float, agents_alive: set[int]) -> float:
        """Advance the phase at monotonic time `now`, given the guardians whose tokens are up;
        `t_phase`: when the current phase began; returns it, or when the new one began."""
        ph = self.phase
        if ph is FlightPhase.WAITING:
            tracked = all(self.host.fresh_pose(v, now) for v in self.vehicles.values())
            links = all(v.link.up for v in self.vehicles.values())
            agents = not self.wait_agents or set(range(self.n)) <= agents_alive
            if tracked and links and agents:
                for v in self.vehicles.values():
                    with v.lock:
                        v.hold = np.array(v.pose.pos)
                        self.host.set_failsafe(v, None)
                self.host.arm_all(True)
                if self.takeoff:
                    with self.phase_lock:
                        self.phase = FlightPhase.TAKEOFF
                    print("ground-station: armed, taking off", file=self.log, flush=True)
                else:
                    self._start_mission()
                return now
        elif ph is FlightPhase.TAKEOFF:
            if self._all_hovering(now):
                self.hover_since = self.hover_since or now
                if now - self.hover_since >= self.cfg.hover_hold_s:
                    self._start_mission()
                    return now
            else:
                self.hover_since = None
            if now - t_phase > self.takeoff_timeout_s:
                print("ground-station: takeoff timed out: landing", file=self.log, flush=True)
                self.land("takeoff_timeout")
                return now
        elif ph is FlightPhase.MISSION:
            if self.t0 is not None and self.clock() - self.t0 >= self.duration:
                self.land("mission_end")
                return now
        elif ph is FlightPhase.LANDING:
            if self._all_landed() or now - t_phase > self.cfg.land_timeout_s:
                for v in self.vehicles.values():
                    with v.lock:
                        self.host.send(v, sticks.hold_channels(v.cfg, v.cfg.thro.min_us),
                                       "cut", -1)
                self.host.arm_all(False)
                with self.phase_lock:
                    self.phase = FlightPhase.DONE
                self.done.set()
        return t_phase

    def land(self, reason: str) -> None:
        """End the mission (run_end stops the agents) and descend."""
        with self.phase_lock:
            was = self.phase
            if was in (FlightPhase.LANDING, FlightPhase.DONE):
                return
            self.phase = FlightPhase.DONE if was is FlightPhase.WAITING else FlightPhase.LANDING
            self.t_land = self.clock()
        self.host.event("run_end", self.host.summary(reason))
        if was is FlightPhase.WAITING:  # nothing flies: nothing to land
            self.host.arm_all(False)
            self.done.set()

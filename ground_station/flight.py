"""Flight phases of the ground station: wait, arm, take off, hover, mission, land.

WAITING (every vehicle tracked, every agent's liveliness token up) -> arm -> TAKEOFF (altitude
hold to z_des and position hold where each vehicle stands) -> after HOVER_HOLD_S within
HOVER_TOL_M of z_des and below HOVER_VZ: MISSION (t = 0: the virtual intruder starts, the agents'
commands fly, `run_start`) -> after the mission length `run_end` (which also stops the agents)
-> LANDING (z_des descends at LAND_RATE) -> below LANDED_Z, or after LAND_TIMEOUT_S: throttle
cut, disarm, DONE. A mixin of `station.Station`, kept apart to keep files small.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from agent.config import Aim
from agent.errors import HardwareError
from ground_station import sticks
from ground_station.poses import Pose
from ground_station.referee import Referee, draw_intruder

HOLD_KP, HOLD_KD, HOLD_MAX = 1.0, 1.5, 1.0
"""position hold before the mission: a = -kp (r - r_hold) - kd v, |a| <= HOLD_MAX [m/s^2]"""
HOVER_TOL_M, HOVER_VZ, HOVER_HOLD_S = 0.1, 0.25, 0.5
LAND_RATE, LANDED_Z, LAND_TIMEOUT_S = 0.4, 0.08, 10.0


class FlightPhase(enum.StrEnum):
    WAITING = "waiting"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    LANDING = "landing"
    DONE = "done"


class FlightMixin:
    """The phase machine; needs the Station's vehicles, links, poses and telemetry."""

    def _hold(self, v, pose: Pose, z_des: float | None, frame: int) -> None:
        """(v.lock held) Position and altitude hold (takeoff, landing)."""
        if v.hold is None:
            v.hold = np.array(pose.pos)
        acc = -HOLD_KP * (np.array(pose.pos) - v.hold) - HOLD_KD * np.array(pose.vel)
        norm = float(np.hypot(*acc))
        if norm > HOLD_MAX:
            acc *= HOLD_MAX / norm
        cfg = v.cfg
        if z_des is not None:
            cfg = dataclasses.replace(cfg, altitude=dataclasses.replace(cfg.altitude,
                                                                        z_des=z_des))
        dt = max(0.0, pose.t - v.alt_t) if v.alt_t is not None else 0.0
        st = sticks.mix(cfg, acc, pose.yaw, pose.z, pose.vz, v.alt, dt)
        v.alt, v.alt_t = st.alt, pose.t
        self._send(v, st.channels, self.phase.value, frame)

    def _start_mission(self) -> None:
        t0 = self.t_now
        pos0 = np.array([self.vehicles[i].pose.pos for i in range(self.n)])
        aim = pos0 if self.scenario.intruder.aim is Aim.GUARDIAN else None
        r0, v = draw_intruder(self.scenario, self.opts.seed, aim)
        self.referee = Referee(self.scenario, r0, v)
        self.t0 = t0
        with self.phase_lock:
            self.phase = FlightPhase.MISSION
        self.tele.event("run_start", {
            "agents": self.n, "seed": self.opts.seed, "t0": t0, "src": "gs",
            "intruder": self.opts.intruder, "intruder_r0": list(map(float, r0)),
            "intruder_v": list(map(float, v)), "duration_s": self.duration})
        print(f"ground-station: mission started at mocap t = {t0:.2f} s for {self.duration:g} s",
              file=self.log, flush=True)

    def _all_hovering(self, now: float) -> bool:
        for v in self.vehicles.values():
            p = self._fresh_pose(v, now)
            if p is None or abs(p.z - v.cfg.altitude.z_des) > HOVER_TOL_M or abs(p.vz) > HOVER_VZ:
                return False
        return True

    def _all_landed(self, now: float) -> bool:
        return all((p := v.pose) is None or p.z < LANDED_Z for v in self.vehicles.values())

    def _arm_all(self, armed: bool) -> None:
        for v in self.vehicles.values():
            with v.lock:
                try:
                    v.link.arm(armed)
                except HardwareError:
                    self.c["serial_errors"] += 1

    def _step_phase(self, now: float, t_phase: float) -> float:
        """Advance the flight phase; returns the (possibly new) phase start time."""
        ph = self.phase
        if ph is FlightPhase.WAITING:
            tracked = all(self._fresh_pose(v, now) for v in self.vehicles.values())
            agents = (not self.opts.wait_agents or self.opts.bypass_agents
                      or set(range(self.n)) <= self.agents_alive)
            if tracked and agents:
                for v in self.vehicles.values():
                    with v.lock:
                        v.hold = np.array(v.pose.pos)
                        self._set_failsafe(v, None)
                self._arm_all(True)
                if self.opts.takeoff:
                    with self.phase_lock:
                        self.phase = FlightPhase.TAKEOFF
                    print("ground-station: armed, taking off", file=self.log, flush=True)
                else:
                    self._start_mission()
                return now
        elif ph is FlightPhase.TAKEOFF:
            if self._all_hovering(now):
                self.hover_since = self.hover_since or now
                if now - self.hover_since >= HOVER_HOLD_S:
                    self._start_mission()
                    return now
            else:
                self.hover_since = None
            if now - t_phase > self.opts.takeoff_timeout_s:
                print("ground-station: takeoff timed out: landing", file=self.log, flush=True)
                self.land("takeoff_timeout")
                return now
        elif ph is FlightPhase.MISSION:
            if self.t0 is not None and self.t_now - self.t0 >= self.duration:
                self.land("mission_end")
                return now
        elif ph is FlightPhase.LANDING:
            if self._all_landed(now) or now - t_phase > LAND_TIMEOUT_S:
                for v in self.vehicles.values():
                    with v.lock:
                        self._send(v, sticks.hold_channels(v.cfg, v.cfg.thro.min_us), "cut", -1)
                self._arm_all(False)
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
            self.t_land = self.t_now
        self.tele.event("run_end", self.summary(reason))
        if was is FlightPhase.WAITING:  # nothing flies: nothing to land
            self._arm_all(False)
            self.done.set()

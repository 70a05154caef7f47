"""The HIL plant: the vehicles a fake Motive tracks, flown by their transmitters' PPM. Pure numpy.

A stand-in for BLADE Nano QX quadrotors behind a Spektrum DX6, driven by the channel values the
fake Arduinos emit:

- planar: the sticks' acceleration, `sticks.accel_from_channels` (the exact inverse of the
  ground station's mapping, small angle, yaw-compensated), through the world's vehicle model
  `simulator.dynamics.step` with the scenario's (A3) saturation, actuation delay (Section IV-A:
  about 170 ms) and lag - the same model the simulator integrates;
- vertical: a_z = k_T (throttle - hover_true) - c_z v_z [m/s^2], with the true hover throttle a
  little off the configured one (the altitude hold's integrator has work to do); the floor at
  z = 0 stops a descent, and a vehicle below `airborne_z` does not move in the plane;
- heading: d psi/dt = k_psi (rudder - 1500) [rad/s], the Nano QX's rudder commands a yaw rate;
- a transmitter without PPM (never heard, or `silence`d: its Arduino unplugged or rebooting)
  leaves the motors off.

Initial state: the guardians' positions drawn as the world draws them (`default_rng(seed)`,
`initial_guardians`), at rest on the floor, headings uniform from a separate stream. The HIL
ground station takes off, hovers in place, then starts the mission, so at t = 0 the vehicles
are where the simulator starts them (formations at rest: static, random).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.config import Scenario
from ground_station import sticks
from ground_station.sticks import StickConfig
from simulator.dynamics import initial_state, step
from simulator.initial import initial_guardians


@dataclass(frozen=True)
class PlantConfig:
    rate_hz: float = 50.0
    """integration and mocap rate [Hz]"""
    thrust_per_us: float = 0.02
    """k_T: vertical acceleration per us of throttle above hover [m/s^2/us]"""
    vertical_damping: float = 1.0
    """c_z [1/s]"""
    hover_bias_us: float = 15.0
    """true hover throttle minus the configured one [us]"""
    yaw_rate_per_us: float = 0.01
    """k_psi [rad/s/us]"""
    airborne_z: float = 0.1
    """below this height a vehicle sits on the floor [m]"""


class Plant:
    """N vehicles, stepped at `cfg.rate_hz` with the latest PPM channels of each."""

    def __init__(self, scenario: Scenario, seed: int, stick_cfgs: list[StickConfig],
                 cfg: PlantConfig = PlantConfig()) -> None:
        self.scenario, self.cfg, self.sticks = scenario, cfg, stick_cfgs
        self.n = len(stick_cfgs)
        self.dt = 1.0 / cfg.rate_hz
        pos0, _vel0 = initial_guardians(scenario, np.random.default_rng(int(seed)))
        if pos0.shape[0] != self.n:
            raise ValueError(f"scenario has {pos0.shape[0]} guardians, the plant {self.n}")
        self.state = initial_state(pos0, np.zeros_like(pos0), scenario.vehicle, self.dt)
        self.z = np.zeros(self.n)
        self.vz = np.zeros(self.n)
        self.yaw = np.random.default_rng([int(seed), 0x9A]).uniform(-math.pi, math.pi, self.n)
        self.channels: list[list[int] | None] = [None] * self.n
        """latest PPM frame per vehicle; None: transmitter silent (motors off)"""
        self.t = 0.0
        self.ticks = 0

    def set_channels(self, vid: int, channels: list[int]) -> None:
        if 0 <= vid < self.n and len(channels) >= 4:
            self.channels[vid] = list(channels)

    def silence(self, vid: int) -> None:
        """Vehicle `vid`'s transmitter lost its trainer signal (its Arduino unplugged or
        rebooting): motors off, as with no PPM at all."""
        if 0 <= vid < self.n:
            self.channels[vid] = None

    def step(self) -> None:
        c, dt = self.cfg, self.dt
        acc = np.zeros((self.n, 2))
        az = np.zeros(self.n)
        for i, (cfg, ch) in enumerate(zip(self.sticks, self.channels, strict=True)):
            airborne = self.z[i] >= c.airborne_z
            if ch is None:
                az[i] = -9.80665 if self.z[i] > 0 else 0.0  # motors off
                continue
            hover = cfg.altitude.hover_us + c.hover_bias_us
            az[i] = c.thrust_per_us * (ch[sticks.THRO] - hover) - c.vertical_damping * self.vz[i]
            if airborne:
                acc[i] = sticks.accel_from_channels(cfg, ch, float(self.yaw[i]))
                self.yaw[i] += c.yaw_rate_per_us * (ch[sticks.RUDD] - sticks.CENTRE_US) * dt
        grounded = self.z < c.airborne_z
        before = self.state
        self.state = step(self.state, acc, self.scenario.vehicle, dt)
        if grounded.any():  # on the floor: no planar motion
            self.state.pos[grounded] = before.pos[grounded]
            self.state.vel[grounded] = 0.0
        self.z = self.z + self.vz * dt + 0.5 * az * dt * dt
        self.vz = self.vz + az * dt
        floor = self.z <= 0.0
        self.z[floor] = 0.0
        self.vz[floor] = np.maximum(self.vz[floor], 0.0)
        self.yaw = (self.yaw + math.pi) % (2 * math.pi) - math.pi
        self.t += dt
        self.ticks += 1

    def poses(self) -> list[tuple[np.ndarray, float]]:
        """[(x, y, z) [m, world], yaw [rad]] per vehicle."""
        return [(np.array([*self.state.pos[i], self.z[i]]), float(self.yaw[i]))
                for i in range(self.n)]

"""Stick mapping: the control law's planar acceleration -> transmitter channel pulse widths.

Pure numpy, per-vehicle frozen config. The chain (Section IV-A: "the control law ... is converted
to a desired stick input"):

1. a = (a_x, a_y) [m/s^2, world frame] from eq. (13) is rotated into the vehicle's heading frame,
   a_b = R(-psi) a, with psi the yaw from mocap [rad] (body x forward, y left, z up);
2. small-angle attitude for that acceleration: pitch theta = a_bx / g (nose down > 0 moves
   forward), roll phi = -a_by / g (right side down > 0 moves right) [rad], the tilt vector scaled
   down to `max_tilt_deg`;
3. each angle becomes a stick deflection d = angle / full_tilt in [-1, 1] and a pulse width
   us = 1500 + trim + (-1 if reversed else 1) * 500 d, clipped to the channel's [min_us, max_us];
4. throttle from an altitude hold (PID with a clamped, conditionally-frozen integrator), rudder
   from a yaw hold (P on the wrapped heading error, limited).

Channel order is Spektrum's: THRO, AILE, ELEV, RUDD, then fixed aux channels. `accel_from_channels`
is the exact inverse of steps 1-3 (up to clipping and 1 us rounding); the HIL plant uses it as the
vehicle's stick -> acceleration model.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

CENTRE_US = 1500.0
HALF_RANGE_US = 500.0
THRO, AILE, ELEV, RUDD = 0, 1, 2, 3
CHANNEL_NAMES = ("THRO", "AILE", "ELEV", "RUDD", "AUX1", "AUX2", "AUX3", "AUX4")


@dataclass(frozen=True)
class ChannelConfig:
    """One transmitter channel."""

    trim_us: float = 0.0
    """added to the 1500 us centre [us]"""
    reverse: bool = False
    """deflect the other way (servo reversing)"""
    min_us: int = 1000
    """lowest pulse width ever sent [us]"""
    max_us: int = 2000
    """highest pulse width ever sent [us]"""


@dataclass(frozen=True)
class AltitudeHold:
    """Throttle PID around a hover feed-forward: us = hover + kp e + ki int(e) - kd v_z."""

    z_des: float = 0.8
    """hover height above the mocap floor [m]"""
    hover_us: float = 1500.0
    """throttle that holds the vehicle's weight [us] (calibrate per vehicle)"""
    kp: float = 120.0
    """[us/m]"""
    ki: float = 40.0
    """[us/(m s)]"""
    kd: float = 80.0
    """[us/(m/s)], on the measured climb rate (no derivative kick when z_des changes)"""
    i_limit_us: float = 120.0
    """anti-windup: |ki * integral| <= i_limit_us [us]"""


@dataclass(frozen=True)
class YawHold:
    """Rudder: a P controller on the heading error (the Nano QX's rudder commands yaw rate)."""

    yaw_des_deg: float = 0.0
    kp: float = 150.0
    """[us/rad]"""
    max_us: float = 150.0
    """|rudder deflection| limit [us]"""


class FailsafeMode(enum.StrEnum):
    CUT = "cut"  # throttle at its minimum, others centred (the vehicle drops: only near the floor)
    HOVER = "hover"  # hover throttle, others centred (short gaps; drifts without mocap)
    LAND = "land"  # hover throttle + land_offset_us, others centred (a slow descent)


@dataclass(frozen=True)
class FailsafeConfig:
    mode: FailsafeMode = FailsafeMode.LAND
    land_offset_us: float = -60.0
    """throttle below hover while landing [us]"""


@dataclass(frozen=True)
class StickConfig:
    """Everything that maps one vehicle's commands to its transmitter channels."""

    full_tilt_deg: float = 30.0
    """roll/pitch angle the vehicle reaches at full stick (500 us from centre) [deg]"""
    max_tilt_deg: float = 20.0
    """largest tilt ever commanded [deg]; g tan(20 deg) = 3.6 m/s^2"""
    gravity: float = 9.80665
    thro: ChannelConfig = field(default_factory=lambda: ChannelConfig(max_us=1900))
    aile: ChannelConfig = field(default_factory=ChannelConfig)
    elev: ChannelConfig = field(default_factory=ChannelConfig)
    rudd: ChannelConfig = field(default_factory=ChannelConfig)
    aux: tuple[int, ...] = ()
    """fixed pulse widths of channels 5.. [us] (flight mode switches and the like)"""
    altitude: AltitudeHold = field(default_factory=AltitudeHold)
    yaw: YawHold = field(default_factory=YawHold)
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)

    @property
    def n_channels(self) -> int:
        return 4 + len(self.aux)

    def channel(self, k: int) -> ChannelConfig:
        return (self.thro, self.aile, self.elev, self.rudd)[k]


@dataclass(frozen=True)
class AltState:
    """The altitude hold's memory."""

    integral: float = 0.0
    """integral of the height error [m s]"""


@dataclass(frozen=True)
class Sticks:
    channels: tuple[int, ...]
    """pulse widths [us], Spektrum order"""
    roll: float
    """commanded roll [rad]"""
    pitch: float
    """commanded pitch [rad]"""
    alt: AltState


def wrap_angle(x):
    """Wrap to [-pi, pi) [rad]."""
    return (np.asarray(x, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


def tilt_from_accel(acc, yaw, gravity: float, max_tilt_rad: float):
    """Small-angle (roll, pitch) [rad] that produce the planar acceleration `acc` (..., 2)
    [m/s^2, world] for a vehicle at heading `yaw` [rad]; tilt vector limited to max_tilt_rad."""
    acc = np.asarray(acc, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    a_bx = c * acc[..., 0] + s * acc[..., 1]  # a_b = R(-psi) a
    a_by = -s * acc[..., 0] + c * acc[..., 1]
    pitch = a_bx / gravity  # theta = a_bx / g (small angle)
    roll = -a_by / gravity  # phi = -a_by / g
    denom = np.maximum(np.hypot(roll, pitch), max_tilt_rad)
    scale = np.divide(max_tilt_rad, denom, out=np.ones_like(denom), where=denom > 0)
    return roll * scale, pitch * scale


def accel_from_tilt(roll, pitch, yaw, gravity: float):
    """Inverse of `tilt_from_accel` (without the limit): planar acceleration [m/s^2, world]."""
    a_bx = gravity * np.asarray(pitch, dtype=float)
    a_by = -gravity * np.asarray(roll, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * a_bx - s * a_by, s * a_bx + c * a_by], axis=-1)  # a = R(psi) a_b


def deflection_to_us(deflection, ch: ChannelConfig):
    """Stick deflection in [-1, 1] -> pulse width [us] (float, clipped to the channel)."""
    sign = -1.0 if ch.reverse else 1.0
    us = CENTRE_US + ch.trim_us + sign * HALF_RANGE_US * np.asarray(deflection, dtype=float)
    return np.clip(us, ch.min_us, ch.max_us)


def us_to_deflection(us, ch: ChannelConfig):
    """Inverse of `deflection_to_us` (inside the clip range)."""
    sign = -1.0 if ch.reverse else 1.0
    return sign * (np.asarray(us, dtype=float) - CENTRE_US - ch.trim_us) / HALF_RANGE_US


def altitude_hold(cfg: AltitudeHold, thro: ChannelConfig, state: AltState, z: float, vz: float,
                  dt: float) -> tuple[float, AltState]:
    """Throttle [us] and the next state; dt [s] since the last call (0: no integration)."""
    e = cfg.z_des - z
    integral = state.integral
    unsat = cfg.hover_us + cfg.kp * e + cfg.ki * integral - cfg.kd * vz
    pushing_up, pushing_down = unsat >= thro.max_us and e > 0, unsat <= thro.min_us and e < 0
    if dt > 0 and not (pushing_up or pushing_down):  # conditional integration (anti-windup)
        integral += e * dt
    if cfg.ki > 0:
        lim = cfg.i_limit_us / cfg.ki
        integral = min(max(integral, -lim), lim)
    us = cfg.hover_us + cfg.kp * e + cfg.ki * integral - cfg.kd * vz
    return float(np.clip(us, thro.min_us, thro.max_us)), AltState(integral)


def yaw_hold(cfg: YawHold, rudd: ChannelConfig, yaw: float) -> float:
    """Rudder pulse width [us] that turns the vehicle toward yaw_des."""
    err = float(wrap_angle(math.radians(cfg.yaw_des_deg) - yaw))
    dev = min(max(cfg.kp * err, -cfg.max_us), cfg.max_us)
    return float(deflection_to_us(dev / HALF_RANGE_US, rudd))


def to_channels(values) -> tuple[int, ...]:
    """Round pulse widths to whole microseconds (the frame's unit)."""
    return tuple(int(round(float(v))) for v in values)


def mix(cfg: StickConfig, acc, yaw: float, z: float, vz: float, alt: AltState, dt: float
        ) -> Sticks:
    """One vehicle's channels for the commanded acceleration `acc` (2,) [m/s^2, world]."""
    roll, pitch = tilt_from_accel(acc, yaw, cfg.gravity, math.radians(cfg.max_tilt_deg))
    full = math.radians(cfg.full_tilt_deg)
    thr, alt = altitude_hold(cfg.altitude, cfg.thro, alt, z, vz, dt)
    values = [thr, deflection_to_us(roll / full, cfg.aile),
              deflection_to_us(pitch / full, cfg.elev), yaw_hold(cfg.yaw, cfg.rudd, yaw), *cfg.aux]
    return Sticks(to_channels(values), float(roll), float(pitch), alt)


def hold_channels(cfg: StickConfig, throttle_us: float) -> tuple[int, ...]:
    """Level attitude, rudder centred, the given throttle."""
    thr = min(max(throttle_us, cfg.thro.min_us), cfg.thro.max_us)
    centre = [float(deflection_to_us(0.0, ch)) for ch in (cfg.aile, cfg.elev, cfg.rudd)]
    return to_channels([thr, *centre, *cfg.aux])


def failsafe_channels(cfg: StickConfig) -> tuple[int, ...]:
    """What the host sends when a vehicle's commands or mocap go stale (and what it configures
    as the Arduino's own failsafe values)."""
    f = cfg.failsafe
    if f.mode is FailsafeMode.CUT:
        return hold_channels(cfg, cfg.thro.min_us)
    if f.mode is FailsafeMode.HOVER:
        return hold_channels(cfg, cfg.altitude.hover_us)
    return hold_channels(cfg, cfg.altitude.hover_us + f.land_offset_us)


def accel_from_channels(cfg: StickConfig, channels, yaw: float) -> np.ndarray:
    """The planar acceleration [m/s^2, world] the sticks command: the inverse of `mix`'s
    roll/pitch path, used by the HIL plant as the vehicle's stick -> acceleration model."""
    full = math.radians(cfg.full_tilt_deg)
    roll = us_to_deflection(channels[AILE], cfg.aile) * full
    pitch = us_to_deflection(channels[ELEV], cfg.elev) * full
    return accel_from_tilt(roll, pitch, yaw, cfg.gravity)

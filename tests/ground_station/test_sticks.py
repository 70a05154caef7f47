"""Stick mapping against worked examples (the arithmetic is written out), and its inverse."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ground_station import sticks
from ground_station.sticks import (
    AltitudeHold,
    AltState,
    ChannelConfig,
    FailsafeConfig,
    FailsafeMode,
    StickConfig,
    YawHold,
)

G = 9.80665
CFG = StickConfig(full_tilt_deg=30.0, max_tilt_deg=20.0, gravity=G, aux=(1500, 1900),
                  altitude=AltitudeHold(z_des=0.8, hover_us=1480, kp=120, ki=40, kd=80,
                                        i_limit_us=120),
                  yaw=YawHold(yaw_des_deg=0.0, kp=150, max_us=150))


def mix(acc, yaw=0.0, z=0.8, vz=0.0, cfg=CFG, alt=None, dt=0.0):
    return sticks.mix(cfg, np.asarray(acc, dtype=float), yaw, z, vz, alt or AltState(), dt)


def test_forward_acceleration_pitches_nose_down():
    # yaw 0, a = (0.980665, 0): pitch = a_x / g = 0.1 rad = 5.7296 deg; deflection =
    # 5.7296 / 30 = 0.19099; ELEV = 1500 + 500 * 0.19099 = 1595.49 -> 1595
    s = mix([0.1 * G, 0.0])
    assert s.pitch == 0.1 and abs(s.roll) < 1e-15
    assert s.channels[:4] == (1480, 1500, 1595, 1500)
    assert s.channels[4:] == (1500, 1900)  # aux passed through, Spektrum order kept


def test_yaw_compensation():
    # vehicle heading +y (yaw 90 deg), a = (1, 0) world: a_b = R(-90 deg) a = (0, -1), i.e. to
    # the vehicle's right: roll = -a_by / g = 1 / 9.80665 = 0.101972 rad = 5.8426 deg;
    # AILE = 1500 + 500 * 5.8426 / 30 = 1597.38 -> 1597; ELEV stays 1500.
    # Rudder: heading error 0 - 90 deg = -1.5708 rad * 150 = -235.6 us, limited to -150 -> 1350
    s = mix([1.0, 0.0], yaw=math.pi / 2)
    assert math.isclose(s.roll, 1 / G, rel_tol=1e-12)
    assert s.channels[:4] == (1480, 1597, 1500, 1350)


def test_reversal_and_trim():
    cfg = dataclasses.replace(CFG, elev=ChannelConfig(reverse=True),
                              aile=ChannelConfig(trim_us=10.0))
    # ELEV reversed: 1500 - 95.49 = 1404.51 -> 1405. AILE: a_y = +0.1 g at yaw 0 is to the left,
    # roll = -0.1 rad: 1500 + 10 - 95.49 = 1414.51 -> 1415
    s = mix([0.1 * G, 0.1 * G], cfg=cfg)
    assert s.channels[1:3] == (1415, 1405)


def test_tilt_limit_and_channel_limits():
    # a = (20, 0): pitch = 2.04 rad, scaled down to max_tilt 20 deg; 20 / 30 = 0.6667 ->
    # 1500 + 333.33 = 1833
    s = mix([20.0, 0.0])
    assert math.isclose(s.pitch, math.radians(20.0))
    assert s.channels[2] == 1833
    # a diagonal command keeps its direction: roll and pitch both 20 / sqrt(2) deg
    s = mix([20.0, -20.0])
    assert math.isclose(s.roll, s.pitch) and math.isclose(math.hypot(s.roll, s.pitch),
                                                          math.radians(20.0))
    # channel limits clip: a 30 deg full tilt with an ELEV max of 1700 us
    cfg = dataclasses.replace(CFG, elev=ChannelConfig(max_us=1700))
    assert mix([20.0, 0.0], cfg=cfg).channels[2] == 1700


def test_altitude_hold_pid():
    # z = 0.7 (e = 0.1 m), vz = -0.05, dt = 0.02: integral = 0.002 m s;
    # 1480 + 120 * 0.1 + 40 * 0.002 - 80 * (-0.05) = 1480 + 12 + 0.08 + 4 = 1496.08 -> 1496
    s = mix([0, 0], z=0.7, vz=-0.05, dt=0.02)
    assert s.channels[0] == 1496 and math.isclose(s.alt.integral, 0.002)
    # no integration without elapsed time
    assert mix([0, 0], z=0.7, dt=0.0).alt.integral == 0.0


def test_altitude_hold_anti_windup():
    # on the floor (z = 0, e = 0.8 m) for 100 s: the integrator stops at i_limit / ki = 3 m s
    alt = AltState()
    for _ in range(5000):
        s = mix([0, 0], z=0.0, alt=alt, dt=0.02)
        alt = s.alt
    assert math.isclose(alt.integral, 120 / 40)
    # and throttle is clipped at THRO max (1900 by default)
    assert s.channels[0] == 1480 + 96 + 120  # 1696: kp e = 96, ki I = 120 (below max)
    # saturated output: no integration while the output is pinned in the error's direction
    hot = dataclasses.replace(CFG, altitude=dataclasses.replace(CFG.altitude, kp=2000.0))
    s = mix([0, 0], z=0.0, cfg=hot, dt=0.02)
    assert s.channels[0] == CFG.thro.max_us and s.alt.integral == 0.0


def test_yaw_hold():
    # yaw 0.5 rad, target 0: error -0.5 rad * 150 us/rad = -75 -> 1425; wraps across pi
    assert mix([0, 0], yaw=0.5).channels[3] == 1425
    assert mix([0, 0], yaw=math.radians(350)).channels[3] == round(1500 + 150 * math.radians(10))


def test_failsafe_modes():
    def fs(mode):
        return sticks.failsafe_channels(
            dataclasses.replace(CFG, failsafe=FailsafeConfig(mode, land_offset_us=-60)))
    assert fs(FailsafeMode.CUT) == (1000, 1500, 1500, 1500, 1500, 1900)
    assert fs(FailsafeMode.HOVER) == (1480, 1500, 1500, 1500, 1500, 1900)
    assert fs(FailsafeMode.LAND) == (1420, 1500, 1500, 1500, 1500, 1900)


def test_broadcasts_over_vehicles():
    acc = np.array([[0.1 * G, 0.0], [0.0, 0.1 * G], [1.0, 1.0]])
    yaw = np.array([0.0, math.pi / 2, -0.3])
    roll, pitch = sticks.tilt_from_accel(acc, yaw, G, math.radians(20))
    for k in range(3):
        r, p = sticks.tilt_from_accel(acc[k], yaw[k], G, math.radians(20))
        assert math.isclose(roll[k], r, abs_tol=1e-15) and math.isclose(pitch[k], p, abs_tol=1e-15)
    assert np.allclose(sticks.accel_from_tilt(roll, pitch, yaw, G), acc)


@given(st.floats(-2.3, 2.3), st.floats(-2.3, 2.3), st.floats(-math.pi, math.pi))
def test_inverse_recovers_the_acceleration(ax, ay, yaw):
    # within the tilt limit (|a| <= 2.3 sqrt(2) = 3.25 < g tan(20 deg) ~ g 0.349 = 3.42) the
    # plant's inverse gets the command back, up to 1 us rounding:
    # 1 us = 30 deg / 500 = 1.047e-3 rad -> g * 1.047e-3 = 0.0103 m/s^2 per axis
    s = mix([ax, ay], yaw=yaw)
    back = sticks.accel_from_channels(CFG, s.channels, yaw)
    assert np.all(np.abs(back - [ax, ay]) <= 2 * 0.0103 * math.sqrt(2))

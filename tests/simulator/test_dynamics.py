"""simulator/dynamics.py: (A3), the delay line, the first-order lag, noise, exact integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from agent.config import VehicleConfig
from simulator.dynamics import delay_ticks, initial_state, step

DT = 0.02


def applied(states, dt=DT):
    """Acceleration applied during each tick, from consecutive velocities [m/s^2]."""
    return [(b.vel - a.vel) / dt for a, b in zip(states, states[1:], strict=False)]


def run(vehicle, cmds, pos=(0.0, 0.0), vel=(0.0, 0.0), dt=DT, noise=None):
    s = initial_state(np.array(pos, float), np.array(vel, float), vehicle, dt)
    out = [s]
    for k, c in enumerate(cmds):
        s = step(s, np.asarray(c, float), vehicle, dt, None if noise is None else noise[k])
        out.append(s)
    return out


@seed(3001)
@settings(max_examples=100, deadline=None)
@given(cmds=st.lists(st.tuples(st.floats(-40, 40), st.floats(-40, 40)), min_size=1,
                     max_size=30),
       u=st.floats(0.1, 10.0), lag=st.sampled_from([0.0, 0.05, 0.3]),
       delay=st.sampled_from([0.0, 0.04, 0.17]), sigma=st.sampled_from([0.0, 0.5, 50.0]))
def test_applied_acceleration_never_exceeds_u_max(cmds, u, lag, delay, sigma):
    veh = VehicleConfig(u_max=u, delay_s=delay, lag_s=lag, accel_noise=sigma)
    noise = np.random.default_rng(len(cmds)).normal(size=(len(cmds), 2))
    for a in applied(run(veh, cmds, noise=noise)):
        assert np.linalg.norm(a) <= u * (1 + 1e-9)  # (A3), rounding of (v1 - v0) / dt aside


def test_saturation_keeps_the_direction():
    s = run(VehicleConfig(u_max=2.0), [[30.0, 40.0]])
    assert np.allclose(applied(s)[0], [1.2, 1.6], rtol=1e-12)


@pytest.mark.parametrize("dt", [0.001, 0.02, 0.25])
def test_constant_acceleration_is_integrated_exactly(dt):
    a = np.array([0.3, -0.7])
    r0, v0 = np.array([1.0, 2.0]), np.array([-0.5, 0.25])
    n = int(round(2.0 / dt))
    s = run(VehicleConfig(u_max=1.0), [a] * n, r0, v0, dt)[-1]
    t = n * dt
    assert np.allclose(s.pos, r0 + v0 * t + 0.5 * a * t * t, rtol=1e-12, atol=1e-12)
    assert np.allclose(s.vel, v0 + a * t, rtol=1e-12, atol=1e-12)


def test_one_tick_is_a_zero_order_hold():
    s = run(VehicleConfig(u_max=5.0), [[1.0, 2.0]], (0.5, 0.0), (1.0, -1.0), 0.1)[-1]
    assert np.allclose(s.pos, [0.5 + 0.1 + 0.005, -0.1 + 0.01])
    assert np.allclose(s.vel, [1.1, -0.8])


# 0.17 / 0.02 = 8.5 rounds half to even: the testbed's 170 ms is simulated as 160 ms at dt = 0.02
@pytest.mark.parametrize("delay,ticks", [(0.0, 0), (0.02, 1), (0.1, 5), (0.17, 8), (0.009, 0)])
def test_delay_line_shifts_commands_by_whole_ticks(delay, ticks):
    veh = VehicleConfig(u_max=100.0, delay_s=delay)
    assert delay_ticks(veh, DT) == ticks == int(round(delay / DT))
    cmds = [[k + 1.0, 0.0] for k in range(20)]
    acc = [a[0] for a in applied(run(veh, cmds))]
    expect = [0.0] * ticks + [c[0] for c in cmds][: 20 - ticks]
    assert acc == pytest.approx(expect, abs=1e-9)


def test_first_order_lag_is_exact_for_a_held_command():
    tau = 0.15
    veh = VehicleConfig(u_max=10.0, lag_s=tau)
    states = run(veh, [[2.0, -1.0]] * 30)
    for k, s in enumerate(states[1:], start=1):
        expect = np.array([2.0, -1.0]) * (1 - math.exp(-k * DT / tau))
        assert np.allclose(s.acc, expect, rtol=1e-12)
    # and it is independent of the tick length at the same time
    fine = run(veh, [[2.0, -1.0]] * 60, dt=DT / 2)
    assert np.allclose(fine[-1].acc, states[-1].acc, rtol=1e-12)


def test_delay_then_lag():
    veh = VehicleConfig(u_max=10.0, delay_s=0.04, lag_s=0.1)
    states = run(veh, [[1.0, 0.0]] * 10)
    acc = [s.acc[0] for s in states[1:]]
    assert acc[:2] == [0.0, 0.0]
    assert acc[2:] == pytest.approx([1 - math.exp(-k * DT / 0.1) for k in range(1, 9)])


def test_noise_is_scaled_and_saturated_and_ignored_when_off():
    z = np.array([[0.5, -2.0]])
    s = run(VehicleConfig(u_max=10.0, accel_noise=0.2), [[1.0, 1.0]], noise=z)
    assert np.allclose(applied(s)[0], [1.1, 0.6])
    s = run(VehicleConfig(u_max=1.0, accel_noise=100.0), [[0.0, 0.0]], noise=z)
    assert np.linalg.norm(applied(s)[0]) == pytest.approx(1.0)  # (A3) after the noise
    s = run(VehicleConfig(u_max=10.0, accel_noise=0.0), [[1.0, 1.0]], noise=z)
    assert np.allclose(applied(s)[0], [1.0, 1.0])


def test_batches_broadcast_and_inputs_are_not_mutated():
    rng = np.random.default_rng(99)
    veh = VehicleConfig(u_max=1.5, delay_s=0.06, lag_s=0.05, accel_noise=0.3)
    pos, vel = rng.normal(size=(3, 4, 2)), rng.normal(size=(3, 4, 2))
    cmds = 3 * rng.normal(size=(12, 3, 4, 2))
    noise = rng.normal(size=(12, 3, 4, 2))
    s = initial_state(pos, vel, veh, DT)
    assert s.pipe.shape == (3, 3, 4, 2)
    for k in range(12):
        before = (s.pos.copy(), s.vel.copy(), s.acc.copy(), s.pipe.copy(), cmds[k].copy())
        s2 = step(s, cmds[k], veh, DT, noise[k])
        assert all(np.array_equal(x, y) for x, y in
                   zip(before, (s.pos, s.vel, s.acc, s.pipe, cmds[k]), strict=True))
        s = s2
    for i in range(3):
        for j in range(4):
            one = initial_state(pos[i, j], vel[i, j], veh, DT)
            for k in range(12):
                one = step(one, cmds[k, i, j], veh, DT, noise[k, i, j])
            assert np.array_equal(one.pos, s.pos[i, j]) and np.array_equal(one.vel, s.vel[i, j])

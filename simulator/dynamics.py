"""The vehicle model the world integrates: a planar double integrator with (A3) and latency.

Pure numpy, broadcasting over leading batch axes, used unchanged by the world process (one swarm)
and by the Monte Carlo engine (trials x guardians). Per tick of length dt:

1. the command is saturated to ||a|| <= u_max (A3);
2. it enters a pure delay line of round(delay_s / dt) ticks (Section IV-A: about 170 ms);
3. a first-order lag with time constant lag_s acts on the delayed command (exact discretization);
4. additive Gaussian noise (std accel_noise per axis) is added and (A3) applied again;
5. position and velocity advance exactly for a constant acceleration over the tick (zero-order
   hold): r += v dt + a dt^2 / 2, v += a dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.config import VehicleConfig
from agent.control import saturate


@dataclass(frozen=True)
class VehicleState:
    """State of a batch of vehicles; every array has leading batch shape B."""

    pos: np.ndarray
    """(B..., 2) [m]"""
    vel: np.ndarray
    """(B..., 2) [m/s]"""
    acc: np.ndarray
    """(B..., 2) acceleration applied during the last tick [m/s^2] (the lag's state)"""
    pipe: np.ndarray
    """(D, B..., 2) commands in the delay line, oldest first"""


def delay_ticks(vehicle: VehicleConfig, dt: float) -> int:
    return int(round(vehicle.delay_s / dt))


def initial_state(pos: np.ndarray, vel: np.ndarray, vehicle: VehicleConfig, dt: float
                  ) -> VehicleState:
    pos = np.array(pos, dtype=float)
    vel = np.array(vel, dtype=float)
    d = delay_ticks(vehicle, dt)
    return VehicleState(pos, vel, np.zeros_like(pos), np.zeros((d, *pos.shape)))


def step(state: VehicleState, cmd: np.ndarray, vehicle: VehicleConfig, dt: float,
         noise: np.ndarray | None = None, *, inplace: bool = False) -> VehicleState:
    """Advance every vehicle by one tick under its commanded acceleration `cmd` (B..., 2).

    `noise`: (B..., 2) standard normal draws (scaled here by accel_noise), or None.
    `inplace`: write the new position and velocity into `state`'s arrays (the Monte Carlo
    engine's per-tick step, which allocates nothing for them) instead of new ones; the
    returned state shares them. The arithmetic, so every bit of the result, is the same.
    """
    u = vehicle.u_max
    a_cmd = saturate(cmd, u)  # (A3)
    if state.pipe.shape[0] > 0:  # pure delay line
        a_in = state.pipe[0]
        pipe = np.concatenate([state.pipe[1:], a_cmd[None]], axis=0)
    else:
        a_in, pipe = a_cmd, state.pipe
    if vehicle.lag_s > 0:  # first-order lag, exact for a held input
        k = 1.0 - math.exp(-dt / vehicle.lag_s)
        a = state.acc + k * (a_in - state.acc)
    else:
        a = a_in
    a_eff = a
    if noise is not None and vehicle.accel_noise > 0:
        a_eff = saturate(a + vehicle.accel_noise * noise, u)
    if not inplace:
        pos = state.pos + state.vel * dt + 0.5 * a_eff * dt * dt
        vel = state.vel + a_eff * dt
        return VehicleState(pos, vel, a, pipe)
    # The same two lines into state.pos and state.vel, with the same roundings: a dt is
    # computed once, for v += a dt and for the a dt^2 / 2 term, since ((0.5 a) dt) dt and
    # (a dt) (0.5 dt) are one real number whenever halving is exact (a dt not subnormal).
    pos, vel = state.pos, state.vel
    term = np.multiply(vel, dt)
    pos += term  # r + v dt
    a_dt = np.multiply(a_eff, dt)
    np.multiply(a_dt, 0.5 * dt, out=term)
    pos += term  # (r + v dt) + a dt^2 / 2
    vel += a_dt  # v + a dt
    return VehicleState(pos, vel, a, pipe)

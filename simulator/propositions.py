"""The pursuit phase of Section III by simulation: Props. 1 and 2 with the project's law and model.

A pursuit phase starts at t0 with the target at distance rho_p (the moment (A2) reveals it) and
lasts while it stays within rho_a. The pursuer runs eq. (5) through `agent.control.pursuit_force`
and moves by `simulator.dynamics.step` (A3, exact zero-order hold); the target flies straight at
constant speed. Units are nondimensional: u_max = 1, rho_a = 1, rho_p = alpha, so c is the gain
ratio c rho_a / u_max, b stands for b sqrt(rho_a / u_max) and a time for t sqrt(u_max / rho_a).

`tests/agent/test_propositions.py` checks Props. 1, 2 and Cor. 1 with these functions;
`bench/theory_tables.py` prints the tables of docs/theory.md ("What the tests found") from them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agent import theory
from agent.config import VehicleConfig
from agent.control import pursuit_force
from simulator.dynamics import initial_state, step

U_MAX = 1.0
"""u_max of (A3) in the nondimensional units [1]"""
RHO_A = 1.0
"""rho_a of (A1) in the nondimensional units [1]"""


def pursue(r_tp0, v_tp0, c, b, *, dt, t_max, v_p0=None, settle=False, delay=0.0):
    """Run pursuit phases from t0 for a batch; per-element gains c, b broadcast to the batch.

    Returns (sup_dist, escaped, captured): the largest ||r_T/P|| sampled over the horizon,
    whether it exceeded rho_a, and (with `settle`) whether the proof's energy
    V = |r|^2 / 2 + |v|^2 / (2c) is below rho_a^2 / 2 at the end (inside rho_a V never grows,
    so that is capture for all later t); with `settle` the run stops once every element is
    escaped or captured (not with a `delay` [s] of actuation, where V may grow). Eq. (5)
    depends on c and b only through p = c r and q = b v, so per-element gains are passed as
    pursuit_force(c r, b v, 1, 1, u_max), the same arithmetic.
    """
    r_tp0 = np.asarray(r_tp0, float)
    shape = r_tp0.shape[:-1]
    c = np.broadcast_to(np.asarray(c, float), shape)[..., None]
    b = np.broadcast_to(np.asarray(b, float), shape)[..., None]
    v_p0 = np.zeros(r_tp0.shape) if v_p0 is None else np.asarray(v_p0, float)
    veh = VehicleConfig(u_max=U_MAX, delay_s=delay)
    guard = initial_state(np.zeros(r_tp0.shape), v_p0, veh, dt)
    r_t, v_t = r_tp0.copy(), np.asarray(v_tp0, float) + v_p0
    sup = np.linalg.norm(r_tp0, axis=-1)
    captured = np.zeros(shape, bool)
    n = int(round(t_max / dt))
    for k in range(1, n + 1):
        f = pursuit_force(c * (r_t - guard.pos), b * (v_t - guard.vel), 1.0, 1.0, U_MAX)  # eq. (5)
        guard = step(guard, f, veh, dt)
        r_t = r_t + v_t * dt
        r = r_t - guard.pos
        sup = np.maximum(sup, np.linalg.norm(r, axis=-1))
        if settle and k % 50 == 0:
            v = v_t - guard.vel
            energy = 0.5 * np.sum(r * r, -1) + np.sum(v * v, -1) / (2 * c[..., 0])
            captured = (sup <= RHO_A) & (energy <= 0.5 * RHO_A**2)
            if np.all(captured | (sup > RHO_A)):
                break
    return sup, sup > RHO_A, captured


def through_the_guardian(alpha, gamma, rng):
    """Prop. 1's easiest case: a target at distance rho_p flying straight at a guardian at rest.

    Returns (r_T/P(t0), v_T/P(t0)) of shape (..., 2) for the broadcast shape of alpha and Gamma:
    speed v_T of eq. (2), the direction of the line drawn at random from `rng`.
    """
    alpha, gamma = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(gamma, float))
    v_t = theory.v_t_of(gamma, U_MAX, RHO_A, alpha * RHO_A)
    th = 2 * np.pi * rng.random(gamma.shape)
    e = np.stack([np.cos(th), np.sin(th)], -1)
    return alpha[..., None] * RHO_A * e, -np.asarray(v_t)[..., None] * e


def random_encounters(n, speed, rng):
    """Targets entering the rho_p circle: r_T/P(t0) on it, v_T/P(t0) pointing inward.

    Returns (rhat, v): n unit vectors (times rho_p, the start) and velocities of the given
    speeds, at a uniform angle in [-pi/2, pi/2) from -rhat. Every 8th encounter is radial
    (through the pursuer, the worst case for weak damping).
    """
    th = 2 * np.pi * rng.random(n)
    rhat = np.stack([np.cos(th), np.sin(th)], -1)
    phi = np.pi * (rng.random(n) - 0.5)  # angle from -rhat, so that r . v <= 0
    phi[::8] = 0.0
    c, s = np.cos(phi), np.sin(phi)
    vdir = -np.stack([c * rhat[:, 0] - s * rhat[:, 1], s * rhat[:, 0] + c * rhat[:, 1]], -1)
    return rhat, np.asarray(speed)[..., None] * vdir


def entry_directions(n):
    """n entry directions of v_T/P(t0) for r_T/P(t0) along +x, radial (0) to tangential (pi/2).

    By symmetry these cover every entering encounter: rotating the picture changes nothing,
    and mirroring it maps an angle phi from -rhat to -phi. Returns (n, 2) unit vectors.
    """
    phi = np.linspace(0.0, np.pi / 2, n)
    return np.stack([-np.cos(phi), -np.sin(phi)], -1)


def refine(event: Callable[[np.ndarray], np.ndarray], lo, hi, *, rounds: int, points: int = 41,
           name: str = "event"):
    """Bracket the first grid value at which `event` holds, refined `rounds` times.

    `event(grid)` takes values of shape (S..., points), rising along the last axis, and returns
    a bool array of that shape. Each round puts `points` values on [lo, hi] and keeps
    [the last value before the first event, the first event]; the bracket is (hi - lo) /
    (points - 1)^rounds wide. An event between two grid values before the first one seen is
    missed. Returns (lo, hi), floats for scalar lo and hi, arrays of shape S otherwise.
    Raises ValueError if some row has no event up to hi.
    """
    lo, hi = np.broadcast_arrays(np.asarray(lo, float), np.asarray(hi, float))
    for _ in range(rounds):
        grid = np.linspace(lo, hi, points, axis=-1)
        hit = event(grid)
        if not np.all(hit.any(-1)):
            raise ValueError(f"no {name} up to {np.max(hi)}: raise hi")
        i = np.argmax(hit, -1)[..., None]
        lo = np.take_along_axis(grid, np.maximum(i - 1, 0), -1)[..., 0]
        hi = np.take_along_axis(grid, i, -1)[..., 0]
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def prop1_threshold(alpha, cf, b, rng, *, lo=0.9, hi=3.0, rounds=3, dt=1e-3, delay=0.0,
                    t_max=None):
    """Prop. 1's empirical capture threshold in Gamma: (largest Gamma escaped, smallest captured).

    A guardian at rest, the target's line through it (`through_the_guardian`), gain ratio cf
    (c = cf u_max / rho_a), damping b, actuation `delay`, tick `dt`; alpha, cf and b broadcast
    to a shape S of independent searches, each a `refine` of Gamma in [lo, hi]. Without a
    delay capture is decided by the proof's energy (`pursue(settle=True)`, horizon 30); with
    one the whole horizon (15) decides. Raises ValueError if an encounter is undecided at the
    horizon or capture is not monotone in Gamma on a grid.
    """
    alpha, cf, b = np.broadcast_arrays(*(np.asarray(x, float) for x in (alpha, cf, b)))
    lo, hi = (np.broadcast_to(np.asarray(x, float), cf.shape) for x in (lo, hi))
    alpha, cf, b = alpha[..., None], cf[..., None], b[..., None]  # the grid's axis
    c = cf * U_MAX / RHO_A

    def captured_at(gamma):
        r0, v0 = through_the_guardian(alpha, gamma, rng)
        if delay:  # no energy argument: the whole horizon decides
            escaped = pursue(r0, v0, c, b, dt=dt, t_max=t_max or 15.0, delay=delay)[1]
            captured = ~escaped
        else:
            _, escaped, captured = pursue(r0, v0, c, b, dt=dt, t_max=t_max or 30.0, settle=True)
        if not np.all(escaped | captured):
            raise ValueError("undecided encounters: lengthen the horizon")
        if np.any(np.diff(captured.astype(int), axis=-1) < 0):
            raise ValueError("capture is not monotone in Gamma")
        return captured

    return refine(captured_at, lo, hi, rounds=rounds, name="capture")


def escape_fractions(cf, b, n, rng, *, alpha=0.5, dt=5e-3, t_max=20.0):
    """Prop. 2 as stated: how many of n random entering encounters within v0 of eq. (6) escape.

    The encounters (`random_encounters`, ||v_T/P(t0)|| = v0 sqrt(U), U uniform, so uniform in
    the disk of radius v0) are drawn once from `rng` and flown in every cell of the broadcast
    shape S of cf (c = cf u_max / rho_a) and b: common random numbers. Returns (fraction, sup)
    of shape S: the escape fraction within the horizon and the largest excursion [rho_a].
    """
    cf, b = np.broadcast_arrays(np.asarray(cf, float), np.asarray(b, float))
    v0 = theory.v0_physical(U_MAX, RHO_A, alpha * RHO_A)
    rhat, v = random_encounters(n, v0 * np.sqrt(rng.random(n)), rng)
    shape = (*cf.shape, n, 2)
    r0 = np.broadcast_to(alpha * RHO_A * rhat, shape)
    sup, escaped, _ = pursue(r0, np.broadcast_to(v, shape), cf[..., None] * U_MAX / RHO_A,
                             b[..., None], dt=dt, t_max=t_max)
    return escaped.mean(-1), sup.max(-1)


def critical_speeds(cf, b, *, alpha=0.5, directions=5, lo=0.0, hi=3.0, rounds=3, points=41,
                    dt=5e-3, t_max=100.0):
    """The largest ||v_T/P(t0)|| that is always captured, worst over entry directions [v0].

    For every cell of the broadcast shape S of cf (c = cf u_max / rho_a) and b and each of
    `directions` entry directions (`entry_directions`), a `refine` of the speed in units of
    v0 of eq. (6) over [lo, hi] for the first speed that escapes; capture is the proof's
    energy certificate (`pursue(settle=True)`), so it holds for all later t. Returns the
    brackets (captured, escaped) of shape (S..., directions): the critical speed of a cell is
    the smallest lower end over its directions. No random draws. Raises ValueError if an
    encounter is undecided at the horizon `t_max`.
    """
    cf, b = (x[..., None, None] for x in np.broadcast_arrays(np.asarray(cf, float),
                                                             np.asarray(b, float)))
    v0 = theory.v0_physical(U_MAX, RHO_A, alpha * RHO_A)
    e = entry_directions(directions)[:, None, :]  # (D, 1, 2)

    def escaped_at(speed):  # (S..., D, points) in units of v0
        shape = (*speed.shape, 2)
        r0 = np.broadcast_to(np.array([alpha * RHO_A, 0.0]), shape)
        _, escaped, captured = pursue(r0, np.broadcast_to(speed[..., None] * v0 * e, shape),
                                      cf * U_MAX / RHO_A, b, dt=dt, t_max=t_max, settle=True)
        if not np.all(escaped | captured):
            raise ValueError("undecided encounters: lengthen the horizon")
        return escaped

    lo = np.broadcast_to(np.asarray(lo, float), (*cf.shape[:-2], directions))
    return refine(escaped_at, lo, np.broadcast_to(hi, lo.shape), rounds=rounds, points=points,
                  name="escape")

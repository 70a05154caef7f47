"""Initial conditions: the guardians' formation and the intruder's straight line.

Modelling choices the paper leaves open (see docs/modelling.md):

- Orbit formation (Fig. 4, Fig. 5): every guardian moves on an orbit of the saturated central
  force of eq. (9) with closest distance R_min and speed v_max there. Its phase along the orbit
  is uniform in time over one pericentre-to-pericentre period, the orbit's orientation is uniform
  in [0, 2 pi), and its sense of rotation is the scenario's `spin` (random: a fair coin per
  guardian). Guardians are independent of each other (collisions are ignored, as in Section
  III-C).
- Static formation: guardians at rest, evenly spaced on a ring of radius `ring_radius`.
- Random formation: guardians at rest, uniform in the disk of radius `ring_radius`.
- Intruder: constant velocity v_T, heading uniform in [0, 2 pi) unless configured, on a line
  through O (or through a guardian's initial position, the easiest case of Prop. 1's proof),
  offset by `miss_distance`, passing the aim point at a time uniform in `arrival_window_s`.

Every draw comes from the `numpy.random.Generator` passed in, in a fixed order, so a seed fixes
the run. `shape` adds leading batch axes (trials) for the Monte Carlo engine.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from agent.config import Aim, Formation, Scenario, Spin
from agent.control import central_force

#: body id of the intruder (guardians are 0..N-1)
INTRUDER_ID = 1000


def orbit_parameters(scenario: Scenario) -> tuple[float, float]:
    """(R_min, v_max) of the orbit formation, from the scenario or from (eps, omega)."""
    w = scenario.swarm
    if w.r_min is not None:
        return w.r_min, w.v_max
    from agent import theory  # (eps, omega) -> (R_min, v_max), Remark 2

    p, g = scenario.perception, scenario.gains
    u_c = g.u_center if g.u_center is not None else scenario.vehicle.u_max
    return theory.orbit_from_eps_omega(w.eps, w.omega, v_t=scenario.v_t, u_max=u_c,
                                       rho_p=p.rho_p, rho_a=p.rho_a)


def center_saturation(scenario: Scenario) -> float:
    g = scenario.gains
    return g.u_center if g.u_center is not None else scenario.vehicle.u_max


@lru_cache(maxsize=256)
def orbit_table(r_min: float, v_max: float, u_c: float, k_center: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities at uniform times over one radial period of the orbit that
    starts at (r_min, 0) with velocity (0, v_max) under eq. (9): (K, 2) and (K, 2)."""
    circular = r_min >= v_max * v_max / u_c * (1 - 1e-9) and r_min > 0
    if circular or v_max == 0:
        return np.array([[r_min, 0.0]]), np.array([[0.0, v_max]])
    # radial period bound: out to apocentre and back at deceleration >= u_c near the ends
    t_est = 4.0 * v_max / u_c + 2.0 * math.pi * max(r_min, 1e-6) / max(v_max, 1e-9)
    steps = 4000
    h = t_est / steps
    r = np.array([r_min, 0.0])
    v = np.array([0.0, v_max])
    pos, vel = [r.copy()], [v.copy()]
    dist_prev, falling = r_min, False
    for _ in range(4 * steps):
        a = central_force(r, k_center, u_c)
        v_half = v + 0.5 * h * a
        r = r + h * v_half
        v = v_half + 0.5 * h * central_force(r, k_center, u_c)
        dist = float(np.hypot(*r))
        if dist < dist_prev:
            falling = True
        elif falling and dist > dist_prev:  # passed the next pericentre
            break
        dist_prev = dist
        pos.append(r.copy())
        vel.append(v.copy())
    return np.array(pos), np.array(vel)


def _rotate(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1]], axis=-1)


def initial_guardians(scenario: Scenario, rng: np.random.Generator, shape: tuple[int, ...] = ()
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Guardians' positions and velocities at t = 0: (*shape, N, 2) each."""
    w = scenario.swarm
    n = w.n
    full = (*shape, n)
    if w.formation is Formation.STATIC:
        ang = 2.0 * math.pi * np.arange(n) / n
        ring = w.ring_radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        return np.broadcast_to(ring, (*full, 2)).copy(), np.zeros((*full, 2))
    if w.formation is Formation.RANDOM:
        rad = w.ring_radius * np.sqrt(rng.random(full))
        ang = 2.0 * math.pi * rng.random(full)
        return np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1), np.zeros((*full, 2))
    r_min, v_max = orbit_parameters(scenario)
    pos_t, vel_t = orbit_table(float(r_min), float(v_max), center_saturation(scenario),
                               scenario.gains.k_center)
    k = rng.integers(0, len(pos_t), size=full)
    theta = 2.0 * math.pi * rng.random(full)
    if w.spin is Spin.RANDOM:
        sign = np.where(rng.random(full) < 0.5, -1.0, 1.0)
    else:
        sign = np.full(full, 1.0 if w.spin is Spin.CCW else -1.0)
    mirror = np.stack([np.ones(full), sign], axis=-1)  # reflect y: clockwise orbits
    pos = _rotate(pos_t[k] * mirror, theta)
    vel = _rotate(vel_t[k] * mirror, theta)
    return pos, vel


def intruder_line(scenario: Scenario, rng: np.random.Generator, guardians_pos0: np.ndarray,
                  shape: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """The intruder's position at t = 0 and its constant velocity: (*shape, 2) each."""
    i = scenario.intruder
    if i.heading_deg is None:
        heading = 2.0 * math.pi * rng.random(shape)
    else:
        heading = np.full(shape, math.radians(i.heading_deg))
    if i.arrival_s is None:
        lo, hi = i.arrival_window_s
        arrival = lo + (hi - lo) * rng.random(shape)
    else:
        arrival = np.full(shape, i.arrival_s)
    unit = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    normal = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
    if i.aim is Aim.GUARDIAN:
        aim = np.asarray(guardians_pos0)[..., i.aim_guardian, :]
    else:
        aim = np.zeros((*shape, 2))
    v = scenario.v_t * unit
    r0 = aim + i.miss_distance * normal - v * arrival[..., None]
    return r0, v

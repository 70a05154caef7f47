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
  That is the placement of every intruder table copy; its strategy (`agent.intruders`) turns
  it into one or more courses and flies them.

Every draw comes from the `numpy.random.Generator` passed in, in a fixed order, so a seed fixes
the run. Per seed the order is: guardians (orbit: phase, orientation, spin coin; random formation:
radius, angle; static: nothing), then each intruder table copy in order (heading, then arrival
time, each only where the scenario leaves it open). Every variate is a uniform number in
[0, 1) that `place_*` maps onto the scenario, so the variates of a seed do not depend on the
orbit: the Monte Carlo engine draws them once per seed (`draw_guardians`, `draw_intruders`)
and places them on many orbits at once. `shape` adds leading batch axes (trials).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from agent.config import Aim, Formation, IntruderConfig, Scenario, Spin
from agent.intruders import Intruders, IntruderState, Placement

#: samples per pericentre-to-pericentre period in `orbit_table` (phase resolution)
ORBIT_SAMPLES = 2000


def orbit_parameters(scenario: Scenario) -> tuple[float, float]:
    """(R_min, v_max) of the orbit formation, from the scenario or from (eps, omega)."""
    w = scenario.swarm
    if w.r_min is not None:
        return w.r_min, w.v_max
    from agent import theory  # (eps, omega) -> (R_min, v_max), Remark 2

    p = scenario.perception
    return theory.orbit_from_eps_omega(w.eps, w.omega, v_t=scenario.v_t,
                                       u_max=center_saturation(scenario), rho_p=p.rho_p,
                                       rho_a=p.rho_a)


def center_saturation(scenario: Scenario) -> float:
    """The saturation of F_center in eq. (9) [m/s^2] (u_center, else the vehicle's u_max)."""
    g = scenario.gains
    return g.u_center if g.u_center is not None else scenario.vehicle.u_max


def _force(x: float, y: float, k: float, u: float) -> tuple[float, float]:
    """eq. (9) for one point in plain floats (same formula as `agent.control.central_force`)."""
    r = math.hypot(x, y)
    if k * r <= u:
        return -k * x, -k * y
    return -u * x / r, -u * y / r


@lru_cache(maxsize=1024)
def orbit_table(r_min: float, v_max: float, u_c: float, k_center: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] and velocities [m/s] at uniform times over one radial period of the orbit
    that starts at (r_min, 0) with velocity (0, v_max) under eq. (9): (K, 2) and (K, 2).

    Velocity Verlet (symplectic, energy error O(h^2)) with ORBIT_SAMPLES steps per estimated
    period; the table ends at the next pericentre (for a radial orbit, R_min = 0, that is half
    an oscillation; orientation is uniform, so half is enough). A circular orbit,
    R_min = v_max^2 / u_c, is one point: every phase of it is a rotation.
    """
    circular = r_min >= v_max * v_max / u_c * (1 - 1e-9) and r_min > 0
    if circular or v_max == 0:
        return np.array([[r_min, 0.0]]), np.array([[0.0, v_max]])
    # radial period bound: out to apocentre and back at deceleration >= u_c near the ends
    t_est = 4.0 * v_max / u_c + 2.0 * math.pi * max(r_min, 1e-6) / max(v_max, 1e-9)
    h = t_est / ORBIT_SAMPLES
    x, y, vx, vy = r_min, 0.0, 0.0, v_max
    ax, ay = _force(x, y, k_center, u_c)
    pos, vel = [(x, y)], [(vx, vy)]
    dist_prev, falling = r_min, False
    for _ in range(4 * ORBIT_SAMPLES):
        vx += 0.5 * h * ax
        vy += 0.5 * h * ay
        x += h * vx
        y += h * vy
        ax, ay = _force(x, y, k_center, u_c)
        vx += 0.5 * h * ax
        vy += 0.5 * h * ay
        dist = math.hypot(x, y)
        if dist < dist_prev:
            falling = True
        elif falling and dist > dist_prev:  # passed the next pericentre
            break
        dist_prev = dist
        pos.append((x, y))
        vel.append((vx, vy))
    return np.array(pos), np.array(vel)


def _rotate(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1]], axis=-1)


def draw_guardians(scenario: Scenario, rng: np.random.Generator, shape: tuple[int, ...] = ()
                   ) -> dict[str, np.ndarray]:
    """The guardians' uniform variates in [0, 1), (*shape, N) each, in the seed's draw order."""
    w = scenario.swarm
    full = (*shape, w.n)
    if w.formation is Formation.STATIC:
        return {}
    if w.formation is Formation.RANDOM:
        return {"radius": rng.random(full), "angle": rng.random(full)}
    draws = {"phase": rng.random(full), "theta": rng.random(full)}
    if w.spin is Spin.RANDOM:
        draws["spin"] = rng.random(full)
    return draws


def place_guardians(scenario: Scenario, draws: dict[str, np.ndarray],
                    shape: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] and velocities [m/s] at t = 0 from the variates: (*shape, N, 2) each."""
    w = scenario.swarm
    if w.formation is Formation.STATIC:
        ang = 2.0 * math.pi * np.arange(w.n) / w.n
        ring = w.ring_radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        full = (*shape, w.n)
        return np.broadcast_to(ring, (*full, 2)).copy(), np.zeros((*full, 2))
    if w.formation is Formation.RANDOM:
        rad = w.ring_radius * np.sqrt(draws["radius"])
        ang = 2.0 * math.pi * draws["angle"]
        pos = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
        return pos, np.zeros_like(pos)
    r_min, v_max = orbit_parameters(scenario)
    pos_t, vel_t = orbit_table(float(r_min), float(v_max), center_saturation(scenario),
                               scenario.gains.k_center)
    k = np.minimum((draws["phase"] * len(pos_t)).astype(np.int64), len(pos_t) - 1)
    theta = 2.0 * math.pi * draws["theta"]
    if w.spin is Spin.RANDOM:
        sign = np.where(draws["spin"] < 0.5, -1.0, 1.0)
    else:
        sign = np.full(theta.shape, 1.0 if w.spin is Spin.CCW else -1.0)
    mirror = np.stack([np.ones(theta.shape), sign], axis=-1)  # reflect y: clockwise orbits
    pos = _rotate(pos_t[k] * mirror, theta)
    vel = _rotate(vel_t[k] * mirror, theta)
    return pos, vel


def initial_guardians(scenario: Scenario, rng: np.random.Generator, shape: tuple[int, ...] = ()
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Guardians' positions and velocities at t = 0: (*shape, N, 2) each."""
    return place_guardians(scenario, draw_guardians(scenario, rng, shape), shape)


def _draw_table(cfg: IntruderConfig, rng: np.random.Generator, shape: tuple[int, ...]
                ) -> dict[str, np.ndarray]:
    draws = {}
    if cfg.heading_deg is None:
        draws["heading"] = rng.random(shape)
    if cfg.arrival_s is None:
        draws["arrival"] = rng.random(shape)
    return draws


def draw_intruder(scenario: Scenario, rng: np.random.Generator, shape: tuple[int, ...] = ()
                  ) -> dict[str, np.ndarray]:
    """The (first) intruder's uniform variates in [0, 1), (*shape,) each, in the seed's draw
    order."""
    return _draw_table(scenario.intruder, rng, shape)


def draw_intruders(scenario: Scenario, rng: np.random.Generator, shape: tuple[int, ...] = ()
                   ) -> list[dict[str, np.ndarray]]:
    """Every intruder table copy's variates, table by table and copy by copy (the first is
    `draw_intruder`'s: one intruder draws what it always drew)."""
    return [_draw_table(cfg, rng, shape) for cfg in scenario.intruders
            for _ in range(cfg.count)]


def _placement(scenario: Scenario, cfg: IntruderConfig, draws: dict[str, np.ndarray],
               guardians_pos0: np.ndarray, shape: tuple[int, ...]) -> Placement:
    if "heading" in draws:
        heading = 2.0 * math.pi * draws["heading"]
    else:
        heading = np.full(shape, math.radians(cfg.heading_deg))
    if "arrival" in draws:
        lo, hi = cfg.arrival_window_s
        arrival = lo + (hi - lo) * draws["arrival"]
    else:
        arrival = np.full(shape, cfg.arrival_s)
    unit = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    if cfg.aim is Aim.GUARDIAN:
        aim = np.asarray(guardians_pos0)[..., cfg.aim_guardian, :]
    else:
        aim = np.zeros((*shape, 2))
    return Placement(aim, unit, arrival, cfg.miss_distance, scenario.speed_of(cfg))


def place_intruder(scenario: Scenario, draws: dict[str, np.ndarray],
                   guardians_pos0: np.ndarray, shape: tuple[int, ...] = ()
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The (first) intruder's straight course: position [m] at t = 0 and velocity [m/s],
    (*shape, 2) each.

    It passes the aim point (O, or guardian `aim_guardian`'s initial position), offset by
    `miss_distance` to the left of its heading, at the arrival time.
    """
    c = _placement(scenario, scenario.intruder, draws, guardians_pos0, shape).course()
    return c.r0, c.v


def place_intruders(scenario: Scenario, draws: list[dict[str, np.ndarray]],
                    guardians_pos0: np.ndarray, shape: tuple[int, ...] = ()
                    ) -> list[Placement]:
    """Each table copy's placement (`agent.intruders.Placement`), in `draw_intruders` order."""
    cfgs = [cfg for cfg in scenario.intruders for _ in range(cfg.count)]
    return [_placement(scenario, cfg, d, guardians_pos0, shape)
            for cfg, d in zip(cfgs, draws, strict=True)]


def initial_intruders(scenario: Scenario, rng: np.random.Generator, guardians_pos0: np.ndarray,
                      shape: tuple[int, ...] = (), intruders: Intruders | None = None
                      ) -> tuple[Intruders, IntruderState]:
    """Every intruder of the scenario and their state at t = 0 ((*shape, K, 2) arrays)."""
    fleet = intruders if intruders is not None else Intruders.of(scenario)
    placements = place_intruders(scenario, draw_intruders(scenario, rng, shape), guardians_pos0,
                                 shape)
    return fleet, fleet.start(placements)


def intruder_line(scenario: Scenario, rng: np.random.Generator, guardians_pos0: np.ndarray,
                  shape: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """The (first) intruder's position at t = 0 and its constant velocity: (*shape, 2) each."""
    return place_intruder(scenario, draw_intruder(scenario, rng, shape), guardians_pos0, shape)

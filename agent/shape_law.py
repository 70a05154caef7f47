"""The swarming law ``shape`` (beyond the paper): the orbit of eq. (9) given by its shape.

Section IV of the paper: "direct extension of the parameters epsilon and omega into the
swarming algorithm is challenging, and is a subject of ongoing and future work". Here a
guardian is given (eps, omega) of eqs. (11)-(12) (`[swarm] law = "shape"`, `law_params = {eps,
omega}`), turned into the orbit (R_min, v_max) of Remark 2 once where the scenario is loaded
(`bind_shape`), and holds it by feedback on the orbit's two invariants, energy and angular
momentum (docs/theory.md, "Orbit-shape control"). A `agent.laws.SwarmLaw` registered under the
entry-point group ``mosquito.laws`` (pyproject.toml), so the agents, verify and both Monte
Carlo engines fly it unchanged. Pure; built on `agent.control`'s eq. (9) and (A3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control import R2_FLOOR, central_force, saturate
from agent.errors import ConfigError
from agent.laws import SwarmLaw


@dataclass(frozen=True)
class ShapeParams:
    """`[swarm] law_params` of the ``shape`` law."""

    eps: float
    """eps, the orbit's normalized energy E / E0, eq. (11); > 0"""
    omega: float
    """omega, the orbit's roundness v*_max / v_max, eq. (12); in [0, 1] (0 radial, 1 circle)"""
    k_energy: float = 2.0
    """k_E, the rate of the energy feedback [1/s]"""
    k_momentum: float = 2.0
    """k_h, the rate of the angular-momentum feedback [1/s]"""

    def __post_init__(self) -> None:
        if not self.eps > 0:
            raise ConfigError(f"swarm.law_params.eps = {self.eps} must be > 0 (eq. 11: the "
                              "orbit's energy over E0; eps = 0 is O itself, no orbit)")
        if not 0.0 <= self.omega <= 1.0:
            raise ConfigError(f"swarm.law_params.omega = {self.omega} must be in [0, 1] "
                              "(eq. 12: 0 a radial orbit, 1 a circle; orbits of eq. (9) have "
                              "no other roundness)")
        for name in ("k_energy", "k_momentum"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"swarm.law_params.{name} = {getattr(self, name)} must be "
                                  ">= 0 [1/s]")


@dataclass(frozen=True)
class ShapeTarget:
    """The ``shape`` law's parameters resolved against a scenario (`bind_shape`)."""

    shape: ShapeParams
    r_min: float
    """R_min of Remark 2 [m]"""
    v_max: float
    """v_max of Remark 2, the speed at R_min [m/s]"""
    energy: float
    """E* = v_max^2 / 2 + U(R_min), eq. (10) with eq. (9)'s own potential [m^2/s^2]"""
    excess: float
    """D* = E* - E_c(h*) >= 0 [m^2/s^2]: E* above the circle's of the same h* = R_min v_max"""
    k_center: float
    """K_center of eq. (9) [1/s^2]"""
    u_center: float
    """the saturation of F_center in eq. (9) [m/s^2]"""


def _potential(rho: np.ndarray, r2: np.ndarray, k: float, u: float) -> np.ndarray:
    """U(|r|) of eq. (9)'s force, Remark 1's general form [m^2/s^2]."""
    return np.where(k * rho < u, 0.5 * k * r2, u * (rho - 0.5 * u / k))


def circle_energy(h: np.ndarray, k: float, u: float) -> np.ndarray:
    """E_c(h): the energy of the circular orbit of eq. (9) with angular momentum h, the least
    energy any orbit with that h has [m^2/s^2]. Its radius R solves |F_center(R)| R^3 = h^2:
    R = (h^2 / K)^(1/4) inside the linear core (R < u / K), E_c = K R^2 = sqrt(K) |h|;
    R = (h^2 / u)^(1/3) outside, E_c = 3 u R / 2 - u^2 / (2 K)."""
    h2 = np.asarray(h, dtype=float) ** 2
    core = h2 < u**4 / k**3  # R < u / K: u R^3 < u (u / K)^3
    inner = np.sqrt(k * np.sqrt(h2 / k))  # K R^2 with R^2 = sqrt(h^2 / K)
    outer = 1.5 * u * np.cbrt(h2 / u) - 0.5 * u * u / k
    return np.where(core, inner, outer)


def bind_shape(q: ShapeParams, scenario) -> ShapeTarget:
    """(eps, omega) -> the orbit (R_min, v_max) of Remark 2 in `scenario` (v_T, rho_p, rho_a and
    eq. (9)'s saturation, as `simulator.initial.orbit_parameters` maps the orbit formation's),
    and its energy above the circle's of the same angular momentum."""
    from agent import theory

    g, p = scenario.gains, scenario.perception
    u_c = g.u_center if g.u_center is not None else scenario.vehicle.u_max
    r_min, v_max = theory.orbit_from_eps_omega(q.eps, q.omega, v_t=scenario.v_t, u_max=u_c,
                                               rho_p=p.rho_p, rho_a=p.rho_a)  # Remark 2
    e = theory.energy(v_max, r_min, u_max=u_c, potential="general", k_center=g.k_center)
    excess = max(0.0, float(e) - float(circle_energy(r_min * v_max, g.k_center, u_c)))
    return ShapeTarget(q, float(r_min), float(v_max), float(e), excess, float(g.k_center),
                       float(u_c))


def shape_accel(r: np.ndarray, v: np.ndarray, nb, p, t: ShapeTarget) -> np.ndarray:
    """S_i of the ``shape`` law [m/s^2]; r, v (..., 2); broadcasts. docs/theory.md:

    S_i = sat_{u_max}(F_center - k_h (h - h*) r^perp / |r|^2
                      - k_E (D - D*) / max(D, D*) v_r r / |r|)

    with F_center of eq. (9), h = r x v, h* = s R_min v_max (s = sign(h), +1 at h = 0: each
    guardian keeps its own sense of rotation), v_r = v . r / |r| and D = E - E_c(h) >= 0 the
    energy E = |v|^2 / 2 + U(|r|) (eq. 10) above the circle's of the same h. The tangential
    term sets h (dh/dt = -k_h (h - h*)), the radial one D at constant h. On the commanded
    orbit h = h*, D = D*: S_i = F_center, eq. (9)'s orbit.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    k, u, q = t.k_center, t.u_center, t.shape
    r2 = r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1]
    rho = np.sqrt(r2)
    e = 0.5 * (v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]) + _potential(rho, r2, k, u)
    h = r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]  # r x v
    h_star = np.where(h < 0, -1.0, 1.0) * (t.r_min * t.v_max)
    d = np.maximum(e - circle_energy(h, k, u), 0.0)  # eq. (10) minus the circle's
    top = np.maximum(np.maximum(d, t.excess), 1e-12)
    r2f = np.maximum(r2, R2_FLOOR)
    v_r_over_rho = (r[..., 0] * v[..., 0] + r[..., 1] * v[..., 1]) / r2f  # v_r / |r|
    r_perp = np.stack([-r[..., 1], r[..., 0]], axis=-1)
    a_h = (-q.k_momentum * (h - h_star) / r2f)[..., None] * r_perp
    a_d = (-q.k_energy * (d - t.excess) / top * v_r_over_rho)[..., None] * r
    return saturate(central_force(r, k, u) + a_h + a_d, p.u_max)  # eq. (9), (A3)


SHAPE = SwarmLaw("shape", "the orbit of eq. (9) with shape (eps, omega), eqs. (11)-(12): "
                 "feedback on its energy and angular momentum", shape_accel,
                 params=ShapeParams, bind=bind_shape)


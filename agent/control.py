"""The swarming and pursuit control law of Shishika & Paley, eqs. (5), (9) and (13)-(16).

Pure functions over numpy arrays: every vector argument has shape ``(..., 2)`` (planar, world
frame, metres and seconds) and every function broadcasts over the leading batch axes, so the
agent process calls them for one vehicle and the Monte Carlo engine for (trials x guardians) at
once. This is the only implementation of the law in the project.

Notation (Section II): r_i, v_i position and velocity of guardian i relative to the protected
point O; r_T/P = r_T - r_P and v_T/P = v_T - v_P the target's position and velocity relative to
the pursuer; u_max the acceleration bound of (A3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agent import laws
from agent.config import Formation, Scenario
from agent.laws import Neighbours, SwarmLaw

#: |r|^2 is floored at this value [m^2] where a law divides by it (eq. 14, eq. 16 at r = 0)
R2_FLOOR = 1e-12


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x . y over the last axis (length 2), written out: the same bits as a sum of the two
    products, without a reduction's overhead on the agent's tiny arrays."""
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1]


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot(x, x))


def saturate(a: np.ndarray, u_max: float | np.ndarray) -> np.ndarray:
    """Scale each acceleration down to ||a|| <= u_max, assumption (A3) [m/s^2]."""
    a = np.asarray(a, dtype=float)
    n = _norm(a)
    scale = np.where(n > u_max, u_max / np.where(n > 0, n, 1.0), 1.0)
    return a * scale[..., None]


def pursuit_beta(
    r_tp: np.ndarray, v_tp: np.ndarray, c: float, b: float, u_max: float
) -> np.ndarray:
    """The damping scale beta of eq. (5), in closed form.

    beta = 1 where ||c r_T/P + b v_T/P|| < u_max; otherwise beta* > 0 solves the equality in
    eq. (4), ||c r + beta b v|| = u_max, the larger root of the quadratic
    beta^2 |q|^2 + 2 beta (p.q) + |p|^2 - u_max^2 = 0 with p = c r_T/P, q = b v_T/P
    (the paper's Stewart's-theorem construction). Under eq. (3) and ||r_T/P|| <= rho_a we have
    |p| <= u_max, so that root lies in [0, 1] and is the largest admissible beta.

    Outside that domain (|p| > u_max: the target is beyond u_max / c) beta is still the larger
    root where the quadratic has real roots (clipped to [0, 1]); where it has none, no beta meets
    eq. (4) and beta is the one in [0, 1] that minimizes ||p + beta q|| (the double root at the
    transition, so beta is continuous); `pursuit_force` saturates the result, so the force still
    never exceeds u_max.
    """
    p = c * np.asarray(r_tp, dtype=float)
    q = b * np.asarray(v_tp, dtype=float)
    qq = _dot(q, q)
    pq = _dot(p, q)
    cc = _dot(p, p) - u_max * u_max
    full = p + q
    unsat = _dot(full, full) < u_max * u_max
    disc_raw = pq * pq - qq * cc
    disc = np.maximum(disc_raw, 0.0)
    sq = np.sqrt(disc)
    safe_qq = np.where(qq > 0, qq, 1.0)
    # numerically stable larger root: (-pq + sq) / qq == -cc / (pq + sq)
    denom = pq + sq
    with np.errstate(over="ignore"):  # subnormal denominators: the root is clipped below
        root = np.where(pq > 0, -cc / np.where(denom > 0, denom, 1.0), (-pq + sq) / safe_qq)
    fallback = np.clip(-pq / safe_qq, 0.0, 1.0)
    beta_star = np.where((cc <= 0) | (disc_raw >= 0), np.clip(root, 0.0, 1.0), fallback)
    return np.where(unsat | (qq == 0), 1.0, beta_star)


def pursuit_force(
    r_tp: np.ndarray, v_tp: np.ndarray, c: float, b: float, u_max: float
) -> np.ndarray:
    """F_P^(pursuit) = c r_T/P + beta b v_T/P, eq. (5) [m/s^2]; ||F|| <= u_max always."""
    r_tp = np.asarray(r_tp, dtype=float)
    v_tp = np.asarray(v_tp, dtype=float)
    beta = pursuit_beta(r_tp, v_tp, c, b, u_max)
    force = c * r_tp + (beta * b)[..., None] * v_tp  # eq. (5)
    return saturate(force, u_max)  # a no-op inside eq. (3)'s domain, up to rounding


def central_force(r: np.ndarray, k_center: float, u_max: float | np.ndarray) -> np.ndarray:
    """F_i^(center) of eq. (9): -K_center r_i, saturated to magnitude u_max [m/s^2]."""
    r = np.asarray(r, dtype=float)
    n = _norm(r)
    u = np.asarray(u_max, dtype=float)
    inside = k_center * n <= u
    unit = r / np.where(n > 0, n, 1.0)[..., None]
    return np.where(inside[..., None], -k_center * r, -u[..., None] * unit)  # eq. (9)


def avoid_force(
    r: np.ndarray,
    v: np.ndarray,
    r_nb: np.ndarray,
    v_nb: np.ndarray,
    mask: np.ndarray,
    k_avoid: float,
    rho_avoid: float,
) -> np.ndarray:
    """F_i^(avoid) = K_avoid sum_{j in S_i} r_ij / ||r_ij||^2, eq. (14) [m/s^2].

    r, v: (..., 2) guardian i; r_nb, v_nb: (..., M, 2) neighbours j; mask: (..., M) which
    neighbour slots are real. r_ij = r_i - r_j points from j to i, so the force repels.
    S_i holds the neighbours closer than rho_avoid that approach i, d/dt ||r_ij|| < 0; a
    receding neighbour exerts nothing (the paper's remedy for latency).
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    r_ij = r[..., None, :] - np.asarray(r_nb, dtype=float)
    v_ij = v[..., None, :] - np.asarray(v_nb, dtype=float)
    d2 = _dot(r_ij, r_ij)
    approaching = _dot(v_ij, r_ij) < 0  # d/dt ||r_ij|| = (r_ij . v_ij) / ||r_ij|| < 0
    in_set = np.asarray(mask, dtype=bool) & (d2 < rho_avoid * rho_avoid) & approaching & (d2 > 0)
    terms = np.where(in_set[..., None], r_ij / np.maximum(d2, R2_FLOOR)[..., None], 0.0)
    return k_avoid * np.sum(terms, axis=-2)  # eq. (14)


def align_force(
    v: np.ndarray,
    r: np.ndarray,
    r_nb: np.ndarray,
    v_nb: np.ndarray,
    nb_mask: np.ndarray,
    k_align: float,
    rho_align: float,
) -> np.ndarray:
    """F_i^(align) = K_align (vbar_i - v_i), vbar_i the mean velocity of the teammates
    perceived within rho_align [m/s^2] (beyond the paper: docs/theory.md, velocity alignment).

    v, r: (..., 2) guardian i; r_nb, v_nb: (..., M, 2) neighbours j; nb_mask: (..., M) which
    slots are teammates (the intruder never is). Zero when no teammate is within rho_align,
    ||r_j - r_i|| <= rho_align as (A1)'s range test measures it. The sum runs slot by slot in
    slot order and a masked slot adds an exact 0, so the agent's perceived bodies and the
    engines' N+1 masked slots give the same bits.
    """
    v = np.asarray(v, dtype=float)
    r = np.asarray(r, dtype=float)
    r_nb = np.asarray(r_nb, dtype=float)
    v_nb = np.asarray(v_nb, dtype=float)
    d = r_nb - r[..., None, :]
    near = np.asarray(nb_mask, dtype=bool) & (np.sqrt(_dot(d, d)) <= rho_align)
    shape = np.broadcast_shapes(v.shape, r.shape, v_nb.shape[:-2] + (2,), near.shape[:-1] + (2,))
    total = np.zeros(shape)
    for j in range(near.shape[-1]):  # slot order: a fixed summation order
        total = total + np.where(near[..., j, None], v_nb[..., j, :], 0.0)
    count = np.count_nonzero(near, axis=-1).astype(float)[..., None]
    mean = total / np.maximum(count, 1.0)
    return np.where(count > 0, k_align * (mean - v), 0.0)  # F_align


def damp_force(r: np.ndarray, v: np.ndarray, k_damp: float, r_max: float) -> np.ndarray:
    """F_i^(damp) of eq. (15): -K_damp v_i outside radius R_max, zero inside [m/s^2]."""
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    outside = _norm(r) > r_max
    return np.where(outside[..., None], -k_damp * v, 0.0)  # eq. (15)


def perp(r: np.ndarray) -> np.ndarray:
    """r^perp: r rotated by +90 degrees, so r^perp . r = 0 and r x r^perp = |r|^2 > 0."""
    r = np.asarray(r, dtype=float)
    return np.stack([-r[..., 1], r[..., 0]], axis=-1)


def angular_force(r: np.ndarray, v: np.ndarray, h_des: float) -> np.ndarray:
    """F_i^(angular) = h_des r_i^perp / ||r_i||^2 - v_i, eq. (16) [m/s^2].

    Drives v_i toward the circular velocity whose angular momentum r x v is h_des (positive:
    counter-clockwise). ||r_i||^2 is floored at R2_FLOOR at O.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    r2 = np.maximum(_dot(r, r), R2_FLOOR)
    return h_des * perp(r) / r2[..., None] - v  # eq. (16)


@dataclass(frozen=True)
class LawParams:
    """The gains of eq. (13) resolved from a scenario (see `law_params`)."""

    c: float
    b: float
    u_max: float
    k_center: float
    u_center: float
    h_des: float | None
    k_damp: float
    r_max: float
    k_avoid: float
    rho_avoid: float
    swarm_terms: bool
    """False for a static formation: the swarming terms of eq. (13) are off (hold at rest)"""
    law: SwarmLaw | None = None
    """a plug-in swarming law (`agent.laws`) in place of eq. (13)'s bracket; None: the paper's"""
    law_args: Any = None
    """its parameters"""
    k_align: float = 0.0
    """velocity-alignment gain [1/s] of `align_force`; 0: off"""
    rho_align: float = 0.0
    """its range [m] (gains.rho_align, or rho_a)"""


def law_params(scenario: Scenario, h_des: float | None = ...) -> LawParams:
    """LawParams of a scenario; `h_des` overrides the configured value (live parameter)."""
    g = scenario.gains
    h = g.h_des if h_des is ... else h_des
    plug, plug_args = laws.resolve(scenario)
    u_c = g.u_center if g.u_center is not None else scenario.vehicle.u_max
    if h is not None:
        u_c = u_c + g.u_center_per_h * abs(h)  # Section IV-B: u_max = 1 + 0.6 |h_des|
    return LawParams(
        c=g.c,
        b=g.b,
        u_max=scenario.vehicle.u_max,
        k_center=g.k_center,
        u_center=u_c,
        h_des=h,
        k_damp=g.k_damp,
        r_max=g.r_max,
        k_avoid=g.k_avoid,
        rho_avoid=g.rho_avoid,
        swarm_terms=scenario.swarm.formation is not Formation.STATIC,
        law=plug,
        law_args=plug_args,
        k_align=g.k_align,
        rho_align=g.rho_align if g.rho_align is not None else scenario.perception.rho_a,
    )


def guardian_accel(
    r: np.ndarray,
    v: np.ndarray,
    lam: np.ndarray,
    r_target: np.ndarray,
    v_target: np.ndarray,
    r_nb: np.ndarray | None,
    v_nb: np.ndarray | None,
    nb_mask: np.ndarray | None,
    p: LawParams,
) -> np.ndarray:
    """The commanded acceleration a_i of eq. (13) [m/s^2].

    a_i = (1 - lambda_i)(F_center + F_damp + F_angular + F_align) + lambda_i F_pursuit + F_avoid
    (F_align, `align_force`, beyond the paper: only with k_align > 0).

    r, v: (..., 2) guardian i relative to O; lam: (...) 1 in the pursuit phase, 0 swarming;
    r_target, v_target: (..., 2) the target (any finite value where lam = 0); r_nb, v_nb,
    nb_mask: (..., M, 2), (..., M, 2), (...,M) the neighbours perceived for eq. (14), or None.
    The vehicle, not the law, enforces ||a|| <= u_max (A3); see `saturate`.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    lam = np.asarray(lam, dtype=float)[..., None]
    swarm = np.zeros(np.broadcast_shapes(r.shape, v.shape))
    if p.swarm_terms and p.law is not None:  # a plug-in swarming law (agent.laws)
        nb = (Neighbours(r_nb, v_nb, nb_mask) if p.law.neighbours and r_nb is not None
              else None)
        swarm = swarm + p.law.accel(r, v, nb, p, p.law_args)
    elif p.swarm_terms:
        swarm = swarm + central_force(r, p.k_center, p.u_center)  # eq. (9)
        if p.k_damp > 0:
            swarm = swarm + damp_force(r, v, p.k_damp, p.r_max)  # eq. (15)
        if p.h_des is not None:
            swarm = swarm + angular_force(r, v, p.h_des)  # eq. (16)
    if p.k_align > 0 and p.swarm_terms and r_nb is not None and np.size(r_nb) > 0:
        swarm = swarm + align_force(v, r, r_nb, v_nb, nb_mask, p.k_align, p.rho_align)
    if np.all(lam == 0.0):  # nobody pursues: eq. (13) is the swarming bracket, bit for bit
        shape = np.broadcast_shapes(swarm.shape, lam.shape)
        a = swarm if swarm.shape == shape else np.broadcast_to(swarm, shape).copy()
    else:
        r_tp = np.asarray(r_target, dtype=float) - r
        v_tp = np.asarray(v_target, dtype=float) - v
        pursuit = pursuit_force(r_tp, v_tp, p.c, p.b, p.u_max)  # eq. (5)
        a = (1.0 - lam) * swarm + lam * pursuit  # eq. (13)
    if p.k_avoid > 0 and r_nb is not None and np.size(r_nb) > 0:
        a = a + avoid_force(r, v, r_nb, v_nb, nb_mask, p.k_avoid, p.rho_avoid)  # eq. (14)
    return a


def pursuit_gain_bound(u_max: float, rho_a: float) -> float:
    """The upper bound of eq. (3) on the spring gain: c < u_max / rho_a [1/s^2]."""
    return u_max / rho_a


__all__ = [
    "LawParams",
    "align_force",
    "angular_force",
    "avoid_force",
    "central_force",
    "damp_force",
    "guardian_accel",
    "law_params",
    "perp",
    "pursuit_beta",
    "pursuit_force",
    "pursuit_gain_bound",
    "saturate",
]

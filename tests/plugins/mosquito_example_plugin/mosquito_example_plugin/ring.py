"""The `ring` swarming law: a damped spring to the circle |r| = R, flown at speed V. Pure.

It replaces eq. (13)'s bracket S_i (agent.laws); pursuit (eq. 5), avoidance (eq. 14), the
phase switch (A2) and the saturation (A3) are the framework's. With rho = |r|, the radial unit
e_r = r / rho and the tangent e_t = s r^perp / rho, s = sign(r x v) (+1 at r x v = 0): each
guardian keeps its own sense of rotation,

    S_i = [-k_spring (rho - R) - k_damp v_r - v_t^2 / max(rho, R)] e_r      (spring, damping,
          + k_speed (V - v_t) e_t                                            centripetal feed)
          - k_space sum_j (d_j . e_t) / |d_j|^2 e_t                         (optional spacing)

with v_r = v . e_r, v_t = v . e_t and d_j = r_j - r_i for the teammates j it perceives. On the
circle at speed V, S_i = -(V^2 / R) e_r: the centripetal acceleration of that orbit, so the
circle is an equilibrium; pick V <= sqrt(u_max R) so a vehicle can fly it. The radial motion
is a spring-damper, rho'' = -k_spring (rho - R) - k_damp rho' (critically damped at
k_damp^2 = 4 k_spring). The spacing term pushes a guardian along the ring away from the
teammates ahead and behind it (zero with k_space = 0, the default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.laws import Neighbours, SwarmLaw

#: |r|^2 and |d_j|^2 floors [m^2]
_FLOOR = 1e-12


@dataclass(frozen=True)
class RingParams:
    radius_m: float = 0.6
    """R, the circle's radius [m]"""
    speed: float = 0.6
    """V, the speed along the circle [m/s]"""
    k_spring: float = 4.0
    """radial spring gain [1/s^2]"""
    k_damp: float = 4.0
    """radial damping gain [1/s]"""
    k_speed: float = 1.0
    """gain of the speed along the circle [1/s]"""
    k_space: float = 0.0
    """tangential spacing gain between perceived teammates [m^2/s^2]; 0: off"""


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1]


def ring_accel(r: np.ndarray, v: np.ndarray, nb: Neighbours | None, p, q: RingParams
               ) -> np.ndarray:
    """S_i of the ring law [m/s^2]; r, v (..., 2), nb (..., M, 2) or None; broadcasts."""
    rho = np.sqrt(np.maximum(_dot(r, r), _FLOOR))
    e_r = r / rho[..., None]
    h = r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]  # r x v
    s = np.where(h < 0, -1.0, 1.0)
    e_t = (s / rho)[..., None] * np.stack([-r[..., 1], r[..., 0]], axis=-1)
    v_r, v_t = _dot(v, e_r), _dot(v, e_t)
    radial = -q.k_spring * (rho - q.radius_m) - q.k_damp * v_r - v_t * v_t / np.maximum(
        rho, q.radius_m)
    tangential = q.k_speed * (q.speed - v_t)
    if q.k_space > 0 and nb is not None:
        d = nb.pos - r[..., None, :]  # (..., M, 2) from i to each body
        d2 = np.maximum(_dot(d, d), _FLOOR)
        push = np.where(nb.mask, _dot(d, e_t[..., None, :]) / d2, 0.0)
        total = np.zeros(push.shape[:-1])
        for j in range(push.shape[-1]):  # in id order, one by one: a masked slot adds an exact
            total = total + push[..., j]  # 0, so the engine's (N+1) slots and an agent's M agree
        tangential = tangential - q.k_space * total
    return radial[..., None] * e_r + tangential[..., None] * e_t


RING = SwarmLaw("ring", "a damped spring to the circle |r| = radius_m, flown at speed",
                ring_accel, params=RingParams, neighbours=True)

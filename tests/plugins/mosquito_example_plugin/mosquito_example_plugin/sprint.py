"""The `sprint` intruder: straight on its course until it senses a guardian, then it
accelerates along that course up to `boost` v_T and keeps that speed. Pure, vectorized.

Reactive: `step` gets `Sensed`, the guardians within the intruder's own sensing range (the
framework applies the range). It never turns, so every body stays on its course line:

    on the course:  r(t) = r0 + v t                          (mode 0, exact, no integration)
    sprinting:      s_{k+1} = min(s_k + a dt, boost v_T),     a = u_frac u_max
                    r_{k+1} = r_k + (v_k + v_{k+1}) dt / 2    (trapezoid; mode 1)

Once it has sensed a guardian it sprints to the end (mode 1 is kept).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.intruders import Body, IntruderState, IntruderStrategy, Sensed


@dataclass(frozen=True)
class SprintParams:
    boost: float = 1.5
    """top speed as a multiple of the intruder's speed v_T (>= 1)"""
    u_frac: float = 1.0
    """the share of the intruder's u_max it accelerates with, in (0, 1]"""


def _step(params: SprintParams, body: Body, s: IntruderState, t1: float, sensed: Sensed
          ) -> IntruderState:
    c = s.course
    sprinting = (s.mode > 0) | np.any(sensed.mask, axis=-1)  # (...,): sensed someone, ever
    speed = np.sqrt(s.vel[..., 0] * s.vel[..., 0] + s.vel[..., 1] * s.vel[..., 1])
    speed1 = np.minimum(speed + params.u_frac * body.u_max * body.dt, params.boost * body.speed)
    heading = c.v / body.speed  # (..., 2) unit: a sprint never turns
    vel1 = speed1[..., None] * heading
    pos1 = s.pos + 0.5 * (s.vel + vel1) * body.dt  # trapezoid
    on_course = ~sprinting[..., None]
    pos1 = np.where(on_course, c.r0 + c.v * t1, pos1)  # exactly the straight line until then
    vel1 = np.where(on_course, c.v, vel1)
    return IntruderState(pos1, vel1, c, sprinting.astype(np.int8))


def _check(params: SprintParams, body: Body) -> str | None:
    if not (math.isfinite(params.boost) and params.boost >= 1.0):
        return f"params.boost = {params.boost} must be a finite number >= 1"
    if not (math.isfinite(params.u_frac) and 0.0 < params.u_frac <= 1.0):
        return f"params.u_frac = {params.u_frac} must be in (0, 1]"
    return None


SPRINT = IntruderStrategy(
    "sprint", "straight until it senses a guardian, then speeds up along its course to boost "
    "v_T", _step, params=SprintParams, reactive=True, check=_check)

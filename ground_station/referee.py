"""Ground truth of a flight with a virtual intruder: what the world process decides in
simulation, decided here from the mocap poses. Pure numpy.

The intruder of Section IV-C is fictitious: a straight line at constant speed v_T, drawn from the
seed exactly as the simulator draws it (`default_rng(seed)`: `initial_guardians` first - the
draws are consumed even though the real guardians are wherever they fly - then
`intruder_line`), with mission time t = 0 at the start of the mission. For `aim = "guardian"` the
line passes through that guardian's measured position at t = 0.

Per mocap frame (t_k, t_{k+1}), as `simulator.model.WorldModel` does per tick: encounter (the
intruder within rho_p of a guardian, first time), pursuit_start (a guardian's command first names
the intruder as its target), capture (Definition 1 on a finite horizon, the shared
`simulator.outcome.CaptureTracker`: pursuing, target within rho_a at both ends of the frame,
for capture_hold_s), escape (a pursuit that ends before capture). The summary has the world's
keys. `SwarmStats` keeps the swarm's speed and extent over the mission (`max_radius_swarming_m`:
the farthest any guardian got from O while it had not pursued yet); a flight without the
intruder (`--no-intruder`) has only those, and no referee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.config import Scenario
from agent.messages import INTRUDER_ID
from simulator.initial import initial_guardians, intruder_line
from simulator.outcome import CaptureTracker


def draw_intruder(scenario: Scenario, seed: int, measured_pos0: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(r_T(0), v_T) [m, m/s] for this seed, the simulator's draws in the simulator's order."""
    rng = np.random.default_rng(int(seed))
    sim_pos0, _ = initial_guardians(scenario, rng)
    aim_pos = np.asarray(measured_pos0, dtype=float) if measured_pos0 is not None else sim_pos0
    return intruder_line(scenario, rng, aim_pos)


@dataclass
class Event:
    kind: str
    t: float
    """mission time [s]"""
    data: dict[str, Any] = field(default_factory=dict)


class Referee:
    """Capture bookkeeping for N guardians and one virtual intruder."""

    def __init__(self, scenario: Scenario, r0: np.ndarray, v: np.ndarray) -> None:
        self.scenario = scenario
        self.n = scenario.swarm.n
        self.r0, self.v = np.asarray(r0, dtype=float), np.asarray(v, dtype=float)
        p = scenario.perception
        self.rho_p, self.rho_a = p.rho_p, p.rho_a
        self.tracker = CaptureTracker.zeros((self.n,), scenario.timing.capture_hold_s)
        self.encountered = np.zeros(self.n, dtype=bool)
        self.pursued = np.zeros(self.n, dtype=bool)
        self.pursuing = np.zeros(self.n, dtype=bool)
        self.closest = np.full(self.n, math.inf)
        self.closest_origin = math.inf
        self.d_prev: np.ndarray | None = None
        self.t_prev: float | None = None
        self.t = 0.0

    def intruder(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """r_T(t) = r_T(0) + v_T t [m], and v_T [m/s]."""
        return self.r0 + self.v * t, self.v.copy()

    def update(self, t: float, pos: np.ndarray, vel: np.ndarray, valid: np.ndarray,
               chasing: np.ndarray) -> list[Event]:
        """One frame at mission time t: guardians' (N, 2) positions/velocities, which are tracked,
        and which command a pursuit of the intruder. Returns the events of this frame."""
        out: list[Event] = []
        r_t, _ = self.intruder(t)
        d = np.sqrt(np.sum((np.asarray(pos) - r_t) ** 2, axis=-1))
        d = np.where(valid, d, np.inf)
        for i in np.flatnonzero((d <= self.rho_p) & ~self.encountered):
            out.append(Event("encounter", t, {"guardian": int(i), "distance_m": float(d[i])}))
        self.encountered |= d <= self.rho_p
        self.closest = np.minimum(self.closest, d)
        self.closest_origin = min(self.closest_origin, float(np.hypot(*r_t)))
        chasing = np.asarray(chasing, dtype=bool) & valid
        for i in np.flatnonzero(chasing & ~self.pursued):
            out.append(Event("pursuit_start", t, {"guardian": int(i), "distance_m": float(d[i])}))
        self.pursued |= chasing
        if self.t_prev is not None and t > self.t_prev:
            dt = t - self.t_prev
            holding = chasing & (self.d_prev <= self.rho_a) & (d <= self.rho_a)
            was_held = self.tracker.held.copy()
            new = self.tracker.update(holding, t, dt)
            for i in np.flatnonzero(self.pursuing & ~holding & ~self.tracker.captured):
                out.append(Event("escape", t, {"guardian": int(i), "held_s": float(was_held[i]),
                                               "distance_m": float(d[i])}))
            for i in np.flatnonzero(new):
                out.append(Event("capture", t, {"guardian": int(i), "t_capture_s": float(t),
                                                "distance_m": float(d[i])}))
            self.pursuing = holding
        self.d_prev, self.t_prev, self.t = d, t, t
        return out

    def capturer(self) -> int | None:
        if not self.tracker.captured.any():
            return None
        return int(np.argmin(np.where(self.tracker.captured, self.tracker.t_capture, np.inf)))

    def summary(self) -> dict[str, Any]:
        who = self.capturer()
        finite = self.closest[np.isfinite(self.closest)]
        return {
            "captured": who is not None,
            "capturer": who,
            "t_capture_s": None if who is None else float(self.tracker.t_capture[who]),
            "closest_approach_m": float(np.min(finite)) if finite.size else None,
            "closest_to_origin_m": float(self.closest_origin),
            "encounters": [int(i) for i in np.flatnonzero(self.encountered)],
            "pursuers": [int(i) for i in np.flatnonzero(self.pursued)],
            "gamma": self.scenario.gamma,
            "alpha": self.scenario.alpha,
            "intruder_id": INTRUDER_ID,
        }


class SwarmStats:
    """The swarm's speed and extent over the mission, with or without an intruder."""

    def __init__(self) -> None:
        self.speed_sum = 0.0
        self.speed_n = 0
        self.max_radius = 0.0
        self.max_radius_swarming = 0.0
        self.t = 0.0

    def update(self, t: float, pos: np.ndarray, vel: np.ndarray, valid: np.ndarray,
               pursued: np.ndarray) -> None:
        """One frame at mission time t [s]: the guardians' (N, 2) positions [m], velocities
        [m/s], which are tracked, and which have pursued the intruder so far."""
        valid = np.asarray(valid, dtype=bool)
        speeds = np.hypot(*np.asarray(vel)[valid].T) if valid.any() else np.zeros(0)
        self.speed_sum += float(np.sum(speeds))
        self.speed_n += int(speeds.size)
        radius = np.where(valid, np.hypot(*np.asarray(pos).T), 0.0)
        self.max_radius = max(self.max_radius, float(np.max(radius, initial=0.0)))
        swarming = valid & ~np.asarray(pursued, dtype=bool)  # still swarming around O
        self.max_radius_swarming = max(self.max_radius_swarming,
                                       float(np.max(radius[swarming], initial=0.0)))
        self.t = t

    def summary(self) -> dict[str, Any]:
        return {
            "sim_time_s": self.t,
            "mean_speed_mps": self.speed_sum / self.speed_n if self.speed_n else 0.0,
            "max_radius_m": self.max_radius,
            "max_radius_swarming_m": self.max_radius_swarming,
        }

"""Ground truth of a flight with virtual intruders: what the world process decides in
simulation, decided here from the mocap poses. Pure numpy.

The intruders are fictitious, flown by their strategies (`agent.intruders`) and drawn from the
seed exactly as the simulator draws them (`default_rng(seed)`: `initial_guardians` first - the
draws are consumed even though the real guardians are wherever they fly - then
`initial_intruders`), with mission time t = 0 at the start of the mission. For
`aim = "guardian"` a course passes through that guardian's measured position at t = 0. Bodies
are `INTRUDER_ID + j`, j = 0..K-1. The paper's straight intruder is r_T(0) + v_T t at mission
time t; a reactive one (evasive) steps at each mocap frame, over the frame's interval, from the
guardians measured at the previous frame (the tracked ones only), as the world steps it from
the guardians of the previous tick.

Per mocap frame (t_k, t_{k+1}) and per (guardian, intruder) pair, as
`simulator.model.WorldModel` does per tick: encounter (the intruder within rho_p of a guardian,
first time), pursuit_start (a guardian's command first names the intruder as its target),
capture (Definition 1 on a finite horizon, the shared `simulator.outcome.CaptureTracker`:
pursuing, target within rho_a at both ends of the frame, for capture_hold_s), escape (a pursuit
that ends before capture). With several intruders every event also names its `intruder`; the
summary has the world's keys (the first intruder's, then `intruders` and `captured_count`).
`SwarmStats` keeps the swarm's speed and extent over the mission (`max_radius_swarming_m`: the
farthest any guardian got from O while it had not pursued yet); a flight without intruders
(`--no-intruder`) has only those, and no referee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.config import Aim, Scenario
from agent.intruders import Intruders, IntruderState
from agent.messages import INTRUDER_ID
from simulator.initial import initial_guardians, initial_intruders
from simulator.outcome import CaptureTracker, intruder_outcomes


def draw_intruders(scenario: Scenario, seed: int, measured_pos0: np.ndarray | None
                   ) -> tuple[Intruders, IntruderState]:
    """The intruders and their state at t = 0 for this seed: the simulator's draws in the
    simulator's order, aimed at the measured guardians (`measured_pos0`, (N, 2)) where given."""
    rng = np.random.default_rng(int(seed))
    sim_pos0, _ = initial_guardians(scenario, rng)
    aim_pos = np.asarray(measured_pos0, dtype=float) if measured_pos0 is not None else sim_pos0
    return initial_intruders(scenario, rng, aim_pos)


def aims_at_guardians(scenario: Scenario) -> bool:
    """Whether any intruder table aims at a guardian's position at t = 0."""
    return any(cfg.aim is Aim.GUARDIAN for cfg in scenario.intruders)


@dataclass
class Event:
    kind: str
    t: float
    """mission time [s]"""
    data: dict[str, Any] = field(default_factory=dict)


class Referee:
    """Capture bookkeeping for N guardians and K virtual intruders; it also flies them."""

    def __init__(self, scenario: Scenario, fleet: Intruders, state0: IntruderState,
                 pos0: np.ndarray, vel0: np.ndarray, valid0: np.ndarray) -> None:
        """`state0`: the intruders at t = 0; pos0, vel0, valid0: the guardians measured then
        ((N, 2), (N, 2), (N,)), which a reactive intruder's first step reads."""
        self.scenario, self.fleet, self.state = scenario, fleet, state0
        self.n, self.k = scenario.swarm.n, fleet.k
        self.ids = INTRUDER_ID + np.arange(self.k, dtype=np.int64)
        p = scenario.perception
        self.rho_p, self.rho_a = p.rho_p, p.rho_a
        shape = (self.n, self.k)
        self.tracker = CaptureTracker.zeros(shape, scenario.timing.capture_hold_s)
        self.encountered = np.zeros(shape, dtype=bool)
        self.pursued = np.zeros(shape, dtype=bool)
        self.pursuing = np.zeros(shape, dtype=bool)
        self.closest = np.full(shape, math.inf)
        self.closest_origin = np.full(self.k, math.inf)
        self.d_prev: np.ndarray | None = None
        self.t_prev: float | None = None
        self.t = 0.0
        self.t_state = 0.0
        """mission time of `state` [s]"""
        self._guardians = self._measured(pos0, vel0, valid0)
        """the guardians of the latest frame, which the next step reads"""

    @classmethod
    def draw(cls, scenario: Scenario, seed: int, pos0: np.ndarray, vel0: np.ndarray,
             valid0: np.ndarray) -> Referee:
        """The referee of a mission that starts with the guardians measured at (pos0, vel0,
        valid0): the intruders drawn as the simulator draws them for `seed`."""
        aim = pos0 if aims_at_guardians(scenario) else None
        fleet, state0 = draw_intruders(scenario, seed, aim)
        return cls(scenario, fleet, state0, pos0, vel0, valid0)

    @staticmethod
    def _measured(pos, vel, valid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.array(pos, dtype=float).reshape(-1, 2), np.array(vel, dtype=float)
                .reshape(-1, 2), np.array(valid, dtype=bool).reshape(-1))

    @property
    def course(self) -> tuple[np.ndarray, np.ndarray]:
        """Each intruder's course: (K, 2) positions at t = 0 [m] and velocities [m/s]."""
        return self.state.course.r0, self.state.course.v

    def intruders(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Every intruder at mission time t: (K, 2) positions [m] and velocities [m/s]. A
        later t steps them there, over t - t_state, from the guardians of the latest frame."""
        if t > self.t_state:
            g_pos, g_vel, g_valid = self._guardians
            self.state = self.fleet.step(self.state, t, g_pos, g_vel, g_valid,
                                         dt=t - self.t_state)
            self.t_state = t
        return self.state.pos, self.state.vel

    def intruder(self, t: float, j: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Intruder j at mission time t: position [m] and velocity [m/s] (the straight
        intruder: r_T(0) + v_T t, and v_T)."""
        pos, vel = self.intruders(t)
        return pos[j].copy(), vel[j].copy()

    def _tag(self, j: int, data: dict[str, Any]) -> dict[str, Any]:
        """An event's data, naming intruder j where there are several."""
        if self.k > 1:
            data["intruder"] = int(self.ids[j])
        return data

    def update(self, t: float, pos: np.ndarray, vel: np.ndarray, valid: np.ndarray,
               chasing: np.ndarray) -> list[Event]:
        """One frame at mission time t: guardians' (N, 2) positions/velocities, which are tracked,
        and which pursue which intruder ((N, K); (N,) with one intruder). Returns the events of
        this frame."""
        out: list[Event] = []
        r_t, _ = self.intruders(t)
        valid = np.asarray(valid, dtype=bool)
        diff = np.asarray(pos, dtype=float)[:, None, :] - r_t[None, :, :]
        d = np.sqrt(np.sum(diff ** 2, axis=-1))
        d = np.where(valid[:, None], d, np.inf)
        for i, j in zip(*np.nonzero((d <= self.rho_p) & ~self.encountered), strict=True):
            out.append(Event("encounter", t, self._tag(j, {"guardian": int(i),
                                                           "distance_m": float(d[i, j])})))
        self.encountered |= d <= self.rho_p
        self.closest = np.minimum(self.closest, d)
        self.closest_origin = np.minimum(self.closest_origin, np.hypot(r_t[:, 0], r_t[:, 1]))
        chasing = np.asarray(chasing, dtype=bool).reshape(self.n, self.k) & valid[:, None]
        for i, j in zip(*np.nonzero(chasing & ~self.pursued), strict=True):
            out.append(Event("pursuit_start", t, self._tag(j, {
                "guardian": int(i), "distance_m": float(d[i, j])})))
        self.pursued |= chasing
        if self.t_prev is not None and t > self.t_prev:
            dt = t - self.t_prev
            holding = chasing & (self.d_prev <= self.rho_a) & (d <= self.rho_a)
            was_held = self.tracker.held.copy()
            new = self.tracker.update(holding, t, dt)
            for i, j in zip(*np.nonzero(self.pursuing & ~holding & ~self.tracker.captured),
                            strict=True):
                out.append(Event("escape", t, self._tag(j, {
                    "guardian": int(i), "held_s": float(was_held[i, j]),
                    "distance_m": float(d[i, j])})))
            for i, j in zip(*np.nonzero(new), strict=True):
                out.append(Event("capture", t, self._tag(j, {
                    "guardian": int(i), "t_capture_s": float(t),
                    "distance_m": float(d[i, j])})))
            self.pursuing = holding
        self.d_prev, self.t_prev, self.t = d, t, t
        self._guardians = self._measured(pos, vel, valid)
        return out

    def capturer(self, j: int = 0) -> int | None:
        """The guardian that captured intruder j first (lowest id on a tie), or None."""
        return self.tracker.capturer(j)

    def _closest(self, j: int) -> float | None:
        finite = self.closest[:, j][np.isfinite(self.closest[:, j])]
        return float(np.min(finite)) if finite.size else None

    def intruder_outcomes(self) -> list[dict[str, Any]]:
        """Per intruder: {id, strategy, captured, capturer, t_capture_s, closest_approach_m}."""
        return intruder_outcomes(self.tracker, self.ids,
                                 [spec.strategy.name for spec in self.fleet.specs],
                                 [self._closest(j) for j in range(len(self.ids))])

    def summary(self) -> dict[str, Any]:
        """The first intruder's outcome, as with one intruder, then `intruders` (each one's)
        and `captured_count`."""
        who = self.capturer()
        per = self.intruder_outcomes()
        return {
            "captured": who is not None,
            "capturer": who,
            "t_capture_s": None if who is None else float(self.tracker.t_capture[who, 0]),
            "closest_approach_m": self._closest(0),
            "closest_to_origin_m": float(self.closest_origin[0]),
            "encounters": [int(i) for i in np.flatnonzero(self.encountered[:, 0])],
            "pursuers": [int(i) for i in np.flatnonzero(self.pursued[:, 0])],
            "gamma": self.scenario.gamma,
            "alpha": self.scenario.alpha,
            "intruder_id": INTRUDER_ID,
            "intruders": per,
            "captured_count": sum(1 for o in per if o["captured"]),
        }


class SwarmStats:
    """The swarm's speed and extent over the mission, with or without intruders."""

    def __init__(self) -> None:
        self.speed_sum = 0.0
        self.speed_n = 0
        self.max_radius = 0.0
        self.max_radius_swarming = 0.0
        self.t = 0.0

    def update(self, t: float, pos: np.ndarray, vel: np.ndarray, valid: np.ndarray,
               pursued: np.ndarray) -> None:
        """One frame at mission time t [s]: the guardians' (N, 2) positions [m], velocities
        [m/s], which are tracked, and which have pursued an intruder so far."""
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

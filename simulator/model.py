"""The simulated world: vehicles, intruder, pose cells and ground truth. Pure, no Zenoh.

`WorldModel(scenario, seed)` is a deterministic function of (scenario, seed, the commands it is
stepped with): the world process drives it from the agents' commands over Zenoh, and
`mosquito verify` re-integrates a recorded lockstep run from the recorded commands and compares
the pose bytes bit for bit. Nothing here reads a clock.

- Initial state: `np.random.default_rng(seed)` draws the guardians (`initial_guardians`), then
  each intruder table copy's placement (`initial_intruders`), in this order; the same generator
  then draws the acceleration noise, (N, 2) standard normals per tick, only if
  `vehicle.accel_noise > 0`.
- Guardians: `simulator.dynamics.step` ((A3) saturation, delay line, lag, noise, exact
  zero-order hold). A guardian without a command for a tick (a lost agent) gets zero
  acceleration, the failsafe.
- Intruders (bodies `INTRUDER_ID + j`, j = 0..K-1): flown by their strategies
  (`agent.intruders`); the paper's straight intruder is r_T(t) = r_T(0) + v_T t, evaluated at
  t = k dt (no accumulated rounding). A reactive strategy steps from the guardians' true state
  at t_k, as the agents decide from it.
- Ground truth, per state and intruder: encounter (the intruder within rho_p of a guardian,
  first time per guardian), closest approach of each intruder to O and to each guardian; per
  tick, from the agents' commanded phase and target plus the true distance: pursuit_start,
  escape (a pursuit that ends before capture) and capture (`simulator.outcome.CaptureTracker`
  over (guardian, intruder) pairs, Definition 1 on a finite horizon: pursuing that intruder
  with it within r_cap = rho_a for capture_hold_s). With several intruders every such event
  also names its `intruder` (body id); with one, the events are what they always were.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.cells import cells_of
from agent.config import Scenario
from agent.messages import INTRUDER_ID, PoseCell
from agent.perception import Kind
from simulator.dynamics import VehicleState, initial_state, step
from simulator.initial import initial_guardians, initial_intruders
from simulator.outcome import CaptureTracker, intruder_outcomes


@dataclass(frozen=True)
class TruthEvent:
    """A ground-truth event: kind, the tick and time of the state it refers to, details."""

    kind: str
    tick: int
    t: float
    data: dict[str, Any] = field(default_factory=dict)


class WorldModel:
    """One swarm's world, stepped one tick at a time."""

    def __init__(self, scenario: Scenario, seed: int):
        self.scenario = scenario
        self.seed = int(seed)
        self.n = scenario.swarm.n
        self.dt = scenario.timing.dt
        self.rng = np.random.default_rng(self.seed)
        g_pos, g_vel = initial_guardians(scenario, self.rng)
        self.fleet, self.istate = initial_intruders(scenario, self.rng, g_pos)
        self.k = self.fleet.k
        self.vehicles: VehicleState = initial_state(g_pos, g_vel, scenario.vehicle, self.dt)
        self.tick = 0
        self.intruder_ids = INTRUDER_ID + np.arange(self.k, dtype=np.int64)
        self.ids = np.concatenate([np.arange(self.n), self.intruder_ids]).astype(np.int64)
        self.kinds = np.concatenate([np.full(self.n, int(Kind.GUARDIAN)),
                                     np.full(self.k, int(Kind.INTRUDER))]).astype(np.int64)
        shape = (self.n, self.k)
        self.tracker = CaptureTracker.zeros(shape, scenario.timing.capture_hold_s)
        self.pursuing = np.zeros(shape, dtype=bool)
        self.pursued = np.zeros(shape, dtype=bool)
        """whether each guardian has commanded a pursuit of each intruder at all"""
        self.encountered = np.zeros(shape, dtype=bool)
        self.closest_guardian = np.full(shape, math.inf)
        self.closest_origin = np.full(self.k, math.inf)
        self.t_closest_origin = np.zeros(self.k)
        self.events: list[TruthEvent] = []
        self._dist = self.intruder_distances()
        self._observe()

    # ---- state --------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time of the current state [s]."""
        return self.tick * self.dt

    @property
    def intruder_r0(self) -> np.ndarray:
        """The first intruder's course: its position at t = 0 [m]."""
        return self.istate.course.r0[0]

    @property
    def intruder_v(self) -> np.ndarray:
        """The first intruder's course velocity [m/s]."""
        return self.istate.course.v[0]

    def intruder(self, j: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Intruder j's position [m] and velocity [m/s] now."""
        return self.istate.pos[j].copy(), self.istate.vel[j].copy()

    def bodies(self) -> tuple[np.ndarray, np.ndarray]:
        """(N + K, 2) positions and velocities: guardians 0..N-1, then the intruders."""
        return (np.concatenate([self.vehicles.pos, self.istate.pos]),
                np.concatenate([self.vehicles.vel, self.istate.vel]))

    def intruder_distances(self) -> np.ndarray:
        """(N, K) true distance of each intruder to each guardian [m]."""
        diff = self.vehicles.pos[:, None, :] - self.istate.pos[None, :, :]
        return np.sqrt(np.sum(diff ** 2, axis=-1))

    def _tag(self, j: int, data: dict[str, Any]) -> dict[str, Any]:
        """An event's data, naming intruder j where there are several."""
        if self.k > 1:
            data["intruder"] = int(self.intruder_ids[j])
        return data

    def cells(self, src: str = "world") -> list[PoseCell]:
        """The current state as pose cells: one per occupied cell, sorted by cell; inside a
        cell the bodies are sorted by id (guardians, then the intruders)."""
        pos, vel = self.bodies()
        cell = cells_of(pos, self.scenario.cell_size)
        order = np.lexsort((self.ids, cell[:, 1], cell[:, 0]))  # by cell, then by id
        cell, ids, kinds = cell[order], self.ids[order], self.kinds[order]
        pos, vel = pos[order], vel[order]
        cuts = np.flatnonzero(np.any(cell[1:] != cell[:-1], axis=1)) + 1
        out = []
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(ids)], strict=True):
            out.append(PoseCell.build(src, self.tick, self.t, (int(cell[a, 0]), int(cell[a, 1])),
                                      ids[a:b].tolist(), kinds[a:b].tolist(), pos[a:b],
                                      vel[a:b]))
        return out

    # ---- dynamics -----------------------------------------------------------------------------
    def step(self, commands: Mapping[int, Any], pursuit: Mapping[int, int | None] | None = None
             ) -> list[TruthEvent]:
        """Advance one tick; return the ground-truth events it produced.

        commands: guardian id -> commanded acceleration (2,) [m/s^2] for this tick; a missing id
        gets zero acceleration (failsafe). pursuit: guardian id -> the target it commanded
        (Command.target with phase PURSUIT), for the capture decision.
        """
        cmd = np.zeros((self.n, 2))
        for gid, acc in commands.items():
            if 0 <= int(gid) < self.n:
                cmd[int(gid)] = np.asarray(acc, dtype=float)
        noise = None
        if self.scenario.vehicle.accel_noise > 0:
            noise = self.rng.standard_normal((self.n, 2))
        before = len(self.events)
        chasing = np.zeros((self.n, self.k), dtype=bool)
        for gid, target in (pursuit or {}).items():
            j = -1 if target is None else int(target) - INTRUDER_ID
            if 0 <= int(gid) < self.n and 0 <= j < self.k:
                chasing[int(gid), j] = True
        rho_a = self.scenario.perception.rho_a
        within_before = self._dist <= rho_a
        g = self.vehicles
        self.istate = self.fleet.step(self.istate, (self.tick + 1) * self.dt, g.pos, g.vel)
        self.vehicles = step(self.vehicles, cmd, self.scenario.vehicle, self.dt, noise)
        self.tick += 1
        self._dist = self.intruder_distances()
        self._pursuit(chasing, chasing & within_before & (self._dist <= rho_a))
        self._observe()
        return self.events[before:]

    def _pursuit(self, chasing: np.ndarray, holding: np.ndarray) -> None:
        t0 = self.t - self.dt
        d = self._dist
        for i, j in zip(*np.nonzero(chasing & ~self.pursued), strict=True):
            self.events.append(TruthEvent("pursuit_start", self.tick - 1, t0, self._tag(j, {
                "guardian": int(i), "distance_m": float(d[i, j])})))
        self.pursued |= chasing
        was_held = self.tracker.held.copy()
        new = self.tracker.update(holding, self.t, self.dt)
        for i, j in zip(*np.nonzero(self.pursuing & ~holding & ~self.tracker.captured),
                        strict=True):
            self.events.append(TruthEvent("escape", self.tick, self.t, self._tag(j, {
                "guardian": int(i), "held_s": float(was_held[i, j]),
                "distance_m": float(d[i, j])})))
        for i, j in zip(*np.nonzero(new), strict=True):
            self.events.append(TruthEvent("capture", self.tick, self.t, self._tag(j, {
                "guardian": int(i), "t_capture_s": float(self.t),
                "distance_m": float(d[i, j])})))
        self.pursuing = holding

    def _observe(self) -> None:
        d = self._dist
        rho_p = self.scenario.perception.rho_p
        for i, j in zip(*np.nonzero((d <= rho_p) & ~self.encountered), strict=True):
            self.events.append(TruthEvent("encounter", self.tick, self.t, self._tag(j, {
                "guardian": int(i), "distance_m": float(d[i, j])})))
        self.encountered |= d <= rho_p
        self.closest_guardian = np.minimum(self.closest_guardian, d)
        r_t = self.istate.pos
        for j in range(self.k):
            to_o = float(np.hypot(*r_t[j]))
            if to_o < self.closest_origin[j]:
                self.closest_origin[j], self.t_closest_origin[j] = to_o, self.t

    # ---- outcome ------------------------------------------------------------------------------
    def capturer(self, j: int = 0) -> int | None:
        """The guardian that captured intruder j first (lowest id on a tie), or None."""
        return self.tracker.capturer(j)

    def _closest(self, j: int) -> dict[str, Any]:
        col = self.closest_guardian[:, j]
        nearest = int(np.argmin(col))
        return {"to_origin_m": float(self.closest_origin[j]),
                "t_origin_s": float(self.t_closest_origin[j]),
                "to_guardian_m": [float(x) for x in col],
                "nearest_guardian": nearest, "closest_m": float(col[nearest])}

    def closest_approach(self) -> TruthEvent:
        """The closest approach of the (first) intruder to O and to each guardian so far; with
        several intruders, `intruders` lists the same for each."""
        data = self._closest(0)
        if self.k > 1:
            data["intruders"] = [dict(self._closest(j), intruder=int(self.intruder_ids[j]))
                                 for j in range(self.k)]
        return TruthEvent("closest_approach", self.tick, self.t, data)

    def intruder_outcomes(self) -> list[dict[str, Any]]:
        """Per intruder: {id, strategy, captured, capturer, t_capture_s, closest_approach_m}."""
        return intruder_outcomes(self.tracker, self.intruder_ids,
                                 [spec.strategy.name for spec in self.fleet.specs],
                                 [float(np.min(self.closest_guardian[:, j]))
                                  for j in range(self.k)])

    def summary(self) -> dict[str, Any]:
        """The outcome of the run so far (the world's run_end event carries it): the first
        intruder's, as with one intruder, then `intruders` (each one's) and `captured_count`."""
        who = self.capturer()
        per = self.intruder_outcomes()
        return {
            "ticks": self.tick,
            "sim_time_s": self.t,
            "captured": who is not None,
            "capturer": who,
            "t_capture_s": None if who is None else float(self.tracker.t_capture[who, 0]),
            "closest_approach_m": float(np.min(self.closest_guardian[:, 0])),
            "closest_to_origin_m": float(self.closest_origin[0]),
            "encounters": [int(i) for i in np.flatnonzero(self.encountered[:, 0])],
            "pursuers": [int(i) for i in np.flatnonzero(self.pursued[:, 0])],
            "gamma": self.scenario.gamma,
            "alpha": self.scenario.alpha,
            "intruders": per,
            "captured_count": sum(1 for o in per if o["captured"]),
        }

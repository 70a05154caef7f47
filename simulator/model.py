"""The simulated world: vehicles, intruder, pose cells and ground truth. Pure, no Zenoh.

`WorldModel(scenario, seed)` is a deterministic function of (scenario, seed, the commands it is
stepped with): the world process drives it from the agents' commands over Zenoh, and
`mosquito verify` re-integrates a recorded lockstep run from the recorded commands and compares
the pose bytes bit for bit. Nothing here reads a clock.

- Initial state: `np.random.default_rng(seed)` draws the guardians (`initial_guardians`), then
  the intruder's line (`intruder_line`), in this order; the same generator then draws the
  acceleration noise, (N, 2) standard normals per tick, only if `vehicle.accel_noise > 0`.
- Guardians: `simulator.dynamics.step` ((A3) saturation, delay line, lag, noise, exact
  zero-order hold). A guardian without a command for a tick (a lost agent) gets zero
  acceleration, the failsafe.
- Intruder (body `INTRUDER_ID`): constant velocity, r_T(t) = r_T(0) + v_T t, evaluated at
  t = k dt (no accumulated rounding).
- Ground truth, per state: encounter (the intruder within rho_p of a guardian, first time per
  guardian), closest approach of the intruder to O and to each guardian; per tick, from the
  agents' commanded phase and target plus the true distance: pursuit_start, escape (a pursuit
  that ends before capture) and capture (`simulator.outcome.CaptureTracker`, Definition 1 on a
  finite horizon: pursuing with the target within r_cap = rho_a for capture_hold_s).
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
from simulator.initial import initial_guardians, intruder_line
from simulator.outcome import CaptureTracker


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
        self.intruder_r0, self.intruder_v = intruder_line(scenario, self.rng, g_pos)
        self.vehicles: VehicleState = initial_state(g_pos, g_vel, scenario.vehicle, self.dt)
        self.tick = 0
        self.ids = np.concatenate([np.arange(self.n), [INTRUDER_ID]]).astype(np.int64)
        self.kinds = np.concatenate([np.full(self.n, int(Kind.GUARDIAN)),
                                     [int(Kind.INTRUDER)]]).astype(np.int64)
        self.tracker = CaptureTracker.zeros((self.n,), scenario.timing.capture_hold_s)
        self.pursuing = np.zeros(self.n, dtype=bool)
        self.pursued = np.zeros(self.n, dtype=bool)
        """whether each guardian has commanded a pursuit of the intruder at all"""
        self.encountered = np.zeros(self.n, dtype=bool)
        self.closest_guardian = np.full(self.n, math.inf)
        self.closest_origin = math.inf
        self.t_closest_origin = 0.0
        self.events: list[TruthEvent] = []
        self._dist = self.intruder_distances()
        self._observe()

    # ---- state --------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time of the current state [s]."""
        return self.tick * self.dt

    def intruder(self) -> tuple[np.ndarray, np.ndarray]:
        """The intruder's position [m] and velocity [m/s] now."""
        return self.intruder_r0 + self.intruder_v * self.t, self.intruder_v.copy()

    def bodies(self) -> tuple[np.ndarray, np.ndarray]:
        """(N + 1, 2) positions and velocities: guardians 0..N-1, then the intruder."""
        r_t, v_t = self.intruder()
        return (np.concatenate([self.vehicles.pos, r_t[None]]),
                np.concatenate([self.vehicles.vel, v_t[None]]))

    def intruder_distances(self) -> np.ndarray:
        """(N,) true distance of the intruder to each guardian [m]."""
        r_t, _ = self.intruder()
        return np.sqrt(np.sum((self.vehicles.pos - r_t) ** 2, axis=-1))

    def cells(self, src: str = "world") -> list[PoseCell]:
        """The current state as pose cells: one per occupied cell, sorted by cell; inside a
        cell the bodies are sorted by id (guardians, then the intruder)."""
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
        chasing = np.zeros(self.n, dtype=bool)
        for gid, target in (pursuit or {}).items():
            if 0 <= int(gid) < self.n and target == INTRUDER_ID:
                chasing[int(gid)] = True
        rho_a = self.scenario.perception.rho_a
        within_before = self._dist <= rho_a
        self.vehicles = step(self.vehicles, cmd, self.scenario.vehicle, self.dt, noise)
        self.tick += 1
        self._dist = self.intruder_distances()
        self._pursuit(chasing, chasing & within_before & (self._dist <= rho_a))
        self._observe()
        return self.events[before:]

    def _pursuit(self, chasing: np.ndarray, holding: np.ndarray) -> None:
        t0 = self.t - self.dt
        d = self._dist
        for i in np.flatnonzero(chasing & ~self.pursued):
            self.events.append(TruthEvent("pursuit_start", self.tick - 1, t0,
                                          {"guardian": int(i), "distance_m": float(d[i])}))
        self.pursued |= chasing
        was_held = self.tracker.held.copy()
        new = self.tracker.update(holding, self.t, self.dt)
        for i in np.flatnonzero(self.pursuing & ~holding & ~self.tracker.captured):
            self.events.append(TruthEvent("escape", self.tick, self.t, {
                "guardian": int(i), "held_s": float(was_held[i]), "distance_m": float(d[i])}))
        for i in np.flatnonzero(new):
            self.events.append(TruthEvent("capture", self.tick, self.t, {
                "guardian": int(i), "t_capture_s": float(self.t), "distance_m": float(d[i])}))
        self.pursuing = holding

    def _observe(self) -> None:
        d = self._dist
        r_t, _ = self.intruder()
        rho_p = self.scenario.perception.rho_p
        for i in np.flatnonzero((d <= rho_p) & ~self.encountered):
            self.events.append(TruthEvent("encounter", self.tick, self.t,
                                          {"guardian": int(i), "distance_m": float(d[i])}))
        self.encountered |= d <= rho_p
        self.closest_guardian = np.minimum(self.closest_guardian, d)
        to_o = float(np.hypot(*r_t))
        if to_o < self.closest_origin:
            self.closest_origin, self.t_closest_origin = to_o, self.t

    # ---- outcome ------------------------------------------------------------------------------
    def capturer(self) -> int | None:
        """The guardian that captured first (lowest id on a tie), or None."""
        if not self.tracker.captured.any():
            return None
        t_cap = np.where(self.tracker.captured, self.tracker.t_capture, np.inf)
        return int(np.argmin(t_cap))

    def closest_approach(self) -> TruthEvent:
        """The closest approach of the intruder to O and to each guardian so far."""
        nearest = int(np.argmin(self.closest_guardian))
        return TruthEvent("closest_approach", self.tick, self.t, {
            "to_origin_m": self.closest_origin, "t_origin_s": self.t_closest_origin,
            "to_guardian_m": [float(x) for x in self.closest_guardian],
            "nearest_guardian": nearest, "closest_m": float(self.closest_guardian[nearest])})

    def summary(self) -> dict[str, Any]:
        """The outcome of the run so far (the world's run_end event carries it)."""
        who = self.capturer()
        return {
            "ticks": self.tick,
            "sim_time_s": self.t,
            "captured": who is not None,
            "capturer": who,
            "t_capture_s": None if who is None else float(self.tracker.t_capture[who]),
            "closest_approach_m": float(np.min(self.closest_guardian)),
            "closest_to_origin_m": float(self.closest_origin),
            "encounters": [int(i) for i in np.flatnonzero(self.encountered)],
            "pursuers": [int(i) for i in np.flatnonzero(self.pursued)],
            "gamma": self.scenario.gamma,
            "alpha": self.scenario.alpha,
        }

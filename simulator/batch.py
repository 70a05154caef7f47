"""The Monte Carlo engine: many independent trials of one scenario at once. Pure numpy.

State is held as arrays of shape (trials, guardians, 2) and advanced tick by tick with the very
functions the agent and world processes use: (A1)/(A2) `agent.perception.update_identity`, the
law of eq. (13) with eqs. (5) and (9) `agent.control.guardian_accel`, the vehicle model (A3,
delay, lag) `simulator.dynamics.step`, the initial conditions of `simulator.initial` and the
capture decision of Definition 1 `simulator.outcome.CaptureTracker`. Nothing here re-implements
them; `run_reference` is the plain one-trial loop over `agent.controller.decide` (what each agent
process runs) against which the tests and the benchmark check this engine.

Trials and seeds. Trial k of a batch with seed S uses the seed s_k = S + k (`trial_seeds`), and
draws its initial conditions exactly as the world process does for ``mosquito run --seed s_k``:
``rng = np.random.default_rng(s_k)``, guardians first, then the intruder. Each trial is a pure
function of (scenario, s_k): the same whichever batch, chunk, worker or machine runs it.

One tick of length dt, at t_k = k dt (the world's order):

1. the intruder is at r_T(t_k) = r_T(0) + v_T t_k (constant velocity, Section II);
2. every guardian applies (A2) to its distance from the intruder; lambda_i = 1 while it knows
   it (pursuit starts at rho_p, lasts while within rho_a);
3. its command is eq. (13); the vehicle model advances it to t_{k+1};
4. Definition 1 on a finite horizon: a guardian's hold grows by dt if it pursued during the tick
   and the target is still within rho_a at t_{k+1}; it has captured once the hold reaches
   `capture_hold_s`.

A trial ends at the horizon (`timing.duration_s`) or, earlier, once it is decided (checked every
`CHECK_EVERY` ticks): a guardian captured; or no capture can complete before the horizon; or
nobody pursues and the intruder has passed out of everybody's reach (see `_escaped`). Ending
early never changes a trial's outcome, only the time spent on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.config import Formation, Scenario
from agent.control import LawParams, guardian_accel, law_params
from agent.controller import Bodies, MemoryState, decide
from agent.messages import INTRUDER_ID
from agent.perception import Kind, Phase, update_identity
from simulator.dynamics import VehicleState, initial_state, step
from simulator.initial import (
    center_saturation,
    draw_guardians,
    draw_intruder,
    initial_guardians,
    intruder_line,
    place_guardians,
    place_intruder,
)
from simulator.outcome import CaptureTracker

#: ticks between two checks of whether the live trials are decided
CHECK_EVERY = 5


def trial_seeds(seed: int, trials: int, start: int = 0) -> np.ndarray:
    """The seeds s_k = seed + k of trials k = start .. start + trials - 1 (int64)."""
    return np.arange(start, start + trials, dtype=np.int64) + int(seed)


@dataclass(frozen=True)
class Draws:
    """Per-seed uniform variates (see `simulator.initial`), stacked over trials."""

    seeds: np.ndarray
    """(T,) int64"""
    guardians: dict[str, np.ndarray]
    """(T, N) each"""
    intruder: dict[str, np.ndarray]
    """(T,) each"""


def draw(scenario: Scenario, seeds: np.ndarray) -> Draws:
    """Each seed's variates, drawn as the world does: ``default_rng(s)``, guardians, intruder.

    The variates depend only on the formation kind and on which intruder values are left open,
    not on the orbit, so one `Draws` serves every cell of a sweep.
    """
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    g_rows, i_rows = [], []
    for s in seeds:
        rng = np.random.default_rng(int(s))
        g_rows.append(draw_guardians(scenario, rng))
        i_rows.append(draw_intruder(scenario, rng))
    g = {k: np.stack([r[k] for r in g_rows]) for k in (g_rows[0] if g_rows else {})}
    i = {k: np.stack([r[k] for r in i_rows]) for k in (i_rows[0] if i_rows else {})}
    return Draws(seeds, g, i)


@dataclass(frozen=True)
class Trials:
    """Initial conditions of a batch of trials."""

    seeds: np.ndarray
    """(T,) int64"""
    pos: np.ndarray
    """(T, N, 2) guardians' positions at t = 0 [m]"""
    vel: np.ndarray
    """(T, N, 2) guardians' velocities at t = 0 [m/s]"""
    r0: np.ndarray
    """(T, 2) intruder's position at t = 0 [m]"""
    v_t: np.ndarray
    """(T, 2) intruder's constant velocity [m/s]"""

    @staticmethod
    def concat(parts: list[Trials]) -> Trials:
        return Trials(*(np.concatenate([getattr(p, f) for p in parts])
                        for f in ("seeds", "pos", "vel", "r0", "v_t")))


def place(scenario: Scenario, draws: Draws) -> Trials:
    """Initial conditions of every trial from its variates (vectorized `simulator.initial`)."""
    shape = (len(draws.seeds),)
    pos, vel = place_guardians(scenario, draws.guardians, shape)
    r0, v = place_intruder(scenario, draws.intruder, pos, shape)
    return Trials(draws.seeds, pos, vel, r0, v)


def initial_trials(scenario: Scenario, seeds: np.ndarray) -> Trials:
    return place(scenario, draw(scenario, seeds))


@dataclass(frozen=True)
class Outcome:
    """What happened in each trial: arrays over trials."""

    seeds: np.ndarray
    captured: np.ndarray
    """(T,) bool: some guardian captured (Definition 1, held capture_hold_s)"""
    t_capture: np.ndarray
    """(T,) time of the first capture [s], NaN if none"""
    capturer: np.ndarray
    """(T,) id of the first guardian that captured, -1 if none"""
    t_encounter: np.ndarray
    """(T,) time the first guardian started pursuit (close encounter, within rho_p) [s]"""
    t_end: np.ndarray
    """(T,) time the trial was decided or reached the horizon [s]"""
    guardian_steps: int
    """guardian-ticks simulated over the batch (the engine's work)"""

    @property
    def n(self) -> int:
        return int(self.captured.size)

    @property
    def k(self) -> int:
        return int(np.count_nonzero(self.captured))

    @property
    def encountered(self) -> np.ndarray:
        return np.isfinite(self.t_encounter)

    @staticmethod
    def concat(parts: list[Outcome]) -> Outcome:
        return Outcome(*(np.concatenate([getattr(p, f) for p in parts])
                         for f in ("seeds", "captured", "t_capture", "capturer", "t_encounter",
                                   "t_end")),
                       sum(p.guardian_steps for p in parts))


# ---- when a trial is decided -----------------------------------------------------------------


def escape_rule(scenario: Scenario) -> str | None:
    """Which proof that the intruder can no longer be met applies to this scenario's swarm.

    "energy": the swarming terms are the central force of eq. (9) alone, with neither latency
    nor noise: a swarming guardian's energy E = v^2/2 + U(|r|) (Remark 1's potential) is
    conserved, up to the integrator's drift, so it stays within U^-1(E) of O.
    "coast": static formation without latency or noise: a guardian that is not pursuing moves
    at constant velocity. None: no such bound; such trials run to the horizon.
    """
    v, g = scenario.vehicle, scenario.gains
    if v.delay_s > 0 or v.lag_s > 0 or v.accel_noise > 0 or g.k_avoid > 0:
        return None
    if scenario.swarm.formation is Formation.STATIC:
        return "coast"
    if g.h_des is None and g.k_damp == 0:
        return "energy"
    return None


def reach(r: np.ndarray, v: np.ndarray, k: float, u: float) -> np.ndarray:
    """U^-1(E) for E = |v|^2/2 + U(|r|), U of Remark 1 (K_center k, saturation u) [m]."""
    rho = np.sqrt(np.sum(r * r, axis=-1))
    core = u / k
    pot = np.where(rho < core, 0.5 * k * rho * rho, u * (rho - 0.5 * core))
    e = 0.5 * np.sum(v * v, axis=-1) + pot
    return np.where(e < 0.5 * u * core, np.sqrt(2.0 * e / k), e / u + 0.5 * core)


def _escaped(rule: str | None, scenario: Scenario, pos: np.ndarray, vel: np.ndarray,
             r_t: np.ndarray, v_t: np.ndarray, pursuing: np.ndarray) -> np.ndarray:
    """(A,) True where nobody pursues and no guardian can come within rho_p of the intruder.

    "energy": the intruder recedes from O, faster than twice the measured energy drift of the
    sampled-data orbit can widen a guardian's reach (|dE/dt| ~ u^2 dt / 2), and is farther
    from O than every guardian's reach plus rho_p (with 2 % + 2 cm of margin).
    "coast": every guardian recedes from the intruder at constant relative velocity and is
    farther than rho_p from it.
    """
    rho_p = scenario.perception.rho_p
    idle = ~np.any(pursuing, axis=-1)
    if rule == "energy":
        u = center_saturation(scenario)
        far = np.max(reach(pos, vel, scenario.gains.k_center, u), axis=-1)
        dist_o = np.sqrt(np.sum(r_t * r_t, axis=-1))
        radial = np.sum(r_t * v_t, axis=-1) / np.maximum(dist_o, 1e-12)
        out = dist_o > 1.02 * far + 0.02 + rho_p
        return idle & out & (radial > 2.0 * u * scenario.timing.dt)
    if rule == "coast":
        dr = r_t[..., None, :] - pos
        dv = v_t[..., None, :] - vel
        away = (np.sum(dr * dv, axis=-1) >= 0) & (np.sum(dr * dr, axis=-1) > rho_p * rho_p)
        return idle & np.all(away, axis=-1)
    return np.zeros(idle.shape, dtype=bool)


def _decided(rule: str | None, scenario: Scenario, state: VehicleState, r_t: np.ndarray,
             v_t: np.ndarray, known: np.ndarray, tracker: CaptureTracker, remaining_s: float
             ) -> np.ndarray:
    """(A,) whether each trial's outcome is fixed: captured, hopeless, or escaped."""
    captured = tracker.any_captured()
    hopeless = np.max(tracker.held, axis=-1) + remaining_s < tracker.hold_s - 1e-9
    return captured | hopeless | _escaped(rule, scenario, state.pos, state.vel, r_t, v_t, known)


# ---- the engine ------------------------------------------------------------------------------


def _distance(r_t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(..., N) guardian-intruder distances [m]: the same bits as `agent.perception.perceive`'s
    sqrt(sum(d^2)) (a sum of two terms is x + y in either form), without a slow 2-term reduce."""
    dx = pos[..., 0] - r_t[..., None, 0]
    dy = pos[..., 1] - r_t[..., None, 1]
    return np.sqrt(dx * dx + dy * dy)


def _neighbours(scenario: Scenario, pos: np.ndarray, vel: np.ndarray, r_t: np.ndarray,
                v_t: np.ndarray, known: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bodies each guardian perceives for eq. (14), as `agent.controller.decide` selects them:
    every guardian within the sense range but itself, never the intruder. (A, N, N+1, 2) /
    (A, N, N+1)."""
    a, n = pos.shape[:2]
    bodies_r = np.concatenate([pos, r_t[:, None, :]], axis=1)
    bodies_v = np.concatenate([vel, v_t[:, None, :]], axis=1)
    diff = bodies_r[:, None, :, :] - pos[:, :, None, :]
    seen = np.sqrt(np.sum(diff * diff, axis=-1)) <= scenario.sense_range
    seen[:, np.arange(n), np.arange(n)] = False
    seen[:, :, n] = False  # S_avoid holds guardians only (docs/architecture.md)
    r_nb = np.broadcast_to(bodies_r[:, None], (a, n, n + 1, 2))
    v_nb = np.broadcast_to(bodies_v[:, None], (a, n, n + 1, 2))
    return r_nb, v_nb, seen


def _accel(scenario: Scenario, p: LawParams, state: VehicleState, r_t: np.ndarray,
           v_t: np.ndarray, known: np.ndarray) -> np.ndarray:
    """eq. (13) for every guardian, in two calls of `guardian_accel`: all guardians as swarming
    (lambda = 0, where it skips eq. (5)), then the few pursuers (lambda = 1) again.

    Eq. (13) is elementwise, so this gives the very bits of one call with lambda = known.
    """
    nb = (_neighbours(scenario, state.pos, state.vel, r_t, v_t, known)
          if p.k_avoid > 0 else (None, None, None))
    a_n = known.shape
    acc = guardian_accel(state.pos, state.vel, np.zeros(a_n), r_t[:, None, :], v_t[:, None, :],
                         *nb, p)
    if np.any(known):
        rows = np.nonzero(known)
        sub_nb = tuple(x[rows] for x in nb) if nb[0] is not None else nb
        acc[rows] = guardian_accel(state.pos[rows], state.vel[rows], np.ones(len(rows[0])),
                                   r_t[rows[0]], v_t[rows[0]], *sub_nb, p)
    return acc


def _noise_generators(scenario: Scenario, seeds: np.ndarray) -> list[np.random.Generator]:
    """Each trial's generator after its initial draws (acceleration noise continues it)."""
    gens = []
    for s in seeds:
        rng = np.random.default_rng(int(s))
        draw_guardians(scenario, rng)
        draw_intruder(scenario, rng)
        gens.append(rng)
    return gens


def simulate(scenario: Scenario, trials: Trials, params: LawParams | None = None, *,
             one_pursuit: bool = False) -> Outcome:
    """Run every trial of `trials` under `scenario`'s physics, law and timing.

    one_pursuit: a guardian whose pursuit ended without capture no longer counts (Prop. 1's
    question: does the pursuit that starts at the encounter capture?). Off by default, as in the
    world process: there a guardian that lost the target may meet it again and capture it.
    """
    p = params or law_params(scenario)
    veh, per, tim = scenario.vehicle, scenario.perception, scenario.timing
    dt, ticks = tim.dt, scenario.ticks
    total, n = trials.pos.shape[:2]
    rule = escape_rule(scenario)
    noisy = veh.accel_noise > 0
    gens = _noise_generators(scenario, trials.seeds) if noisy else []

    captured = np.zeros(total, dtype=bool)
    t_capture = np.full(total, np.nan)
    capturer = np.full(total, -1, dtype=np.int64)
    t_encounter = np.full(total, np.nan)
    t_end = np.full(total, ticks * dt)
    steps = 0

    idx = np.arange(total)
    state = initial_state(trials.pos, trials.vel, veh, dt)
    r0, v_t = trials.r0.astype(float), trials.v_t.astype(float)
    known = np.zeros((total, n), dtype=bool)
    spent = np.zeros((total, n), dtype=bool)
    tracker = CaptureTracker.zeros((total, n), tim.capture_hold_s)
    d = _distance(r0, state.pos)
    for k in range(ticks):
        if idx.size == 0:
            break
        r_t = r0 + v_t * (k * dt)  # step 1
        known = update_identity(d, known, per.rho_p, per.rho_a)  # step 2, (A2)
        first = np.isnan(t_encounter[idx]) & np.any(known, axis=-1)
        t_encounter[idx[first]] = k * dt
        acc = _accel(scenario, p, state, r_t, v_t, known)  # step 3, eq. (13)
        noise = (np.stack([gens[j].standard_normal((n, 2)) for j in idx]) if noisy else None)
        state = step(state, acc, veh, dt, noise)
        steps += idx.size * n
        t1 = (k + 1) * dt
        r_t1 = r0 + v_t * t1
        d = _distance(r_t1, state.pos)
        holding = known & (d <= per.rho_a)
        if one_pursuit:
            spent |= known & ~holding & ~tracker.captured
            holding &= ~spent
        new = tracker.update(holding, t1, dt)  # step 4, Definition 1
        if np.any(new):
            rows = np.flatnonzero(np.any(new, axis=-1))
            fresh = rows[~captured[idx[rows]]]
            captured[idx[fresh]] = True
            t_capture[idx[fresh]] = t1
            capturer[idx[fresh]] = np.argmax(new[fresh], axis=-1)
        if (k + 1) % CHECK_EVERY == 0:
            done = _decided(rule, scenario, state, r_t1, v_t, known, tracker, (ticks - k - 1) * dt)
            if one_pursuit:
                done |= np.all(spent, axis=-1)
            if np.any(done):
                t_end[idx[done]] = t1
                keep = ~done
                idx = idx[keep]
                state = VehicleState(state.pos[keep], state.vel[keep], state.acc[keep],
                                     state.pipe[:, keep])
                r0, v_t, known, d, spent = r0[keep], v_t[keep], known[keep], d[keep], spent[keep]
                tracker = CaptureTracker(tracker.hold_s, tracker.held[keep],
                                         tracker.captured[keep], tracker.t_capture[keep])
    return Outcome(trials.seeds.copy(), captured, t_capture, capturer, t_encounter, t_end,
                   int(steps))


def run_batch(scenario: Scenario, seeds: np.ndarray) -> Outcome:
    """Draw and run one trial per seed (trial k of ``mosquito run --seed seeds[k]``)."""
    return simulate(scenario, initial_trials(scenario, np.asarray(seeds)))


# ---- the plain reference loop ----------------------------------------------------------------


def run_reference(scenario: Scenario, seed: int) -> Outcome:
    """One trial, one guardian at a time, through `agent.controller.decide` as each agent process
    runs it, with the world's vehicle model and capture decision. Slow; for tests and benches.
    """
    veh, per, tim = scenario.vehicle, scenario.perception, scenario.timing
    dt, ticks, n = tim.dt, scenario.ticks, scenario.swarm.n
    params = law_params(scenario)
    rule = escape_rule(scenario)
    rng = np.random.default_rng(int(seed))
    pos, vel = initial_guardians(scenario, rng)
    r0, v_t = intruder_line(scenario, rng, pos)
    state = initial_state(pos, vel, veh, dt)
    memory = [MemoryState() for _ in range(n)]
    tracker = CaptureTracker.zeros((1, n), tim.capture_hold_s)
    ids = np.array([*range(n), INTRUDER_ID], dtype=np.int64)
    kinds = np.array([Kind.GUARDIAN] * n + [Kind.INTRUDER], dtype=np.int64)
    cap, t_cap, who, t_enc, t_end, steps = False, math.nan, -1, math.nan, ticks * dt, 0
    for k in range(ticks):
        r_t = r0 + v_t * (k * dt)
        bodies = Bodies(ids, kinds, np.vstack([state.pos, r_t]), np.vstack([state.vel, v_t]))
        acc = np.zeros((n, 2))
        pursuing = np.zeros(n, dtype=bool)
        for i in range(n):
            dec = decide(i, bodies, memory[i], scenario, params)
            acc[i], memory[i] = dec.acc, dec.state
            pursuing[i] = dec.phase is Phase.PURSUIT
        if math.isnan(t_enc) and pursuing.any():
            t_enc = k * dt
        noise = rng.standard_normal((n, 2)) if veh.accel_noise > 0 else None
        state = step(state, acc, veh, dt, noise)
        steps += n
        t1 = (k + 1) * dt
        r_t1 = r0 + v_t * t1
        d = _distance(r_t1, state.pos)
        new = tracker.update((pursuing & (d <= per.rho_a))[None], t1, dt)[0]
        if new.any() and not cap:
            cap, t_cap, who = True, t1, int(np.argmax(new))
        if (k + 1) % CHECK_EVERY == 0:
            one = VehicleState(state.pos[None], state.vel[None], state.acc[None],
                               state.pipe[:, None])
            if _decided(rule, scenario, one, r_t1[None], v_t[None], pursuing[None], tracker,
                        (ticks - k - 1) * dt)[0]:
                t_end = t1
                break
    return Outcome(np.array([seed], dtype=np.int64), np.array([cap]), np.array([t_cap]),
                   np.array([who]), np.array([t_enc]), np.array([t_end]), steps)

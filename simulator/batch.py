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

The encounter criterion of Section III-C. Besides the simulated pursuit (Definition 1), the
paper scores an orbit by the chance that a guardian meets the intruder (comes within rho_p, the
moment (A2) reveals it) with a relative velocity that satisfies eq. (6), ||v_T - v_i|| <= v0.
The engine records, for every guardian, the relative speed ||v_T - v_i(t_k)|| at the first tick
t_k at which it knows the intruder (`Outcome.v_encounter`): a pure function of the swarming
motion up to that tick, which the pursuit of others does not change where guardians do not
avoid each other. A trial that ends at its capture may still hold later first encounters, so
`simulate(align=v_stop)` keeps each trial running until its eq. (6) outcome is fixed as well:
some guardian met the intruder at a relative speed <= v_stop, or every guardian that has not
met it can no longer (`unreachable`), or the horizon. Every other field of the outcome is the
same bits as without it (the extra ticks come after the capture is decided).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent import theory
from agent.config import Formation, Scenario
from agent.control import LawParams, guardian_accel, law_params
from agent.controller import Bodies, MemoryState, decide
from agent.errors import ConfigError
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
#: guardians per block of the integration (`_advance`): small enough for the cache, large
#: enough to amortize numpy's per-call overhead (measured: 6000 twice as fast per guardian-step
#: as 12000, 1.3 times as fast as 2400)
CHUNK_GUARDIANS = 6000


def align_speeds(scenario: Scenario) -> tuple[float, float]:
    """(v0, bound) [m/s]: eq. (6)'s v0 = sqrt(u_max (rho_a^2 - rho_p^2) / rho_a), and the bound
    sqrt(c (rho_a^2 - rho_p^2)) that the proof of Prop. 2 gives for the gain c (docs/theory.md:
    v0 is not a guarantee for c < u_max / rho_a). The two thresholds of `Outcome.aligned`."""
    p = scenario.perception
    return (float(theory.v0_physical(scenario.vehicle.u_max, p.rho_a, p.rho_p)),
            float(theory.capture_speed_bound(scenario.gains.c, p.rho_a, p.rho_p)))


def one_straight_intruder(scenario: Scenario) -> None:
    """This engine flies the paper's case, one straight intruder; anything else is refused
    (ConfigError) with where to go instead."""
    tables = scenario.intruders
    if len(tables) != 1 or tables[0].count != 1 or tables[0].strategy != "straight":
        what = ", ".join(f"{t.count} x {t.strategy}" for t in tables)
        raise ConfigError(f"simulator.batch flies one straight intruder, this scenario has "
                          f"{what}: use simulator.multi.simulate_multi (mosquito sweep "
                          "intruders)")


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
    one_straight_intruder(scenario)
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
    v_encounter: np.ndarray | None = None
    """(T, N) each guardian's relative speed ||v_T - v_i|| at its first encounter (the first
    tick it knew the intruder) [m/s]; NaN where it had none before the trial ended"""

    @property
    def n(self) -> int:
        return int(self.captured.size)

    @property
    def k(self) -> int:
        return int(np.count_nonzero(self.captured))

    @property
    def encountered(self) -> np.ndarray:
        return np.isfinite(self.t_encounter)

    def aligned(self, v0: float) -> np.ndarray:
        """(T,) bool: some guardian met the intruder at a relative speed <= v0 (eq. 6). Exact for
        every v0 >= the `align` speed the trials ran with (see `simulate`)."""
        v = self.v_encounter
        return np.zeros(self.n, dtype=bool) if v is None else np.any(v <= v0, axis=-1)

    @staticmethod
    def concat(parts: list[Outcome]) -> Outcome:
        return Outcome(*(np.concatenate([getattr(p, f) for p in parts])
                         for f in ("seeds", "captured", "t_capture", "capturer", "t_encounter",
                                   "t_end")),
                       sum(p.guardian_steps for p in parts),
                       None if any(p.v_encounter is None for p in parts)
                       else np.concatenate([p.v_encounter for p in parts]))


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
    if (v.delay_s > 0 or v.lag_s > 0 or v.accel_noise > 0 or g.k_avoid > 0
            or g.k_align > 0):  # F_align exchanges energy between guardians
        return None
    if scenario.swarm.law != "paper":  # a plug-in law: no proof about its orbits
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
    """(A,) True where nobody pursues and no guardian can come within rho_p of the intruder
    (`unreachable` over all of them)."""
    return ~np.any(pursuing, axis=-1) & unreachable(rule, scenario, pos, vel, r_t, v_t)


def unreachable(rule: str | None, scenario: Scenario, pos: np.ndarray, vel: np.ndarray,
                 r_t: np.ndarray, v_t: np.ndarray, unmet: np.ndarray | None = None
                 ) -> np.ndarray:
    """(A,) True where no guardian of `unmet` (A, N; None: all) can come within rho_p of the
    intruder any more (rows with none: True), by the scenario's `escape_rule`:

    "energy": the intruder recedes from O, faster than twice the measured energy drift of the
    sampled-data orbit can widen a guardian's reach (|dE/dt| ~ u^2 dt / 2), and is farther
    from O than each of those guardians' reach plus rho_p (with 2 % + 2 cm of margin).
    "coast": each of those guardians recedes from the intruder at constant relative velocity
    and is farther than rho_p from it. None: no such proof (False).
    A guardian that has not met the intruder swarms, and under either rule its motion does not
    depend on the others' (no F_avoid), so the proof needs nothing of the guardians outside
    `unmet`.
    """
    rho_p = scenario.perception.rho_p
    none = np.zeros(pos.shape[:-2], dtype=bool) if unmet is None else ~np.any(unmet, axis=-1)
    if rule == "energy":
        u = center_saturation(scenario)
        r = reach(pos, vel, scenario.gains.k_center, u)  # >= 0: 0 stands for "not counted"
        far = np.max(r if unmet is None else np.where(unmet, r, 0.0), axis=-1)
        dist_o = np.sqrt(np.sum(r_t * r_t, axis=-1))
        radial = np.sum(r_t * v_t, axis=-1) / np.maximum(dist_o, 1e-12)
        out = (dist_o > 1.02 * far + 0.02 + rho_p) & (radial > 2.0 * u * scenario.timing.dt)
        return none | out
    if rule == "coast":
        dr = r_t[..., None, :] - pos
        dv = v_t[..., None, :] - vel
        away = (np.sum(dr * dv, axis=-1) >= 0) & (np.sum(dr * dr, axis=-1) > rho_p * rho_p)
        return none | np.all(away if unmet is None else away | ~unmet, axis=-1)
    return none


def _decided(rule: str | None, scenario: Scenario, state: VehicleState, r_t: np.ndarray,
             v_t: np.ndarray, known: np.ndarray, tracker: CaptureTracker, remaining_s: float
             ) -> np.ndarray:
    """(A,) whether each trial's outcome is fixed: captured, hopeless, or escaped."""
    captured = tracker.any_captured()
    hopeless = np.max(tracker.held, axis=-1) + remaining_s < tracker.hold_s - 1e-9
    return captured | hopeless | _escaped(rule, scenario, state.pos, state.vel, r_t, v_t, known)


def _decided_live(rule: str | None, scenario: Scenario, live: _Live, r_t: np.ndarray,
                  remaining_s: float) -> np.ndarray:
    """`_decided` for the live trials, with the same bits, evaluating each test only where the
    cheaper ones leave it open.

    Hopeless needs a hold that can no longer complete, so none while remaining_s >= the hold
    (held >= 0). Escaped needs a trial nobody pursues, and, in the "energy" rule, an intruder
    receding from O and farther from it than rho_p + 0.02 (the bound with a reach of 0, and
    every reach is >= 0), so the reaches of the guardians are computed only for those trials;
    the "coast" rule is cheap already.
    """
    tracker = live.tracker
    done = tracker.any_captured()
    if remaining_s < tracker.hold_s - 1e-9:
        done |= np.max(tracker.held, axis=-1) + remaining_s < tracker.hold_s - 1e-9
    if rule == "energy":
        idle = ~live.pursuing
        r2 = r_t[:, 0] * r_t[:, 0] + r_t[:, 1] * r_t[:, 1]
        dist_o = np.sqrt(r2)
        radial = (r_t[:, 0] * live.v_t[:, 0] + r_t[:, 1] * live.v_t[:, 1]
                  ) / np.maximum(dist_o, 1e-12)
        receding = radial > 2.0 * center_saturation(scenario) * scenario.timing.dt
        rows = np.flatnonzero(idle & receding
                              & (dist_o > 0.02 + scenario.perception.rho_p))  # reach 0
        if rows.size:
            st = live.state
            done[rows] |= _escaped(rule, scenario, st.pos[rows], st.vel[rows], r_t[rows],
                                   live.v_t[rows], live.known[rows])
    elif rule is not None:
        st = live.state
        done |= _escaped(rule, scenario, st.pos, st.vel, r_t, live.v_t, live.known)
    return done


# ---- the engine ------------------------------------------------------------------------------


def _distance(r_t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(..., N) guardian-intruder distances [m]: the same bits as `agent.perception.perceive`'s
    sqrt(sum(d^2)) (a sum of two terms is x + y in either form), without a slow 2-term reduce."""
    dx = pos[..., 0] - r_t[..., None, 0]
    dy = pos[..., 1] - r_t[..., None, 1]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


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


def _advance(scenario: Scenario, p: LawParams, live: _Live, r_t: np.ndarray,
             pairs: tuple[np.ndarray, np.ndarray], noise: np.ndarray | None) -> None:
    """Step 3 for every live trial: eq. (13), then the vehicle model `step`, in place.

    Eq. (13) runs in two calls of `guardian_accel`: every guardian as swarming (lambda = 0,
    where it skips eq. (5)), and the few pursuers, `pairs` = (trial rows, guardian columns) of
    `live.known`, again with lambda = 1; eq. (13) is elementwise, so this gives the very bits of
    one call with lambda = known. The swarming call and the step run over blocks of
    CHUNK_GUARDIANS guardians: their dozens of temporaries then stay in the cache.
    """
    st, v_t = live.state, live.v_t
    nb = (_neighbours(scenario, st.pos, st.vel, r_t, v_t, live.known)
          if p.k_avoid > 0 or p.k_align > 0 or (p.law is not None and p.law.neighbours)
          else (None, None, None))
    chase = None
    if pairs[0].size:
        sub_nb = tuple(x[pairs] for x in nb) if nb[0] is not None else nb
        chase = guardian_accel(st.pos[pairs], st.vel[pairs], 1.0, r_t[pairs[0]], v_t[pairs[0]],
                               *sub_nb, p)
    live.state = integrate(scenario, p, st, nb, pairs, chase, noise)


def integrate(scenario: Scenario, p: LawParams, st: VehicleState, nb: tuple, pairs: tuple,
              chase: np.ndarray | None, noise: np.ndarray | None) -> VehicleState:
    """Eq. (13) as swarming for every guardian of `st` (trials, N), the pursuers' `chase`
    accelerations (already computed, rows of `pairs` sorted) put in their place, and the
    vehicle model, over blocks of CHUNK_GUARDIANS guardians, in place. `nb`: the neighbours of
    eq. (14) (or Nones). Shared by this engine and `simulator.multi`."""
    veh, dt = scenario.vehicle, scenario.timing.dt
    size, n = st.pos.shape[:2]
    block = max(1, CHUNK_GUARDIANS // max(n, 1))
    acc, pipe = np.empty_like(st.acc), np.empty_like(st.pipe)
    for lo in range(0, size, block):
        s = slice(lo, lo + block)
        a = guardian_accel(st.pos[s], st.vel[s], 0.0, None, None, *(x[s] if x is not None
                           else None for x in nb), p)
        if chase is not None:  # the pursuers of this block: pairs are sorted by row
            i0, i1 = np.searchsorted(pairs[0], (lo, lo + block))
            a[pairs[0][i0:i1] - lo, pairs[1][i0:i1]] = chase[i0:i1]
        out = step(VehicleState(st.pos[s], st.vel[s], st.acc[s], st.pipe[:, s]), a, veh, dt,
                   None if noise is None else noise[s], inplace=True)
        acc[s], pipe[:, s] = out.acc, out.pipe
    return VehicleState(st.pos, st.vel, acc, pipe)


def _noise_generators(scenario: Scenario, seeds: np.ndarray) -> list[np.random.Generator]:
    """Each trial's generator after its initial draws (acceleration noise continues it)."""
    gens = []
    for s in seeds:
        rng = np.random.default_rng(int(s))
        draw_guardians(scenario, rng)
        draw_intruder(scenario, rng)
        gens.append(rng)
    return gens


class _Live:
    """The trials of a batch still running, as arrays over them; `keep` drops decided ones."""

    def __init__(self, trials: Trials, vehicle, dt: float, hold_s: float) -> None:
        total, n = trials.pos.shape[:2]
        state = initial_state(trials.pos, trials.vel, vehicle, dt)
        self.state = state
        self.idx = np.arange(total)
        """(A,) each live trial's row in the batch"""
        self.r0, self.v_t = trials.r0.astype(float), trials.v_t.astype(float)
        self.known = np.zeros((total, n), dtype=bool)
        """(A, N) lambda_i: who knows the intruder (pursues)"""
        self.pursuing = np.zeros(total, dtype=bool)
        """(A,) whether any guardian pursues"""
        self.unmet = np.ones(total, dtype=bool)
        """(A,) no guardian has pursued yet (t_encounter still open)"""
        self.met = np.zeros((total, n), dtype=bool)
        """(A, N) each guardian has had its first encounter"""
        self.v_min = np.full(total, np.inf)
        """(A,) the smallest relative speed at a first encounter so far [m/s]"""
        self.spent = np.zeros((total, n), dtype=bool)
        self.tracker = CaptureTracker.zeros((total, n), hold_s)
        self.d = _distance(self.r0, self.state.pos)

    @property
    def size(self) -> int:
        return int(self.idx.size)

    def hold(self, pairs: tuple[np.ndarray, np.ndarray], rho_a: float, t1: float, dt: float,
             one_pursuit: bool) -> tuple[np.ndarray, np.ndarray]:
        """Step 4 (Definition 1) for the tick ending at t1; the (rows, columns) of the
        guardians that captured at it, in row-major order.

        `CaptureTracker.update` runs on the known guardians (`pairs`) only: elsewhere a
        guardian does not pursue, so its hold is 0 and stays 0 (it held during the last tick
        only if it knew the intruder then and the intruder was within rho_a at its end, and
        then it knows it now: (A2)), and nothing is captured; unless a hold of 0 captures
        every guardian at once (capture_hold_s <= 1e-9), where it runs on all of them.
        """
        tr = self.tracker
        if tr.hold_s - 1e-9 <= 0:
            holding = self.known & (self.d <= rho_a)
            if one_pursuit:
                self.spent |= self.known & ~holding & ~tr.captured
                holding &= ~self.spent
            return np.nonzero(tr.update(holding, t1, dt))
        holding = self.d[pairs] <= rho_a
        if one_pursuit:  # a pursuit that ended without capture is spent
            spent = self.spent[pairs] | (~holding & ~tr.captured[pairs])
            self.spent[pairs] = spent
            holding &= ~spent
        sub = CaptureTracker(tr.hold_s, tr.held[pairs], tr.captured[pairs], tr.t_capture[pairs])
        new = sub.update(holding, t1, dt)
        tr.held[pairs], tr.captured[pairs], tr.t_capture[pairs] = sub.held, sub.captured, \
            sub.t_capture
        return pairs[0][new], pairs[1][new]

    def keep(self, rows: np.ndarray) -> None:
        st, tr = self.state, self.tracker
        self.state = VehicleState(st.pos[rows], st.vel[rows], st.acc[rows], st.pipe[:, rows])
        self.tracker = CaptureTracker(tr.hold_s, tr.held[rows], tr.captured[rows],
                                      tr.t_capture[rows])
        for name in ("idx", "r0", "v_t", "known", "pursuing", "unmet", "met", "v_min", "spent",
                     "d"):
            setattr(self, name, getattr(self, name)[rows])


def simulate(scenario: Scenario, trials: Trials, params: LawParams | None = None, *,
             one_pursuit: bool = False, align: float | None = None) -> Outcome:
    """Run every trial of `trials` under `scenario`'s physics, law and timing.

    one_pursuit: a guardian whose pursuit ended without capture no longer counts (Prop. 1's
    question: does the pursuit that starts at the encounter capture?). Off by default, as in the
    world process: there a guardian that lost the target may meet it again and capture it.
    align: a relative speed v_stop [m/s]; each trial then also runs until its eq. (6) outcome is
    fixed for every v0 >= v_stop (`Outcome.aligned`): a first encounter at <= v_stop, or no more
    first encounters possible (see the module docstring). None: trials end as soon as their
    capture is decided, and `v_encounter` holds the first encounters up to then.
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
    v_enc = np.full((total, n), np.nan)
    steps = 0

    live = _Live(trials, veh, dt, tim.capture_hold_s)
    r_t = live.r0 + live.v_t * (0 * dt)
    for k in range(ticks):
        if live.size == 0:
            break
        # step 1: r_t, the intruder at t_k (r_t1 of the last tick: the same expression)
        live.known = update_identity(live.d, live.known, per.rho_p, per.rho_a)  # step 2, (A2)
        pairs = np.nonzero(live.known)  # the pursuers: (trial rows, guardian columns)
        if pairs[0].size:
            first = pairs[0][live.unmet[pairs[0]]]
            if first.size:
                t_encounter[live.idx[first]] = k * dt
                live.unmet[first] = False
            new = ~live.met[pairs]
            if new.any():  # first encounters: ||v_T - v_i(t_k)||, eq. (6)'s relative speed
                rows, cols = pairs[0][new], pairs[1][new]
                dv = live.v_t[rows] - live.state.vel[rows, cols]
                speed = np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1])
                v_enc[live.idx[rows], cols] = speed
                live.met[rows, cols] = True
                np.minimum.at(live.v_min, rows, speed)
        noise = (np.stack([gens[j].standard_normal((n, 2)) for j in live.idx]) if noisy
                 else None)
        _advance(scenario, p, live, r_t, pairs, noise)  # step 3, eq. (13) and the vehicles
        steps += live.size * n
        t1 = (k + 1) * dt
        r_t = live.r0 + live.v_t * t1
        live.d = _distance(r_t, live.state.pos)
        rows, cols = live.hold(pairs, per.rho_a, t1, dt, one_pursuit)  # step 4, Definition 1
        if rows.size:
            rows, at = np.unique(rows, return_index=True)  # each trial's lowest guardian id
            fresh = ~captured[live.idx[rows]]
            captured[live.idx[rows[fresh]]] = True
            t_capture[live.idx[rows[fresh]]] = t1
            capturer[live.idx[rows[fresh]]] = cols[at[fresh]]
        if (k + 1) % CHECK_EVERY == 0:
            live.pursuing = np.zeros(live.size, dtype=bool)
            live.pursuing[pairs[0]] = True
            done = _decided_live(rule, scenario, live, r_t, (ticks - k - 1) * dt)
            if one_pursuit:
                done |= np.all(live.spent, axis=-1)
            if align is not None and done.any():
                rows = np.flatnonzero(done & (live.v_min > align))
                if rows.size:
                    st = live.state
                    done[rows] = unreachable(rule, scenario, st.pos[rows], st.vel[rows],
                                              r_t[rows], live.v_t[rows], ~live.met[rows])
            if done.any():
                t_end[live.idx[done]] = t1
                keep = np.flatnonzero(~done)
                live.keep(keep)
                r_t = r_t[keep]
    return Outcome(trials.seeds.copy(), captured, t_capture, capturer, t_encounter, t_end,
                   int(steps), v_enc)


def run_batch(scenario: Scenario, seeds: np.ndarray) -> Outcome:
    """Draw and run one trial per seed (trial k of ``mosquito run --seed seeds[k]``)."""
    return simulate(scenario, initial_trials(scenario, np.asarray(seeds)))


# ---- the plain reference loop ----------------------------------------------------------------


def run_reference(scenario: Scenario, seed: int) -> Outcome:
    """One trial, one guardian at a time, through `agent.controller.decide` as each agent process
    runs it, with the world's vehicle model and capture decision. Slow; for tests and benches.
    """
    one_straight_intruder(scenario)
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

"""The Monte Carlo engine for K intruders: any strategies, either assignment rule. Pure numpy.

`simulate_multi` runs many independent trials of a scenario with its `[[intruder]]` tables at
once; trial k of seed s is exactly ``WorldModel(scenario, s)`` stepped with every guardian's
`agent.controller.decide` (what the world and agent processes do), and `run_reference_multi` is
that plain one-trial loop, against which the tests check this engine bit for bit. Nothing here
re-implements a rule: (A1)/(A2) `agent.perception.update_identity`, the "nearer" rule
`agent.perception.yielded`, the law of eq. (13) `agent.control.guardian_accel`, the intruders
`agent.intruders.Intruders.step`, the vehicles `simulator.dynamics.step`, the initial draws of
`simulator.initial` and Definition 1 as `simulator.outcome.CaptureTracker` decides it.

Per seed: ``default_rng(s)`` draws the guardians, then every intruder table copy, then the
acceleration noise ((N, 2) normals per tick) where vehicle.accel_noise > 0. One tick at t_k:

1. every guardian applies (A2) to each intruder body (identity known, (trials, N, K)); it keeps
   its target while it still knows it, otherwise takes the nearest known intruder within rho_p
   (lowest index on a tie) that, under "nearer", no teammate it perceives (a guardian within
   the sense range) is nearer to; one target at a time;
2. the intruders step to t_{k+1} from the guardians at t_k; eq. (13) and the vehicle model
   advance the guardians;
3. Definition 1 per (guardian, intruder) pair: a pair's hold grows by dt while the guardian
   pursues that intruder with it within rho_a at both ends of the tick; intruder j is captured
   once some hold reaches capture_hold_s (the lowest guardian id on a tie).

The relative speed ||v_Tj - v_i(t_k)|| at the first tick guardian i knows intruder j is eq. (6)'s
encounter speed (`MultiOutcome.aligned`). A trial ends at the horizon or, checked every
`CHECK_EVERY` ticks, once its captures are fixed (each intruder captured, or no hold can
complete before the horizon) and, with `align`, every intruder has been met at <= align; or
where every intruder flies a straight line and the swarm has `simulator.batch.escape_rule`'s
bound, once nobody pursues and no guardian can come within rho_p of any intruder any more
(then nothing at all can change). Ending early never changes a capture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.config import Assignment, Scenario
from agent.control import LawParams, guardian_accel, law_params
from agent.controller import Bodies, MemoryState, decide
from agent.intruders import STRAIGHT, Course, Intruders, IntruderState
from agent.messages import INTRUDER_ID
from agent.perception import Phase, update_identity, yielded
from simulator.batch import CHECK_EVERY, CHUNK_GUARDIANS, escape_rule, integrate, unreachable
from simulator.dynamics import VehicleState, initial_state
from simulator.initial import draw_guardians, draw_intruders, place_guardians, place_intruders
from simulator.model import WorldModel

#: guardians per block of trials that `simulate_multi` runs together (a trial does not depend
#: on its block; this only sets the arrays' size): one block of `_advance`
BLOCK_GUARDIANS = CHUNK_GUARDIANS


@dataclass(frozen=True)
class MultiOutcome:
    """What happened to each intruder of each trial: arrays over trials (T), guardians (N) and
    intruder bodies (K, in id order)."""

    seeds: np.ndarray
    """(T,) int64"""
    captured: np.ndarray
    """(T, K) bool: intruder j captured (Definition 1, held capture_hold_s)"""
    capturer: np.ndarray
    """(T, K) the guardian that captured it first (lowest id on a tie), -1 if none"""
    t_capture: np.ndarray
    """(T, K) time of its capture [s], NaN if none"""
    v_encounter: np.ndarray
    """(T, N, K) ||v_Tj - v_i|| at the first tick guardian i knew intruder j [m/s]; NaN where
    it had not before the trial ended"""
    t_end: np.ndarray
    """(T,) time the trial ended [s]"""
    guardian_steps: int
    """guardian-ticks simulated (the engine's work)"""

    @property
    def trials(self) -> int:
        """T"""
        return int(self.seeds.size)

    @property
    def n(self) -> int:
        """N, the guardians"""
        return int(self.v_encounter.shape[1])

    @property
    def k(self) -> int:
        """K, the intruder bodies"""
        return int(self.captured.shape[1])

    def all_captured(self) -> np.ndarray:
        """(T,) every intruder captured"""
        return np.all(self.captured, axis=-1)

    def any_captured(self) -> np.ndarray:
        """(T,) some intruder captured"""
        return np.any(self.captured, axis=-1)

    def fraction(self) -> np.ndarray:
        """(T,) the fraction of the intruders captured"""
        return np.mean(self.captured, axis=-1)

    def aligned(self, v0: float) -> np.ndarray:
        """(T, K) some guardian met intruder j at a relative speed <= v0 (eq. 6); exact for
        every v0 >= the `align` speed the trials ran with."""
        return np.any(self.v_encounter <= v0, axis=1)

    @staticmethod
    def concat(parts: list[MultiOutcome]) -> MultiOutcome:
        return MultiOutcome(*(np.concatenate([getattr(p, f) for p in parts])
                              for f in ("seeds", "captured", "capturer", "t_capture",
                                        "v_encounter", "t_end")),
                            sum(p.guardian_steps for p in parts))


# ---- shared by the engine and the reference loop -------------------------------------------


def _finished(captured: np.ndarray, held: np.ndarray, v_min: np.ndarray, remaining_s: float,
              hold_s: float, align: float | None) -> np.ndarray:
    """(...) whether a trial's outcome is fixed: every intruder captured or beyond capture (no
    hold, (..., N, K), can reach hold_s in the remaining time; a new one starts from 0), and
    with `align` every intruder met at a relative speed <= align (v_min (..., K))."""
    fixed = captured | (np.max(held, axis=-2) + remaining_s < hold_s - 1e-9)
    done = np.all(fixed, axis=-1)
    if align is not None:
        done &= np.all(v_min <= align, axis=-1)
    return done


def _gone(rule: str | None, scenario: Scenario, g_pos: np.ndarray, g_vel: np.ndarray,
          i_pos: np.ndarray, i_vel: np.ndarray) -> np.ndarray:
    """(A,) True where no guardian (A, N, 2) can come within rho_p of any intruder (A, K, 2)
    any more (`simulator.batch.unreachable` for each): for trials where nobody pursues and
    every intruder flies a straight line, so nothing can happen any more, not even a first
    encounter. Captured intruders count too: a guardian that took one up again would leave
    the swarming orbit that bounds its reach."""
    out = np.ones(g_pos.shape[0], dtype=bool)
    for j in range(i_pos.shape[1]):
        out &= unreachable(rule, scenario, g_pos, g_vel, i_pos[:, j], i_vel[:, j])
    return out


def _escape_rule(scenario: Scenario, fleet: Intruders) -> str | None:
    """`simulator.batch.escape_rule` where every intruder flies a straight line (straight,
    offset, decoy), else None: a reactive or weaving intruder is not bounded by it."""
    if all(s.strategy.step is STRAIGHT.step for s in fleet.specs):
        return escape_rule(scenario)
    return None


def _speed(dv: np.ndarray) -> np.ndarray:
    """||dv|| over the last axis (eq. 6's relative speed) [m/s]."""
    return np.sqrt(dv[..., 0] * dv[..., 0] + dv[..., 1] * dv[..., 1])


# ---- the engine ------------------------------------------------------------------------------


def _distances(i_pos: np.ndarray, g_pos: np.ndarray) -> np.ndarray:
    """(A, N, K) guardian-intruder distances [m], the bits of `perceive`'s sqrt(sum(d^2))."""
    dx = g_pos[:, :, None, 0] - i_pos[:, None, :, 0]
    dy = g_pos[:, :, None, 1] - i_pos[:, None, :, 1]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def _teammates(g_pos: np.ndarray, rows: np.ndarray, cols: np.ndarray, sense_range: float
               ) -> np.ndarray:
    """(R, N) the guardians that guardian cols[r] of trial rows[r] perceives (itself not)."""
    me = g_pos[rows, cols]
    dx = g_pos[rows, :, 0] - me[:, None, 0]
    dy = g_pos[rows, :, 1] - me[:, None, 1]
    team = np.sqrt(dx * dx + dy * dy) <= sense_range
    team[np.arange(rows.size), cols] = False
    return team


def _any(x: np.ndarray) -> np.ndarray:
    """np.any(x, axis=-1) for a short last axis (K intruders), without a slow reduce."""
    out = x[..., 0].copy()
    for j in range(1, x.shape[-1]):
        out |= x[..., j]
    return out


def _targets(d: np.ndarray, known: np.ndarray, target: np.ndarray, g_pos: np.ndarray,
             rho_p: float, sense_range: float, nearer: bool) -> np.ndarray:
    """(A, N) each guardian's target after (A2) (intruder index, -1 none), as `perceive`: the
    current one while it is known, else the nearest known intruder within rho_p (lowest index
    on a tie) that, under "nearer", it has not `yielded`."""
    out = target.copy()
    r, c = np.nonzero(target >= 0)
    lost = ~known[r, c, target[r, c]]
    out[r[lost], c[lost]] = -1
    rows, cols = np.nonzero((out < 0) & _any(known & (d <= rho_p)))
    if rows.size == 0:
        return out
    d_rc = d[rows, cols]  # (R, K)
    open_ = known[rows, cols] & (d_rc <= rho_p)
    if nearer:
        team = _teammates(g_pos, rows, cols, sense_range)
        open_ &= ~yielded(d_rc, d[rows], team, cols, np.arange(d.shape[1]))
    pick = np.argmin(np.where(open_, d_rc, np.inf), axis=-1)  # the first: the lowest index
    ok = np.any(open_, axis=-1)
    out[rows[ok], cols[ok]] = pick[ok]
    return out


def _neighbours(scenario: Scenario, g_pos: np.ndarray, g_vel: np.ndarray, ist: IntruderState
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bodies each guardian perceives for eq. (14), as `decide` selects them: guardians then
    intruders (id order), masked to the guardians within the sense range but itself; never an
    intruder. (A, N, N+K, 2) / (A, N, N+K)."""
    a, n = g_pos.shape[:2]
    m = n + ist.pos.shape[1]
    bodies_r = np.concatenate([g_pos, ist.pos], axis=1)
    bodies_v = np.concatenate([g_vel, ist.vel], axis=1)
    diff = bodies_r[:, None, :, :] - g_pos[:, :, None, :]
    seen = np.sqrt(np.sum(diff * diff, axis=-1)) <= scenario.sense_range
    seen[:, np.arange(n), np.arange(n)] = False
    seen[:, :, n:] = False  # S_avoid holds guardians only (docs/architecture.md)
    return (np.broadcast_to(bodies_r[:, None], (a, n, m, 2)),
            np.broadcast_to(bodies_v[:, None], (a, n, m, 2)), seen)


def _advance(scenario: Scenario, p: LawParams, st: VehicleState, ist: IntruderState,
             target: np.ndarray, pairs: tuple[np.ndarray, np.ndarray],
             noise: np.ndarray | None) -> VehicleState:
    """Eq. (13) and the vehicle model for every guardian, in place (`simulator.batch._advance`
    with the pursuers' targets among K intruders): one swarming call of `guardian_accel` over
    blocks of CHUNK_GUARDIANS guardians and one pursuit call (lambda = 1) for `pairs`."""
    nb = (_neighbours(scenario, st.pos, st.vel, ist)
          if p.k_avoid > 0 or p.k_align > 0 or (p.law is not None and p.law.neighbours)
          else (None, None, None))
    chase = None
    if pairs[0].size:
        tg = target[pairs]
        sub_nb = tuple(x[pairs] for x in nb) if nb[0] is not None else nb
        chase = guardian_accel(st.pos[pairs], st.vel[pairs], 1.0, ist.pos[pairs[0], tg],
                               ist.vel[pairs[0], tg], *sub_nb, p)
    return integrate(scenario, p, st, nb, pairs, chase, noise)


def _initial(scenario: Scenario, fleet: Intruders, seeds: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, IntruderState, list[np.random.Generator]]:
    """Each seed's guardians (T, N, 2), intruders (T, K, ...) and generator after its draws."""
    gens, g_rows, i_rows = [], [], []
    for s in seeds:
        rng = np.random.default_rng(int(s))
        g_rows.append(draw_guardians(scenario, rng))
        i_rows.append(draw_intruders(scenario, rng))
        gens.append(rng)
    shape = (len(seeds),)
    g = {k: np.stack([r[k] for r in g_rows]) for k in (g_rows[0] if g_rows else {})}
    i = [{k: np.stack([r[c][k] for r in i_rows]) for k in i_rows[0][c]}
         for c in range(len(i_rows[0]))]
    pos, vel = place_guardians(scenario, g, shape)
    ist = fleet.start(place_intruders(scenario, i, pos, shape))
    return pos, vel, ist, gens


def _take(ist: IntruderState, rows: np.ndarray) -> IntruderState:
    return IntruderState(ist.pos[rows], ist.vel[rows], Course(ist.course.r0[rows],
                         ist.course.v[rows]), ist.mode[rows])


def _run(scenario: Scenario, p: LawParams, fleet: Intruders, seeds: np.ndarray,
         align: float | None) -> MultiOutcome:
    """One block of trials."""
    veh, per, tim = scenario.vehicle, scenario.perception, scenario.timing
    dt, ticks, hold_s = tim.dt, scenario.ticks, tim.capture_hold_s
    rho_p, rho_a = per.rho_p, per.rho_a
    nearer = per.assignment == Assignment.NEARER
    rule = _escape_rule(scenario, fleet)
    pos, vel, ist, gens = _initial(scenario, fleet, seeds)
    total, n = pos.shape[:2]
    k = fleet.k
    noisy = veh.accel_noise > 0

    captured = np.zeros((total, k), dtype=bool)
    capturer = np.full((total, k), -1, dtype=np.int64)
    t_capture = np.full((total, k), np.nan)
    v_enc = np.full((total, n, k), np.nan)
    t_end = np.full(total, ticks * dt)
    steps = 0

    st = initial_state(pos, vel, veh, dt)
    idx = np.arange(total)
    known = np.zeros((total, n, k), dtype=bool)
    met = np.zeros((total, n, k), dtype=bool)
    v_min = np.full((total, k), np.inf)
    target = np.full((total, n), -1, dtype=np.int64)
    held = np.zeros((total, n))  # the hold of each guardian's pair with intruder `held_on`
    held_on = np.full((total, n), -1, dtype=np.int64)
    cap = np.zeros((total, k), dtype=bool)
    d = _distances(ist.pos, st.pos)
    kk = np.arange(k)
    for tick in range(ticks):
        if idx.size == 0:
            break
        known = update_identity(d, known, rho_p, rho_a)  # (A2), per intruder body
        flat = np.flatnonzero(known)
        flat = flat[~np.take(met, flat)]
        if flat.size:  # first encounters: ||v_Tj - v_i(t_k)||, eq. (6)'s relative speed
            r, c, j = np.unravel_index(flat, known.shape)
            speed = _speed(ist.vel[r, j] - st.vel[r, c])
            v_enc[idx[r], c, j] = speed
            np.put(met, flat, True)
            np.minimum.at(v_min, (r, j), speed)
        target = _targets(d, known, target, st.pos, rho_p, scenario.sense_range, nearer)
        pairs = np.nonzero(target >= 0)  # the pursuers, sorted by row
        t1 = (tick + 1) * dt
        ist1 = fleet.step(ist, t1, st.pos, st.vel)  # from the guardians at t_k
        noise = (np.stack([gens[i].standard_normal((n, 2)) for i in idx]) if noisy else None)
        st = _advance(scenario, p, st, ist, target, pairs, noise)
        steps += idx.size * n
        ist, d0 = ist1, d
        d = _distances(ist.pos, st.pos)
        # Definition 1 per (guardian, intruder) pair, as CaptureTracker.update: a guardian's
        # hold is on its one target; a pair it no longer holds falls back to 0
        tg = target[pairs]
        holding = (d0[pairs + (tg,)] <= rho_a) & (d[pairs + (tg,)] <= rho_a)
        prev = np.where(held_on[pairs] == tg, held[pairs], 0.0)
        h = np.where(holding, prev + dt, 0.0)
        held.fill(0.0)
        held_on.fill(-1)
        held[pairs], held_on[pairs] = h, np.where(holding, tg, -1)
        got = holding & (h >= hold_s - 1e-9)
        if got.any():
            r, c, j = pairs[0][got], pairs[1][got], tg[got]
            fresh = ~cap[r, j]
            r, c, j = r[fresh], c[fresh], j[fresh]
            if r.size:
                _, first = np.unique(r * k + j, return_index=True)  # lowest guardian id
                r, c, j = r[first], c[first], j[first]
                cap[r, j] = True
                captured[idx[r], j] = True
                capturer[idx[r], j] = c
                t_capture[idx[r], j] = t1
        if (tick + 1) % CHECK_EVERY == 0:
            held_nk = np.where(held_on[..., None] == kk, held[..., None], 0.0)
            done = _finished(cap, held_nk, v_min, (ticks - tick - 1) * dt, hold_s, align)
            if rule is not None:  # nobody pursued during the tick, and nobody can any more
                idle = np.flatnonzero(~done & np.all(target < 0, axis=-1))
                if idle.size:
                    done[idle] = _gone(rule, scenario, st.pos[idle], st.vel[idle],
                                       ist.pos[idle], ist.vel[idle])
            if done.any():
                t_end[idx[done]] = t1
                keep = np.flatnonzero(~done)
                idx = idx[keep]
                st = VehicleState(st.pos[keep], st.vel[keep], st.acc[keep], st.pipe[:, keep])
                ist = _take(ist, keep)
                known, met, v_min, target = known[keep], met[keep], v_min[keep], target[keep]
                held, held_on, cap, d = held[keep], held_on[keep], cap[keep], d[keep]
    return MultiOutcome(np.asarray(seeds, dtype=np.int64).copy(), captured, capturer,
                        t_capture, v_enc, t_end, int(steps))


def simulate_multi(scenario: Scenario, seeds, params: LawParams | None = None, *,
                   align: float | None = None) -> MultiOutcome:
    """One trial per seed (trial k is ``mosquito run --seed seeds[k]``), in blocks of
    BLOCK_GUARDIANS guardians.

    params: the law's gains (default `law_params(scenario)`); align: a relative speed v_stop
    [m/s]: each trial then also runs until every intruder has been met at <= v_stop (or the
    horizon), so `MultiOutcome.aligned(v0)` is exact for every v0 >= v_stop. None: a trial ends
    once its captures are decided, and `v_encounter` holds the first encounters up to then.
    """
    p = params or law_params(scenario)
    fleet = Intruders.of(scenario)
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    size = max(1, BLOCK_GUARDIANS // max(scenario.swarm.n, 1))
    parts = [_run(scenario, p, fleet, seeds[lo:lo + size], align)
             for lo in range(0, seeds.size, size)]
    if not parts:
        n, k = scenario.swarm.n, fleet.k
        return MultiOutcome(seeds, np.zeros((0, k), bool), np.zeros((0, k), np.int64),
                            np.zeros((0, k)), np.zeros((0, n, k)), np.zeros(0), 0)
    return MultiOutcome.concat(parts)


# ---- the plain reference loop ----------------------------------------------------------------


def run_reference_multi(scenario: Scenario, seed: int, *, align: float | None = None
                        ) -> MultiOutcome:
    """One trial through `WorldModel` and every guardian's `agent.controller.decide`, exactly
    as the world and agent processes run it, with the engine's end rule. Slow; for tests."""
    params = law_params(scenario)
    tim = scenario.timing
    dt, ticks = tim.dt, scenario.ticks
    model = WorldModel(scenario, int(seed))
    n, k = model.n, model.k
    rule = _escape_rule(scenario, model.fleet)
    memory = [MemoryState() for _ in range(n)]
    v_enc = np.full((n, k), np.nan)
    t_end, steps = ticks * dt, 0
    for tick in range(ticks):
        pos, vel = model.bodies()
        bodies = Bodies(model.ids, model.kinds, pos, vel)
        commands, pursuit = {}, {}
        for i in range(n):
            dec = decide(i, bodies, memory[i], scenario, params)
            memory[i] = dec.state
            commands[i] = dec.acc
            pursuit[i] = dec.state.target if dec.phase is Phase.PURSUIT else None
            for j in range(k):
                if np.isnan(v_enc[i, j]) and INTRUDER_ID + j in dec.state.known:
                    v_enc[i, j] = _speed(vel[n + j] - vel[i])
        model.step(commands, pursuit)
        steps += n
        if (tick + 1) % CHECK_EVERY == 0:
            v_min = np.min(np.where(np.isnan(v_enc), np.inf, v_enc), axis=0)
            done = _finished(model.tracker.captured.any(axis=0), model.tracker.held, v_min,
                             (ticks - tick - 1) * dt, tim.capture_hold_s, align)
            if rule is not None and not done and all(t is None for t in pursuit.values()):
                g = model.vehicles
                done = _gone(rule, scenario, g.pos[None], g.vel[None], model.istate.pos[None],
                             model.istate.vel[None])[0]
            if done:
                t_end = model.t
                break
    who = [model.capturer(j) for j in range(k)]
    return MultiOutcome(
        np.array([seed], dtype=np.int64),
        np.array([[w is not None for w in who]]),
        np.array([[-1 if w is None else w for w in who]], dtype=np.int64),
        np.array([[np.nan if w is None else model.tracker.t_capture[w, j]
                   for j, w in enumerate(who)]]),
        v_enc[None], np.array([t_end]), steps)

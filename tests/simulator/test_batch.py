"""The batch engine: the paper's capture properties, with stated confidence, and agreement with
the plain one-trial loop over `agent.controller.decide` (what every agent process runs)."""

from __future__ import annotations

import numpy as np
import pytest

from agent import theory
from agent.config import load_scenario, with_overrides
from agent.perception import update_identity
from simulator import batch
from simulator.stats import clopper_pearson

OUTCOME_FIELDS = ("captured", "t_capture", "capturer", "t_encounter", "t_end")


def _same(a: batch.Outcome, b: batch.Outcome, fields=OUTCOME_FIELDS) -> None:
    for f in fields:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=f.startswith("t_")), f


def small_fig5(**over) -> object:
    """Fig. 5's physics with 4 guardians and an early intruder, so the plain loop is quick."""
    base = {"swarm.n": 4, "swarm.r_min": 0.05, "swarm.v_max": 0.6,
            "intruder.arrival_window_s": [1.2, 1.8], "timing.duration_s": 8.0}
    return with_overrides(load_scenario("fig5"), {**base, **over})


@pytest.mark.parametrize("case", ["fig5", "testbed"])
def test_engine_matches_the_plain_one_trial_loop(case):
    """Same seeds, same outcome, bit for bit: capture, its time and guardian, encounter, end."""
    if case == "fig5":
        sc, seeds = small_fig5(), batch.trial_seeds(100, 8)
    else:  # delay, lag, noise and collision avoidance (eq. 14) as well
        sc = with_overrides(load_scenario("testbed"), {
            "swarm.n": 2, "vehicle.lag_s": 0.03, "vehicle.accel_noise": 0.2,
            "intruder.v_t": 1.2, "intruder.arrival_window_s": [2.0, 2.5],
            "gains.k_avoid": 0.3, "gains.rho_avoid": 0.5,
            "timing.duration_s": 6.0})
        seeds = batch.trial_seeds(5, 6)
    fast = batch.run_batch(sc, seeds)
    slow = batch.Outcome.concat([batch.run_reference(sc, int(s)) for s in seeds])
    _same(fast, slow)
    assert fast.encountered.any(), "the sample should contain encounters to compare"
    if case == "fig5":
        assert 0 < fast.k < fast.n, "the sample should contain captures and escapes"


def test_same_seed_same_numbers_and_trials_are_independent_of_their_batch():
    sc = small_fig5()
    seeds = batch.trial_seeds(0, 40)
    a = batch.run_batch(sc, seeds)
    b = batch.run_batch(sc, seeds)
    _same(a, b)
    c = batch.Outcome.concat([batch.run_batch(sc, seeds[:13]), batch.run_batch(sc, seeds[13:])])
    _same(a, c)
    d = batch.run_batch(sc, batch.trial_seeds(1, 40))
    assert not np.array_equal(a.t_encounter, d.t_encounter, equal_nan=True)


def test_ending_decided_trials_early_never_changes_an_outcome(monkeypatch):
    sc = small_fig5(**{"intruder.gamma": 0.5, "swarm.v_max": 1.4})
    seeds = batch.trial_seeds(3, 60)
    early = batch.run_batch(sc, seeds)
    monkeypatch.setattr(batch, "escape_rule", lambda scenario: None)
    monkeypatch.setattr(batch, "CHECK_EVERY", 10**9)
    full = batch.run_batch(sc, seeds)
    _same(early, full, ("captured", "t_capture", "capturer", "t_encounter"))
    assert early.guardian_steps < 0.6 * full.guardian_steps


def test_static_swarm_in_r1_never_captures():
    """Prop. 1: Gamma < 1, guardians at rest when pursuit starts: no capture, ever."""
    sc = with_overrides(load_scenario("static"), {
        "intruder.gamma": 0.9, "intruder.aim": "origin", "swarm.ring_radius": 0.3,
        "intruder.arrival_s": None, "intruder.arrival_window_s": [2.0, 3.0]})
    assert theory.region(sc.alpha, sc.gamma) == "R1"
    out = batch.run_batch(sc, batch.trial_seeds(0, 300))
    hi = clopper_pearson(out.k, out.n)[1]
    assert out.encountered.sum() == out.n  # the line through O crosses the small ring
    assert out.k == 0, f"Prop. 1 says never: {out.k}/{out.n} captured (95 % CP upper {hi:.4f})"


def test_static_swarm_in_r3_captures_on_every_encounter():
    """Cor. 1: Gamma > 2/(1 - alpha): every encounter is a capture. The gain c meets the bound
    sqrt(c (rho_a^2 - rho_p^2)) >= v_T that the proof of Prop. 2 gives for it."""
    sc = with_overrides(load_scenario("static"), {
        "intruder.aim": "origin", "swarm.ring_radius": 0.8, "intruder.arrival_s": None,
        "intruder.arrival_window_s": [2.0, 3.0]})
    p = sc.perception
    assert theory.region(sc.alpha, sc.gamma) == "R3"
    assert theory.capture_speed_bound(sc.gains.c, p.rho_a, p.rho_p) > sc.v_t
    out = batch.run_batch(sc, batch.trial_seeds(0, 300))
    enc = int(out.encountered.sum())
    lo = clopper_pearson(out.k, enc)[0]
    assert enc >= 100, enc
    assert out.k == enc, (f"Cor. 1 says always: {out.k}/{enc} encounters captured "
                          f"(95 % CP lower bound {lo:.3f})")


def test_capture_probability_rises_with_gamma_at_a_fixed_orbit():
    """Same orbit, same seeds, slower intruder (larger Gamma): P rises, with disjoint 95 %
    Clopper-Pearson intervals (each side errs with probability <= 2.5 %)."""
    base = with_overrides(load_scenario("fig5"), {
        "swarm.r_min": 0.0, "swarm.v_max": 1.0, "intruder.arrival_window_s": [2.2, 2.7],
        "timing.duration_s": 9.0})
    seeds = batch.trial_seeds(0, 150)
    ps = []
    for gamma in (0.3, 0.6, 0.9):
        out = batch.run_batch(with_overrides(base, {"intruder.gamma": gamma}), seeds)
        ps.append((gamma, out.k, out.n, *clopper_pearson(out.k, out.n)))
    for (g1, k1, n1, _, hi1), (g2, k2, n2, lo2, _) in zip(ps, ps[1:], strict=False):
        assert hi1 < lo2, f"Gamma {g1}: {k1}/{n1}, Gamma {g2}: {k2}/{n2}: {ps}"


def _plain_engine(sc, trials, one_pursuit=False) -> batch.Outcome:
    """The engine written straightforwardly: one call of eq. (13) with lambda = known, the
    vehicle model out of place, Definition 1 on every guardian, every trial to its decision."""
    from agent.control import guardian_accel, law_params
    from simulator.dynamics import VehicleState, initial_state, step
    from simulator.outcome import CaptureTracker

    p, veh, per, dt, ticks = (law_params(sc), sc.vehicle, sc.perception, sc.timing.dt, sc.ticks)
    t, n = trials.pos.shape[:2]
    gens = batch._noise_generators(sc, trials.seeds) if veh.accel_noise > 0 else None
    state = initial_state(trials.pos, trials.vel, veh, dt)
    known, spent = np.zeros((t, n), bool), np.zeros((t, n), bool)
    tracker = CaptureTracker.zeros((t, n), sc.timing.capture_hold_s)
    cap, t_cap = np.zeros(t, bool), np.full(t, np.nan)
    who, t_enc = np.full(t, -1), np.full(t, np.nan)
    t_end, live = np.full(t, ticks * dt), np.ones(t, bool)
    d = batch._distance(trials.r0, state.pos)
    rule = batch.escape_rule(sc)
    for k in range(ticks):
        r_t = trials.r0 + trials.v_t * (k * dt)
        known = update_identity(d, known, per.rho_p, per.rho_a)
        t_enc[np.isnan(t_enc) & known.any(-1) & live] = k * dt
        nb = (batch._neighbours(sc, state.pos, state.vel, r_t, trials.v_t, known)
              if p.k_avoid > 0 else (None, None, None))
        acc = guardian_accel(state.pos, state.vel, known.astype(float), r_t[:, None],
                             trials.v_t[:, None], *nb, p)
        noise = np.stack([g.standard_normal((n, 2)) for g in gens]) if gens else None
        state = step(state, acc, veh, dt, noise)
        r_t1 = trials.r0 + trials.v_t * ((k + 1) * dt)
        d = batch._distance(r_t1, state.pos)
        holding = known & (d <= per.rho_a)
        if one_pursuit:
            spent |= known & ~holding & ~tracker.captured
            holding &= ~spent
        new = tracker.update(holding, (k + 1) * dt, dt)
        first = new.any(-1) & ~cap & live
        cap |= first
        t_cap[first], who[first] = (k + 1) * dt, np.argmax(new[first], -1)
        if (k + 1) % batch.CHECK_EVERY == 0:
            done = batch._decided(rule, sc, VehicleState(state.pos, state.vel, None, None),
                                  r_t1, trials.v_t, known, tracker, (ticks - k - 1) * dt)
            done = live & (done | (np.all(spent, -1) if one_pursuit else False))
            t_end[done], live = (k + 1) * dt, live & ~done
            if not live.any():
                break
    return batch.Outcome(trials.seeds, cap, t_cap, who, t_enc, t_end, 0)


@pytest.mark.parametrize("case", ["fig5", "fig5 one_pursuit", "testbed noise one_pursuit"])
def test_fast_paths_match_the_plain_formulation(case, monkeypatch):
    """Sparse pursuit and hold, blocks of the integration, in-place step, early ends: the same
    outcomes as the straightforward dense loop."""
    monkeypatch.setattr(batch, "CHUNK_GUARDIANS", 20)  # several blocks per tick
    if case.startswith("fig5"):
        sc = small_fig5(**{"intruder.gamma": 0.5, "swarm.v_max": 1.4})
        seeds = batch.trial_seeds(11, 24)
    else:
        sc = with_overrides(load_scenario("testbed"), {
            "swarm.n": 3, "vehicle.lag_s": 0.03, "vehicle.accel_noise": 0.2,
            "intruder.v_t": 1.2, "intruder.arrival_window_s": [2.0, 2.5],
            "timing.duration_s": 5.0})
        seeds = batch.trial_seeds(5, 8)
    trials = batch.initial_trials(sc, seeds)
    one = "one_pursuit" in case
    fast = batch.simulate(sc, trials, one_pursuit=one)
    _same(fast, _plain_engine(sc, trials, one_pursuit=one))
    assert fast.encountered.any()

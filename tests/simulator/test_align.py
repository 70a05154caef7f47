"""The encounter criterion of Section III-C (eq. 6) in the batch engine, against a direct
computation on hand-made encounters.

The guardians of a static formation without latency do not swarm: until it knows the intruder
a guardian coasts at its initial velocity. So each guardian's first encounter can be computed
by hand: the first tick t_k = k dt at which ||r_T(t_k) - r_i(0) - v_i t_k|| <= rho_p, and the
relative speed there is ||v_T - v_i||. The engine must record exactly that, whatever the other
guardians (pursuing, capturing) do, and score eq. (6) from it.
"""

from __future__ import annotations

import numpy as np
import pytest

from agent import theory
from agent.config import load_scenario, with_overrides
from simulator import batch, reproduce
from simulator.sweep import run_cells

RHO_P = 0.5


def coasting(n: int, **over) -> object:
    """The static preset with n guardians that coast, no F_avoid, a short hold."""
    return with_overrides(load_scenario("static"), {
        "swarm.n": n, "gains.k_avoid": 0.0, "timing.capture_hold_s": 0.4,
        "timing.duration_s": 12.0, **over})


def trials_of(pos, vel, r0, v_t) -> batch.Trials:
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    return batch.Trials(np.arange(len(pos), dtype=np.int64), pos, vel,
                        np.asarray(r0, float), np.asarray(v_t, float))


def direct_first_encounters(sc, tr: batch.Trials) -> np.ndarray:
    """(T, N) ||v_T - v_i|| at each coasting guardian's first tick within rho_p, NaN if none."""
    dt, ticks = sc.timing.dt, sc.ticks
    t = np.arange(ticks) * dt
    r_t = tr.r0[:, None, None, :] + tr.v_t[:, None, None, :] * t[None, None, :, None]
    r_i = tr.pos[:, :, None, :] + tr.vel[:, :, None, :] * t[None, None, :, None]
    inside = np.linalg.norm(r_t - r_i, axis=-1) <= sc.perception.rho_p  # (T, N, ticks)
    met = inside.any(-1)
    speed = np.linalg.norm(tr.v_t[:, None, :] - tr.vel, axis=-1)
    return np.where(met, speed, np.nan)


def test_a_later_aligned_encounter_counts_after_an_unaligned_capture():
    """Guardian 0 meets the intruder head-on (fast, not within v0) and captures it; guardian 1,
    farther along the line and moving with the intruder, is caught up with later at a small
    relative speed (0.5 m/s). Without `align` the trial ends at the capture and guardian 1's
    encounter is never seen; with it, the trial runs on, and eq. (6) is met."""
    sc = coasting(2)
    v0, bound = batch.align_speeds(sc)
    v_t = sc.v_t
    assert v_t + 1.5 > v0 > bound > 0.5  # guardian 0 meets it outside v0, guardian 1 within
    tr = trials_of([[[0.0, 0.0], [1.0, 0.0]]], [[[-1.5, 0.0], [v_t - 0.5, 0.0]]],
                   [[-2.0, 0.0]], [[v_t, 0.0]])
    plain = batch.simulate(sc, tr)
    full = batch.simulate(sc, tr, align=bound)
    assert plain.captured[0] and plain.capturer[0] == 0
    assert np.isnan(plain.v_encounter[0, 1]) and not plain.aligned(v0)[0]
    direct = direct_first_encounters(sc, tr)
    np.testing.assert_allclose(full.v_encounter, direct, rtol=0, atol=1e-12)
    assert full.v_encounter[0, 0] == pytest.approx(v_t + 1.5)
    assert full.v_encounter[0, 1] == pytest.approx(0.5)
    assert full.aligned(v0)[0] and full.aligned(bound)[0]
    for f in ("captured", "t_capture", "capturer", "t_encounter"):  # the capture is unchanged
        np.testing.assert_array_equal(getattr(plain, f), getattr(full, f))
    assert full.t_end[0] > plain.t_end[0]


def test_random_coasting_encounters_match_the_direct_computation():
    """200 trials of 4 coasting guardians with random positions and velocities: every recorded
    first-encounter speed (and every missing one) is the direct computation's, and eq. (6) is
    scored from them for v0 and for the proof's bound."""
    rng = np.random.default_rng(7)
    sc = coasting(4, **{"gains.c": 0.4})  # the bound 0.55 m/s, well below v0 = 0.87
    t, n = 200, 4
    pos = rng.uniform(-2.0, 2.0, (t, n, 2))
    vel = rng.uniform(-1.0, 1.0, (t, n, 2))
    heading = rng.uniform(0, 2 * np.pi, t)
    u = np.stack([np.cos(heading), np.sin(heading)], -1)
    v_t = sc.v_t * u
    r0 = -4.0 * u + rng.uniform(-0.5, 0.5, (t, 2))
    tr = trials_of(pos, vel, r0, v_t)
    out = batch.simulate(sc, tr, align=0.0)  # nothing is within 0: every encounter is recorded
    direct = direct_first_encounters(sc, tr)
    assert np.isfinite(direct).sum() > 50 and np.isnan(direct).sum() > 50  # both kinds
    np.testing.assert_array_equal(np.isnan(out.v_encounter), np.isnan(direct))
    np.testing.assert_allclose(out.v_encounter, direct, rtol=0, atol=1e-12)
    v0, bound = batch.align_speeds(sc)
    for v in (v0, bound, 0.5 * v0):
        expect = np.any(direct <= v, axis=-1)
        np.testing.assert_array_equal(out.aligned(v), expect)
    assert 0 < np.any(direct <= bound, -1).sum() < np.any(direct <= v0, -1).sum() < t


def test_align_speeds_are_eq6_and_the_proofs_bound():
    sc = load_scenario("fig5")
    v0, bound = batch.align_speeds(sc)
    assert v0 == pytest.approx(np.sqrt(1.0 * (1.0 - 0.25) / 1.0))  # eq. (6): 0.866 m/s
    assert bound == pytest.approx(np.sqrt(0.5 * 0.75))  # sqrt(c (rho_a^2 - rho_p^2)): 0.612
    assert v0 == pytest.approx(theory.v0_of(sc.v_t, sc.alpha, 0.9))


def test_run_cells_scores_both_criteria_trial_by_trial():
    """The sweep's counts and per-trial outcomes are the engine's, and `align` changes no
    capture: a radial fast orbit at Gamma 0.5 (some encounters within v0) and a slow one."""
    base = load_scenario("fig5", {"intruder.gamma": 0.5, "swarm.n": 6})
    cells = [reproduce.orbit_cell(base, r, v, 2.0) for r, v in ((0.0, 2.0), (0.2, 0.8))]
    res = run_cells(base, cells, trials=60, seed=3, workers=1, align=True)
    plain = run_cells(base, cells, trials=60, seed=3, workers=1)
    for cell, r, p in zip(cells, res, plain, strict=True):
        sc = with_overrides(base, cell)
        out = batch.simulate(sc, batch.initial_trials(sc, batch.trial_seeds(3, 60)),
                             align=min(batch.align_speeds(sc)))
        v0, bound = batch.align_speeds(sc)
        np.testing.assert_array_equal(r.captured, out.captured)
        np.testing.assert_array_equal(r.aligned, out.aligned(v0))
        assert r.k_align == out.aligned(v0).sum() and r.k_align_bound == out.aligned(bound).sum()
        assert (r.k, r.n, r.encounters) == (p.k, p.n, p.encounters)
        np.testing.assert_array_equal(r.captured, p.captured)
        assert r.k_align_bound <= r.k_align <= r.encounters
    assert res[0].k_align > 0 and res[1].k_align == 0  # |v_T - v_i| >= 2.45 - 0.8 > v0

"""The K-intruder engine: the one-intruder engine's numbers for one straight intruder, the plain
loop over WorldModel and `agent.controller.decide` bit for bit for any strategies and either
assignment rule, and the "nearer" rule's promise (one guardian per intruder among those that
perceive each other)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.config import load_scenario, scenario_from_dict, with_overrides
from agent.messages import INTRUDER_ID
from agent.perception import Kind, perceive, update_identity
from simulator import batch, multi

FIELDS = ("captured", "capturer", "t_capture", "v_encounter", "t_end")


def _same(a: multi.MultiOutcome, b: multi.MultiOutcome, fields=FIELDS) -> None:
    for f in fields:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


def _fig5(**over):
    """Fig. 5's physics with 8 guardians, early intruders and a short horizon."""
    base = {"swarm.n": 8, "intruder.arrival_window_s": [1.5, 3.5], "timing.duration_s": 7.0}
    return load_scenario("fig5", {**base, **over})


def _mixed():
    """Two [[intruder]] tables: a straight one and a pair of slower weaving ones."""
    d = _fig5().to_dict()
    d["intruder"] = [dict(d["intruder"]),
                     {"v_t": 1.2, "strategy": "weave", "count": 2,
                      "arrival_window_s": [2.0, 4.0],
                      "params": {"amplitude_m": 0.1, "period_s": 2.5, "phase_deg": 30.0}}]
    return scenario_from_dict(d)


def test_one_straight_intruder_is_the_one_intruder_engine():
    """K = 1, straight, assignment none: batch.simulate's capture, capturer, time and
    encounter speeds; and with align, the same eq. (6) outcome for every v0 >= align."""
    sc = load_scenario("fig5", {"timing.duration_s": 12.0})
    seeds = batch.trial_seeds(7, 240)
    one = batch.simulate(sc, batch.initial_trials(sc, seeds))
    out = multi.simulate_multi(sc, seeds)
    assert out.captured.shape == (240, 1) and out.v_encounter.shape == (240, 12, 1)
    assert np.array_equal(out.captured[:, 0], one.captured)
    assert np.array_equal(out.capturer[:, 0], one.capturer)
    assert np.array_equal(out.t_capture[:, 0], one.t_capture, equal_nan=True)
    v, w = out.v_encounter[..., 0], one.v_encounter
    both = np.isfinite(v) & np.isfinite(w)
    assert both.sum() > 500
    assert np.array_equal(v[both], w[both])
    assert 0.3 < one.captured.mean() < 0.95, "the sample should hold captures and escapes"
    assert np.array_equal(out.fraction(), out.captured[:, 0].astype(float))

    v_stop = batch.align_speeds(sc)[0]
    one_a = batch.simulate(sc, batch.initial_trials(sc, seeds), align=v_stop)
    out_a = multi.simulate_multi(sc, seeds, align=v_stop)
    for v0 in (v_stop, 1.5 * v_stop):
        assert np.array_equal(out_a.aligned(v0)[:, 0], one_a.aligned(v0))
    assert 0 < one_a.aligned(v_stop).sum() < 240


CASES = {
    "evasive-3-nearer": lambda: _fig5(**{"intruder.count": 3, "intruder.strategy": "evasive",
                                         "perception.assignment": "nearer"}),
    "decoy-none": lambda: _fig5(**{"intruder.strategy": "decoy",
                                   "intruder.params": {"delay_s": 0.8, "angle_deg": 60.0}}),
    "weave-2": lambda: _fig5(**{"intruder.count": 2, "intruder.strategy": "weave"}),
    "two-tables-nearer": lambda: with_overrides(_mixed(), {"perception.assignment": "nearer"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_engine_is_the_world_model_driven_by_decide(case):
    """Same seeds, same bits: per intruder its capture, capturer and time; every guardian's
    first-encounter speed of every intruder; the end of the trial."""
    sc = CASES[case]()
    seeds = np.arange(20) + 300
    fast = multi.simulate_multi(sc, seeds)
    slow = multi.MultiOutcome.concat([multi.run_reference_multi(sc, int(s)) for s in seeds])
    _same(fast, slow)
    assert fast.guardian_steps == slow.guardian_steps
    assert fast.k >= 2 and fast.n == 8
    assert 0 < fast.captured.sum() < fast.captured.size, "captures and escapes to compare"
    assert np.isfinite(fast.v_encounter).sum() > 20


def test_engine_is_the_world_model_with_latency_noise_and_avoidance():
    """The testbed's delay line, eqs. (14)-(16), acceleration noise (the seed's generator
    continued after the intruders' draws) and two intruders."""
    sc = load_scenario("testbed", {
        "swarm.n": 3, "vehicle.accel_noise": 0.2, "intruder.v_t": 1.2, "intruder.count": 2,
        "intruder.arrival_window_s": [2.0, 3.0], "timing.duration_s": 6.0})
    seeds = np.arange(8) + 11
    fast = multi.simulate_multi(sc, seeds)
    slow = multi.MultiOutcome.concat([multi.run_reference_multi(sc, int(s)) for s in seeds])
    _same(fast, slow)
    assert np.isfinite(fast.v_encounter).any()


def test_evasion_and_assignment_change_outcomes():
    """The strategy and the assignment rule reach the engine: evasive intruders and the nearer
    rule each change what happens on some seeds of the same draws."""
    seeds = np.arange(60)
    none = multi.simulate_multi(_fig5(**{"intruder.count": 3}), seeds)
    nearer = multi.simulate_multi(_fig5(**{"intruder.count": 3,
                                           "perception.assignment": "nearer"}), seeds)
    evasive = multi.simulate_multi(_fig5(**{"intruder.count": 3,
                                            "intruder.strategy": "evasive"}), seeds)
    for other in (nearer, evasive):
        differ = np.any(other.captured != none.captured, axis=-1) | np.any(
            other.capturer != none.capturer, axis=-1)
        assert differ.sum() >= 3
    # first encounters come before anyone yields: identical until the pursuits differ
    same_start = np.isfinite(none.v_encounter) & np.isfinite(nearer.v_encounter)
    assert np.mean(none.v_encounter[same_start] == nearer.v_encounter[same_start]) > 0.5


def _random_views(rng, a, n, k, spread):
    g = rng.uniform(-spread, spread, (a, n, 2))
    i = rng.uniform(-spread, spread, (a, k, 2))
    d = multi._distances(i, g)
    known = (d <= 1.0) & (rng.random((a, n, k)) < 0.5)
    target = np.where(rng.random((a, n)) < 0.5, rng.integers(0, k, (a, n)), -1)
    return g, i, d, known, target


@pytest.mark.parametrize("assignment", ["none", "nearer"])
def test_target_choice_is_perceive(assignment):
    """The vectorized choice of `_targets` is `agent.perception.perceive` for every guardian of
    random views with random memories (kept, lost and new targets, ties of distance broken by
    index), K = 3."""
    rng = np.random.default_rng(5)
    a, n, k, rho_p, rho_a, sense = 300, 6, 3, 0.5, 1.0, 1.0
    g, i, d, known, target = _random_views(rng, a, n, k, 1.2)
    i[::7, 1] = i[::7, 0]  # equal distances: the lower intruder index
    d = multi._distances(i, g)

    now = update_identity(d, known, rho_p, rho_a)
    got = multi._targets(d, now, target, g, rho_p, sense, assignment == "nearer")
    ids = np.r_[np.arange(n), INTRUDER_ID + np.arange(k)]
    kinds = np.r_[np.full(n, int(Kind.GUARDIAN)), np.full(k, int(Kind.INTRUDER))]
    changed = 0
    for t in range(a):
        pos = np.vstack([g[t], i[t]])
        for m in range(n):
            mem = frozenset((INTRUDER_ID + np.flatnonzero(known[t, m])).tolist())
            tgt = None if target[t, m] < 0 else INTRUDER_ID + int(target[t, m])
            seen = perceive(m, g[t, m], ids, kinds, pos, np.zeros_like(pos), mem, tgt, rho_p,
                            rho_a, sense, assignment)
            want = -1 if seen.target is None else seen.target - INTRUDER_ID
            assert got[t, m] == want, (t, m)
            changed += want != target[t, m]
    assert changed > 100


def test_nearer_starts_one_pursuit_per_intruder_among_guardians_that_see_each_other():
    """With "nearer", two guardians that perceive each other never take up the same intruder
    at the same tick (the nearer one, or the lower id on a tie, takes it); with "none" they
    do, in crowded views (so the property is not vacuous)."""
    rng = np.random.default_rng(9)
    a, n, k, rho_p, sense = 2000, 8, 1, 0.5, 1.0
    g, i, d, known, _ = _random_views(rng, a, n, k, 0.6)
    known = known | (d <= rho_p)
    idle = np.full((a, n), -1)
    clash = {}
    for rule in (False, True):
        new = multi._targets(d, known, idle, g, rho_p, sense, rule)
        gg = np.sqrt(np.sum((g[:, :, None] - g[:, None]) ** 2, axis=-1)) <= sense
        both = (new[:, :, None] == 0) & (new[:, None, :] == 0) & gg
        both &= ~np.eye(n, dtype=bool)
        clash[rule] = int(both.sum())
    assert clash[True] == 0
    assert clash[False] > 100


def test_trials_do_not_depend_on_their_block_and_early_ends_change_nothing(monkeypatch):
    """Blocks of 13 trials give the same bits; ending trials early (all captured, beyond
    capture, or out of everybody's reach) changes no capture, and with `align` no eq. (6)
    outcome at v0 >= align, only the work."""
    sc = _fig5(**{"intruder.count": 2, "timing.duration_s": 10.0})
    seeds = np.arange(40) + 50
    v_stop = batch.align_speeds(sc)[0]
    early = multi.simulate_multi(sc, seeds)
    early_a = multi.simulate_multi(sc, seeds, align=v_stop)
    monkeypatch.setattr(multi, "BLOCK_GUARDIANS", 13 * sc.swarm.n)
    _same(early, multi.simulate_multi(sc, seeds))
    monkeypatch.setattr(multi, "CHECK_EVERY", 10**9)
    full = multi.simulate_multi(sc, seeds)
    _same(early, full, ("captured", "capturer", "t_capture"))
    _same(early_a, full, ("captured", "capturer", "t_capture"))
    for v0 in (v_stop, 2 * v_stop):
        assert np.array_equal(early_a.aligned(v0), full.aligned(v0))
    seen = np.isfinite(early.v_encounter)
    assert np.array_equal(early.v_encounter[seen], full.v_encounter[seen])
    assert early.guardian_steps < 0.8 * full.guardian_steps
    assert np.all(full.t_end == sc.ticks * sc.timing.dt)
    assert early.all_captured().any() and not early.all_captured().all()
    assert np.array_equal(early.any_captured(), early.captured.any(axis=1))

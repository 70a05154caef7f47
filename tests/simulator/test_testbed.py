"""simulator/testbed.py and `agent.theory.gamma_prop1_latency`: Prop. 1's easiest case behind a
delay and a first-order lag (Section IV-C's latency), the tick, and the definitions of a trial."""

from __future__ import annotations

import numpy as np
import pytest

from agent import theory
from agent.config import VehicleConfig, load_scenario, with_overrides
from simulator import batch, testbed
from simulator.dynamics import initial_state, step

U, RA, RP = 6.0, 0.6, 0.4  # the testbed of Section IV-C


# ---- the closed form ---------------------------------------------------------------------------


def test_delay_only_is_the_closed_form_and_no_latency_is_prop1():
    delays = np.array([0.0, 0.05, 0.17, 0.3])
    assert np.array_equal(theory.gamma_prop1_latency(U, RA, RP, delays, 0.0),
                          theory.gamma_prop1_delay(U, RA, RP, delays))
    assert theory.gamma_prop1_latency(U, RA, RP, 0.17) == pytest.approx(1.7873, abs=1e-4)
    assert theory.gamma_prop1_latency(U, RA, RP, 0.0, 0.0) == pytest.approx(1.0, abs=1e-12)


def test_a_vanishing_lag_tends_to_the_delay_closed_form():
    for delay in (0.0, 0.17):
        ref = theory.gamma_prop1_delay(U, RA, RP, delay)
        gaps = [abs(theory.gamma_prop1_latency(U, RA, RP, delay, lag) - ref)
                for lag in (1e-2, 1e-3, 1e-4, 1e-6)]
        assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 1e-5, gaps
    assert theory.gamma_prop1_latency(U, RA, RP, 0.0, 1e-6) == pytest.approx(1.0, abs=1e-5)


def test_the_lag_is_milder_than_the_same_delay_and_latency_only_hurts():
    lag = theory.gamma_prop1_latency(U, RA, RP, 0.0, 0.17)
    assert lag == pytest.approx(1.616, abs=1e-3)  # an independent computation gave about 1.62
    assert 1.0 < lag < theory.gamma_prop1_delay(U, RA, RP, 0.17)
    lags = np.linspace(0.0, 0.4, 9)
    g = theory.gamma_prop1_latency(U, RA, RP, 0.08, lags)  # broadcasts, grows with the lag
    assert g.shape == (9,) and np.all(np.diff(g) > 0)
    assert theory.gamma_prop1_latency(U, RA, RP, 0.17, 0.17) == pytest.approx(2.733, abs=1e-3)


@pytest.mark.parametrize(("delay", "lag"), [(0.0, 0.17), (0.08, 0.09), (0.17, 0.17)])
def test_at_the_boundary_the_bang_bang_lead_peaks_at_rho_a(delay, lag):
    """The vehicle model itself (`dynamics.step`, 0.1 ms ticks), full u_max from the encounter
    at rho_p, at the v_T of the boundary: the intruder's largest lead is rho_a. The model's lag
    acts a tick early (its end-of-tick value is held over the tick), which shortens the lead
    by 0.14 mm here, O(dt); without the lag the lead is rho_a to 1e-8 m."""
    gamma = theory.gamma_prop1_latency(U, RA, RP, delay, lag)
    v_t = theory.v_t_of(gamma, U, RA, RP)
    veh, dt = VehicleConfig(u_max=U, delay_s=delay, lag_s=lag), 1e-4
    st = initial_state(np.zeros((1, 2)), np.zeros((1, 2)), veh, dt)
    best = -RP
    for k in range(1, int(2.0 / dt)):
        st = step(st, np.array([[U, 0.0]]), veh, dt)
        best = max(best, -RP + v_t * k * dt - st.pos[0, 0])  # the intruder's lead
        if st.vel[0, 0] > v_t:  # past the speed match: the lead only shrinks
            break
    assert best == pytest.approx(RA, abs=5e-4)


# ---- the sweep ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small():
    """The testbed sweep at 0.17 s on a narrower Gamma grid (every threshold lies in it), few
    swarming trials, one curve point."""
    gammas = tuple(round(1.5 + 0.01 * i, 2) for i in range(141))
    return testbed.testbed(latencies=(0.17,), gammas=gammas, h_values=(), trials=300,
                           curve_trials=20, definition_h=(None, 0.05), workers=1,
                           progress=False)


def bracket(delay: float, lag: float, dt: float) -> tuple[float, float]:
    """Where the grid threshold of Prop. 1's easiest case must lie at the tick dt: the encounter
    comes at the first tick within rho_p, up to v_T dt late, which acts as up to one tick more
    delay; the lag's end-of-tick value is held over the tick, which acts as up to one tick less;
    and the 0.01 grid rounds up. Behind a delay eq. (5) (b = 5) stays saturated until the speeds
    match (its commands are that old: b = 30 gives the same thresholds); behind a lag alone it
    eases off near the match, which costs about 0.004 (1 ms ticks, b = 5 against b = 30), well
    inside the bracket."""
    early = dt if lag > 0 else 0.0
    return (theory.gamma_prop1_latency(U, RA, RP, delay - early, lag) - 1e-9,
            theory.gamma_prop1_latency(U, RA, RP, delay + dt, lag) + 0.01)


def test_latency_models_lag_below_delay_and_near_the_closed_form(small):
    m = {x["name"]: x for x in small["latency_models"]["models"]}
    assert (m["split"]["delay_s"], m["split"]["lag_s"]) == (0.08, 0.09)  # 170 ms in all
    assert m["delay"]["static_threshold_gamma"] == small["static_threshold_gamma"]
    assert m["lag"]["static_threshold_gamma"] < m["delay"]["static_threshold_gamma"]
    assert m["lag"]["static_threshold_gamma"] < m["split"]["static_threshold_gamma"] \
        < m["delay"]["static_threshold_gamma"] < m["stacked"]["static_threshold_gamma"]
    for x in m.values():
        d, g = x["delay_s"], x["lag_s"]
        assert x["closed_form_gamma"] == theory.gamma_prop1_latency(U, RA, RP, d, g)
        lo, hi = bracket(d, g, 0.01)
        assert lo <= x["static_threshold_gamma"] <= hi, (x, lo, hi)
        lo_f, hi_f = bracket(d, g, small["latency_models"]["fine_dt"])
        assert lo_f <= x["static_threshold_fine_dt_gamma"] <= hi_f, (x, lo_f, hi_f)
        assert hi_f - lo_f < 0.5 * (hi - lo)  # the finer tick pins it down


def test_dt_table_converges_to_the_closed_form(small):
    """Each threshold lies in `bracket` around the closed form at the delay of whole ticks, and
    the bracket closes as dt -> 0; measured, the error also shrinks monotonically."""
    rows = small["dt_table"]
    assert [r["delay_ticks"] for r in rows] == [5, 8, 10, 17, 34, 68]
    assert rows[1]["effective_delay_s"] == pytest.approx(0.16)  # 20 ms: 8.5 ticks round to 8
    for r in rows:
        lo, hi = bracket(r["effective_delay_s"], 0.0, r["dt"])
        assert lo == pytest.approx(r["closed_form_gamma"] - 1e-9)
        assert hi == pytest.approx(r["closed_form_tick_late_gamma"] + 0.01)
        assert lo <= r["static_threshold_gamma"] <= hi, r
    same = [r for r in rows if r["delay_ticks"] * r["dt"] == pytest.approx(0.17)]
    err = [r["static_threshold_gamma"] - r["closed_form_gamma"] for r in same]
    assert err == sorted(err, reverse=True), err  # monotone toward the closed form
    assert err[-1] < 0.025 < err[0], err
    at10 = next(r for r in rows if r["dt"] == 0.01)
    assert at10["static_threshold_gamma"] == small["static_threshold_gamma"]
    delay = small["latency_models"]["models"][0]  # the same cells at the fine tick
    assert small["latency_models"]["fine_dt"] == rows[-1]["dt"] == 0.0025
    assert delay["static_threshold_fine_dt_gamma"] == rows[-1]["static_threshold_gamma"]


def test_swarm_definitions_nest_and_match_the_main_run(small):
    d = small["swarm_definitions"]
    radial, circling = d["laws"]
    s = small["swarm"]  # the same law, the same 300 seeds
    assert (radial["all"]["k"], radial["all"]["n"]) == (s["k"], s["n"])
    assert radial["encounter"]["n"] == s["encounters"]
    for law in d["laws"]:
        k = law["all"]["k"]
        assert law["encounter"]["k"] == law["aware"]["k"] == k  # captures are encounters
        assert law["aligned"]["k"] <= law["aligned"]["n"] <= law["encounter"]["n"]
        assert law["encounter"]["n"] <= law["aware"]["n"] <= law["all"]["n"]
        assert law["v0"] == pytest.approx(2 ** 0.5)  # eq. (6): sqrt(6 (0.36 - 0.16) / 0.6)
    assert radial["aware"]["n"] > radial["encounter"]["n"]  # a radial guardian misses some
    assert circling["encounter"]["n"] == 300  # h_des = 0.05 circles within rho_p of O


def test_closest_approach_is_the_engines_encounter():
    """Within rho_p at a tick on the free swarming path iff the engine's guardian met the
    intruder: the paths agree up to the first encounter."""
    base = with_overrides(load_scenario("testbed"), {"timing.dt": 0.01, "gains.b": 5.0})
    for h in (None, 0.2):
        sc = with_overrides(base, testbed.swarm_case(0.17, 1.43, h, [8.0, 12.0]))
        tr = batch.initial_trials(sc, batch.trial_seeds(0, 300))
        near = testbed.closest_approach(sc, tr)
        out = batch.simulate(sc, tr)
        assert np.array_equal(near <= sc.perception.rho_p, out.encountered)
        assert 0 < out.encountered.sum() < 300


def test_paper_check_against_six_of_twenty_one():
    assert testbed.paper_check(6, 21)["consistent"]
    low = testbed.paper_check(100, 1000)  # 0.10 [0.082, 0.120]: outside, but overlapping
    assert not low["consistent"] and low["ci_overlap"]
    far = testbed.paper_check(10, 1000)
    assert not far["consistent"] and not far["ci_overlap"]
    assert testbed.paper_check(0, 0)["p"] is None

"""Section IV-C of the paper, the quadrotor testbed, as sweeps: the static guardian's threshold in
Gamma against latency and one swarming guardian's P_capture (`mosquito sweep testbed`).

The conventions (JSON-safe dicts with their full configuration, the seed rule) are those of
`simulator.reproduce`; the modelling choices are in docs/modelling.md, the results in
docs/reproduction.md.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agent import theory
from agent.config import Scenario, load_scenario, with_overrides
from simulator.reproduce import _meta
from simulator.stats import clopper_pearson
from simulator.sweep import CellResult, run_cells

PAPER_TESTBED = {"latency_s": 0.17, "static_threshold_gamma": 1.78, "swarm_gamma": 1.43,
                 "swarm_v_t": 2.9, "swarm_k": 6, "swarm_n": 21,
                 "swarm_p_capture": round(6 / 21, 4),
                 "swarm_ci95": list(clopper_pearson(6, 21))}
TESTBED_LATENCIES = tuple(round(0.02 * i, 2) for i in range(16))
TESTBED_GAMMAS = tuple(round(0.5 + 0.01 * i, 2) for i in range(351))
TESTBED_H_DES = (None, 0.05, 0.1, 0.2, 0.4, 0.8)
#: the swarming runs end this long after the latest arrival at O [s]: the intruder (2.9 m/s)
#: is then 8.7 m past O, far beyond the guardian's orbit, and any capture has been held
SWARM_AFTER_S = 3.0
#: pursuit damping for the testbed sweeps: b >= 3 saturates eq. (5) at the encounter
#: (b v_T > u_max + c rho_p), so the pursuer starts at full acceleration (docs/modelling.md)
TESTBED_B = 5.0


def static_case(latency: float, gamma: float) -> dict[str, Any]:
    """Prop. 1's easiest case: one guardian at rest, the intruder's line through it."""
    return {"vehicle.delay_s": latency, "swarm.n": 1, "swarm.formation": "static",
            "swarm.ring_radius": 0.5, "intruder.aim": "guardian", "intruder.aim_guardian": 0,
            "intruder.heading_deg": 180.0, "intruder.arrival_s": 1.0,
            "intruder.gamma": gamma, "intruder.v_t": None, "gains.k_avoid": 0.0}


def swarm_case(latency: float, gamma: float, h_des: float | None,
               window: Sequence[float]) -> dict[str, Any]:
    """One guardian swarming with the Section IV-B law (F_center, F_damp, and F_angular with
    h_des; None: no F_angular, a radial oscillation), started at rest in the unit disk; the
    virtual intruder through O, heading uniform; no F_avoid (nothing to collide with)."""
    return {"vehicle.delay_s": latency, "swarm.n": 1, "swarm.formation": "random",
            "gains.h_des": h_des, "gains.k_avoid": 0.0, "intruder.aim": "origin",
            "intruder.heading_deg": None, "intruder.arrival_s": None,
            "intruder.arrival_window_s": list(window), "intruder.gamma": gamma,
            "intruder.v_t": None, "timing.duration_s": float(window[1]) + SWARM_AFTER_S}


def threshold(gammas: Sequence[float], captured: Sequence[bool]) -> float | None:
    """The smallest grid Gamma from which every larger grid Gamma captured (None: none)."""
    best = None
    for g, c in sorted(zip(gammas, captured, strict=True), reverse=True):
        if not c:
            break
        best = g
    return best


def _swarm_stats(r: CellResult) -> dict[str, Any]:
    return {"p": r.p, "ci95": list(r.ci()), "k": r.k, "n": r.n, "encounters": r.encounters,
            "p_given_encounter": r.k / r.encounters if r.encounters else None,
            "ci95_given_encounter": list(clopper_pearson(r.k, r.encounters))}


def testbed(*, latency: float = 0.17, latencies: Sequence[float] = TESTBED_LATENCIES,
            gammas: Sequence[float] = TESTBED_GAMMAS, swarm_gamma: float = 1.43,
            h_des: float | None = None, h_values: Sequence[float | None] = TESTBED_H_DES,
            b: float = TESTBED_B, trials: int = 2000, curve_trials: int = 400, seed: int = 0,
            base: Scenario | None = None, workers: int | None = None,
            dask: str | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Static-guardian threshold in Gamma over latency, and one swarming guardian's P_capture.

    Geometry of Section IV-C from the testbed preset: rho_a = 0.6 m, rho_p = 0.4 m,
    u_max = 6 m/s^2; dt = 0.01 s (latencies in whole ticks); pursuit damping b. The static
    guardian's run is deterministic (one trial per Gamma) and counts the pursuit that starts at
    the encounter only (Prop. 1's question); the swarming guardian's P has a 95 %
    Clopper-Pearson interval, unconditional and given an encounter.
    """
    started = time.perf_counter()
    base = with_overrides(base or load_scenario("testbed"), {"timing.dt": 0.01, "gains.b": b})
    lats = sorted({round(float(x), 4) for x in (*latencies, latency)})
    at = lats.index(round(latency, 4))
    window = list(base.intruder.arrival_window_s)
    kw = {"workers": workers, "dask": dask, "progress": progress}
    static = run_cells(base, [static_case(lat, g) for lat in lats for g in gammas], trials=1,
                       seed=seed, one_pursuit=True, desc="testbed static", **kw)
    swarm_cells = ([swarm_case(lat, swarm_gamma, h_des, window) for lat in lats]
                   + [swarm_case(latency, swarm_gamma, h, window) for h in h_values]
                   + [swarm_case(latency, swarm_gamma, h_des, window)])
    counts = [curve_trials] * (len(lats) + len(h_values)) + [trials]
    swarm = run_cells(base, swarm_cells, trials=counts, seed=seed, desc="testbed swarm", **kw)
    curve, h_res, main = swarm[:len(lats)], swarm[len(lats):-1], swarm[-1]
    ng = len(gammas)
    near = int(np.argmin([abs(g - swarm_gamma) for g in gammas]))
    thresholds, static_at = [], []
    for li in range(len(lats)):
        caps = [static[li * ng + gi].k > 0 for gi in range(ng)]
        thresholds.append(threshold(gammas, caps))
        static_at.append(float(caps[near]))
    p = base.perception
    ideal = np.atleast_1d(theory.gamma_prop1_delay(base.vehicle.u_max, p.rho_a, p.rho_p, lats))
    v_t = with_overrides(base, {"intruder.gamma": swarm_gamma, "intruder.v_t": None}).v_t
    main_stats = _swarm_stats(main)
    return {
        "figure": "testbed",
        "latency_s": latency,
        "static_threshold_gamma": thresholds[at],
        "static_threshold_ideal_gamma": float(ideal[at]),
        "swarm_gamma": swarm_gamma, "swarm_v_t": v_t,
        "swarm_p_capture": main.p, "swarm_ci95": main_stats["ci95"],
        "swarm": main_stats,
        "static_p_capture_at_swarm_gamma": static_at[at],
        "curve": {"latency_s": lats, "static_threshold_gamma": thresholds,
                  "static_threshold_ideal_gamma": [float(x) for x in ideal],
                  "static_p_capture_at_swarm_gamma": static_at,
                  "swarm": [_swarm_stats(r) for r in curve],
                  "swarm_p_capture": [r.p for r in curve], "trials": curve_trials},
        "h_des_sensitivity": {"h_des": list(h_values), "swarm": [_swarm_stats(r) for r in h_res],
                              "trials": curve_trials},
        "gammas": [gammas[0], gammas[-1], len(gammas)],
        "paper": PAPER_TESTBED,
        "theory_static_threshold_gamma": 1.0,
        "static_geometry": static_case(latency, swarm_gamma),
        "swarm_geometry": swarm_case(latency, swarm_gamma, h_des, window),
        "swarm_law": {"h_des": h_des, "k_center": base.gains.k_center,
                      "u_center": base.gains.u_center,
                      "u_center_per_h": base.gains.u_center_per_h,
                      "k_damp": base.gains.k_damp, "r_max": base.gains.r_max,
                      "k_avoid": 0.0, "c": base.gains.c, "b": base.gains.b},
        **_meta(base, seed, trials, started, len(lats) * (ng + curve_trials)
                + len(h_values) * curve_trials + trials),
    }

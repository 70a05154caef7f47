"""Section IV-C of the paper, the quadrotor testbed, as sweeps: the static guardian's threshold in
Gamma against latency, with the latency as a delay, a lag or both, and over the tick; one
swarming guardian's P_capture under four definitions of a trial (`mosquito sweep testbed`).

The conventions (JSON-safe dicts with their full configuration, the seed rule) are those of
`simulator.reproduce`; the modelling choices are in docs/modelling.md, the results in
docs/reproduction.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agent import theory
from agent.config import Scenario, load_scenario, with_overrides
from agent.control import guardian_accel, law_params
from agent.errors import ConfigError
from simulator.batch import Trials, align_speeds, initial_trials, trial_seeds
from simulator.dynamics import delay_ticks, initial_state, step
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
#: the tick of the sweeps [s]: latencies in whole ticks (0.17 s = 17 ticks)
TESTBED_DT = 0.01
#: the ticks of the dt table [s]: 0.17 s is a whole number of each (5, 10, 17, 34, 68 ticks) but
#: 0.02 s, the presets' tick, where it rounds to 8 ticks, 0.16 s (`dynamics.delay_ticks`)
TESTBED_DTS = (0.034, 0.02, 0.017, 0.01, 0.005, 0.0025)
#: the finer tick at which the latency models are simulated as well [s] (the dt table's finest:
#: at 1 ms the delay line, copied every tick, makes the sweep several seconds slower for
#: thresholds within 0.01 of these)
FINE_DT = 0.0025
#: the swarming laws of `swarm_definitions`: radial (no F_angular) and F_angular with h_des
#: [m^2/s] whose latency-widened circle stays within rho_p (docs/modelling.md)
DEFINITION_H_DES = (None, 0.02, 0.05, 0.1)
#: what counts as one of the paper's 21 trials (docs/reproduction.md)
TRIAL_DEFINITIONS = {
    "all": "every intruder launched",
    "encounter": "the intruder came within rho_p of the guardian at a tick (a pursuit started)",
    "aware": "the intruder came within rho_a of the guardian at a tick (the guardian saw it)",
    "aligned": "a first encounter with ||v_T - v_P|| <= v0 of eq. (6) at its tick",
}


def static_case(latency: float, gamma: float, lag: float | None = None) -> dict[str, Any]:
    """Prop. 1's easiest case: one guardian at rest, the intruder's line through it; `latency`
    a pure delay [s], `lag` a first-order lag [s] after it (None: the base scenario's)."""
    case = {"vehicle.delay_s": latency, "swarm.n": 1, "swarm.formation": "static",
            "swarm.ring_radius": 0.5, "intruder.aim": "guardian", "intruder.aim_guardian": 0,
            "intruder.heading_deg": 180.0, "intruder.arrival_s": 1.0,
            "intruder.gamma": gamma, "intruder.v_t": None, "gains.k_avoid": 0.0}
    return case if lag is None else {**case, "vehicle.lag_s": lag}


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


def latency_models(latency: float, dt: float = TESTBED_DT) -> list[dict[str, Any]]:
    """Four readings of Section IV-A's latency [s] as (delay, first-order lag) pairs [s].

    "delay": all dead time; "lag": all a lag of that time constant; "split": a delay of whole
    ticks of `dt`, half the latency rounded down, then a lag of the rest (a lag of time constant
    T delays a slow signal by T, so the total stays `latency`; the lag needs no whole ticks);
    "stacked": the delay and a vehicle lag of the same size after it.
    """
    half = dt * math.floor(latency / (2.0 * dt) + 1e-9)
    split = (round(half, 9), round(latency - half, 9))
    return [{"name": name, "delay_s": d, "lag_s": g} for name, (d, g) in
            (("delay", (latency, 0.0)), ("lag", (0.0, latency)), ("split", split),
             ("stacked", (latency, latency)))]


def closest_approach(scenario: Scenario, trials: Trials) -> np.ndarray:
    """(T,) each trial's smallest distance between the intruder and a swarming guardian [m],
    over the ticks t_k = k dt of the horizon, every guardian swarming all the while.

    A guardian that has not met the intruder swarms, and with F_avoid and F_align off (or one
    guardian) its motion depends on nothing else; so its path is this one up to its first
    encounter, and for any rho >= rho_p the intruder came within rho of a guardian in the
    engine's run (at a tick) iff `closest_approach <= rho`. The law of eq. (13) and the vehicle
    model are those of the engine (`guardian_accel` swarming, `dynamics.step`), the distance the
    same bits. Needs no acceleration noise (ConfigError otherwise).
    """
    veh, dt = scenario.vehicle, scenario.timing.dt
    p = law_params(scenario)
    coupled = p.k_avoid > 0 or p.k_align > 0 or (p.law is not None and p.law.neighbours)
    if veh.accel_noise > 0 or (coupled and scenario.swarm.n > 1):
        raise ConfigError("closest_approach needs vehicle.accel_noise = 0 and, with several "
                          "guardians, guardians that do not react to each other (gains.k_avoid "
                          "= 0, gains.k_align = 0, a swarming law without neighbours)")
    state = initial_state(trials.pos, trials.vel, veh, dt)
    best = np.full(len(trials.seeds), np.inf)
    for k in range(scenario.ticks):
        r_t = trials.r0 + trials.v_t * (k * dt)
        dx = state.pos[..., 0] - r_t[..., None, 0]
        dy = state.pos[..., 1] - r_t[..., None, 1]
        best = np.minimum(best, np.min(np.sqrt(dx * dx + dy * dy), axis=-1))
        acc = guardian_accel(state.pos, state.vel, 0.0, None, None, None, None, None, p)
        state = step(state, acc, veh, dt)
    return best


def paper_check(k: int, n: int) -> dict[str, Any]:
    """k of n against the paper's 6 of 21: the estimate, its 95 % Clopper-Pearson interval, and
    whether it lies in the paper's interval [0.113, 0.522] (then the exact two-sided 5 % test of
    6/21 at p = k/n does not reject: "consistent") or the two intervals overlap."""
    lo, hi = PAPER_TESTBED["swarm_ci95"]
    ci = clopper_pearson(k, n)
    p = k / n if n else None
    return {"k": k, "n": n, "p": p, "ci95": list(ci),
            "consistent": p is not None and lo <= p <= hi,
            "ci_overlap": n > 0 and ci[0] <= hi and lo <= ci[1]}


def _definitions(sc: Scenario, r: CellResult, trials: int, seed: int) -> dict[str, Any]:
    """One law's P_capture under each of `TRIAL_DEFINITIONS` (captures are encounters)."""
    v0 = align_speeds(sc)[0]
    out = {"h_des": sc.gains.h_des, "all": paper_check(r.k, r.n),
           "encounter": paper_check(r.k, r.encounters)}
    if sc.vehicle.accel_noise > 0:
        out["aware"] = None
    else:
        seen = closest_approach(sc, initial_trials(sc, trial_seeds(seed, trials)))
        seen = seen <= sc.perception.rho_a
        out["aware"] = paper_check(int(np.count_nonzero(r.captured & seen)),
                                   int(np.count_nonzero(seen)))
    out["aligned"] = paper_check(int(np.count_nonzero(r.captured & r.aligned)),
                                 int(np.count_nonzero(r.aligned)))
    out["v0"] = v0
    return out


def _static_thresholds(results: Sequence[CellResult], gammas: Sequence[float]) -> list:
    """The threshold of each consecutive block of len(gammas) static cells."""
    ng = len(gammas)
    return [threshold(gammas, [r.k > 0 for r in results[i:i + ng]])
            for i in range(0, len(results), ng)]


def _swarm_stats(r: CellResult) -> dict[str, Any]:
    """Both capture criteria of one swarming cell (p_align: eq. (6) at the first encounter,
    when the cell ran with align; p_align_bound: the proof's bound)."""
    out = {"p": r.p, "ci95": list(r.ci()), "k": r.k, "n": r.n, "encounters": r.encounters,
           "p_given_encounter": r.k / r.encounters if r.encounters else None,
           "ci95_given_encounter": list(clopper_pearson(r.k, r.encounters))}
    if r.k_align is not None:
        lo, hi = r.ci_align()
        out.update({"p_align": r.p_align, "ci95_align_low": lo, "ci95_align_high": hi,
                    "k_align": r.k_align, "p_align_bound": r.p_align_bound})
    return out


def testbed(*, latency: float = 0.17, latencies: Sequence[float] = TESTBED_LATENCIES,
            gammas: Sequence[float] = TESTBED_GAMMAS, swarm_gamma: float = 1.43,
            h_des: float | None = None, h_values: Sequence[float | None] = TESTBED_H_DES,
            b: float = TESTBED_B, trials: int = 2000, curve_trials: int = 400, seed: int = 0,
            dts: Sequence[float] = TESTBED_DTS, fine_dt: float = FINE_DT,
            definition_h: Sequence[float | None] = DEFINITION_H_DES,
            base: Scenario | None = None, workers: int | None = None,
            dask: str | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Static-guardian threshold in Gamma over latency, and one swarming guardian's P_capture.

    Geometry of Section IV-C from the testbed preset: rho_a = 0.6 m, rho_p = 0.4 m,
    u_max = 6 m/s^2; dt = 0.01 s (latencies in whole ticks); pursuit damping b. The static
    guardian's run is deterministic (one trial per Gamma) and counts the pursuit that starts at
    the encounter only (Prop. 1's question); the swarming guardian's P has a 95 %
    Clopper-Pearson interval, unconditional and given an encounter. At `latency`, besides:
    the static threshold under each of `latency_models` (at dt and at `fine_dt`) against
    `theory.gamma_prop1_latency`; the pure delay's threshold at each tick of `dts`; and the
    swarming P at `swarm_gamma` under each of `TRIAL_DEFINITIONS` for the laws `definition_h`
    (`trials` trials each).
    """
    started = time.perf_counter()
    base = with_overrides(base or load_scenario("testbed"),
                          {"timing.dt": TESTBED_DT, "gains.b": b})
    lats = sorted({round(float(x), 4) for x in (*latencies, latency)})
    at = lats.index(round(latency, 4))
    window = list(base.intruder.arrival_window_s)
    kw = {"workers": workers, "dask": dask, "progress": progress}
    models = latency_models(latency)
    extra = ([{**static_case(m["delay_s"], g, m["lag_s"]), "timing.dt": d}
              for d in (TESTBED_DT, fine_dt) for m in models for g in gammas]
             + [{**static_case(latency, g), "timing.dt": d} for d in dts for g in gammas])
    static_cells = [static_case(lat, g) for lat in lats for g in gammas]
    static = run_cells(base, static_cells + extra, trials=1, seed=seed, one_pursuit=True,
                       desc="testbed static", **kw)
    static, extra_th = static[:len(static_cells)], _static_thresholds(
        static[len(static_cells):], gammas)
    # one swarming guardian: the latency curve, the h_des table, the main cell, and the laws of
    # the trial definitions (align: each first encounter's speed, eq. (6); with one guardian it
    # adds no tick and changes no other number)
    def_cells = [swarm_case(latency, swarm_gamma, h, window) for h in definition_h]
    swarm_cells = ([swarm_case(lat, swarm_gamma, h_des, window) for lat in lats]
                   + [swarm_case(latency, swarm_gamma, h, window) for h in h_values]
                   + [swarm_case(latency, swarm_gamma, h_des, window)] + def_cells)
    counts = ([curve_trials] * (len(lats) + len(h_values)) + [trials]
              + [trials] * len(def_cells))
    swarm = run_cells(base, swarm_cells, trials=counts, seed=seed, align=True,
                      desc="testbed swarm", **kw)
    swarm, defs = swarm[:len(swarm) - len(def_cells)], swarm[len(swarm) - len(def_cells):]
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

    def closed(delay: float, lag: float = 0.0) -> float:
        return float(theory.gamma_prop1_latency(base.vehicle.u_max, p.rho_a, p.rho_p, delay, lag))

    nm = len(models)
    for m, th, th_fine in zip(models, extra_th[:nm], extra_th[nm:2 * nm], strict=True):
        m.update({"static_threshold_gamma": th, "static_threshold_fine_dt_gamma": th_fine,
                  "closed_form_gamma": closed(m["delay_s"], m["lag_s"])})
    dt_table = []
    for d, th in zip(dts, extra_th[2 * nm:], strict=True):
        n_ticks = delay_ticks(with_overrides(base, {"vehicle.delay_s": latency}).vehicle, d)
        eff = n_ticks * d
        dt_table.append({"dt": d, "delay_ticks": n_ticks, "effective_delay_s": eff,
                         "static_threshold_gamma": th, "closed_form_gamma": closed(eff),
                         "closed_form_tick_late_gamma": closed(eff + d)})
    laws = [_definitions(with_overrides(base, c), r, trials, seed)
            for c, r in zip(def_cells, defs, strict=True)]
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
        "latency_models": {"latency_s": latency, "dt": TESTBED_DT, "fine_dt": fine_dt,
                           "models": models},
        "dt_table": dt_table,
        "swarm_definitions": {"latency_s": latency, "gamma": swarm_gamma, "trials": trials,
                              "definitions": TRIAL_DEFINITIONS, "laws": laws},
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
                + len(h_values) * curve_trials + trials + len(extra)
                + len(definition_h) * trials),
    }

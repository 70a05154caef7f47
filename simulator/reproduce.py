"""The paper's numerical results as sweeps: Fig. 5, Fig. 6 and the testbed of Section IV-C.

Each function returns a JSON-safe dict that carries its full configuration (base scenario, the
per-cell overrides, seed, trial count, the seed rule) next to the numbers, so any cell or trial
can be re-run on its own (``mosquito run`` with the cell's overrides and ``--seed seed + k``).
The modelling choices behind them are in docs/modelling.md, the results in docs/reproduction.md.

Common to the Fig. 5 and Fig. 6 cells: each orbit cell lets the intruder arrive at O at a time
uniform in [t_in, t_in + ARRIVAL_WIDTH_S], t_in = 1.05 (R_reach + rho_a) / v_T + dt, where
R_reach = U^-1(E(v_max, R_min)) is the farthest a guardian on that orbit gets from O: the
intruder starts outside everybody's perception, and the guardians' orbits have little time to
drift (the sampled-data orbit gains about u_max^2 dt / 2 of energy per second).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agent import __version__, theory
from agent.config import Scenario, load_scenario, with_overrides
from simulator.batch import reach
from simulator.initial import center_saturation
from simulator.stats import clopper_pearson
from simulator.sweep import CellResult, run_cells

ARRIVAL_WIDTH_S = 0.5
#: capture_hold_s of the Fig. 5 / Fig. 6 cells: every hold from 2 s to 10 s gave the very same
#: captures in the cells measured (docs/modelling.md), 1 s did not; 2 s ends captured trials
#: soonest
FIG_HOLD_S = 2.0
SEED_RULE = "trial k of every cell uses seed + k (numpy default_rng), as `mosquito run --seed`"
#: omega above this is called circular, below OMEGA_RADIAL radial, blended in between
OMEGA_CIRCULAR = 0.9
OMEGA_RADIAL = 0.1


def shape_of(omega: float) -> str:
    """"circular", "radial" or "blended" for a roundness omega of eq. (12)."""
    if not math.isfinite(omega) or omega <= OMEGA_RADIAL:
        return "radial"
    return "circular" if omega >= OMEGA_CIRCULAR else "blended"


def arrival_window(scenario: Scenario, r_min: float, v_max: float) -> list[float]:
    """[t_in, t_in + ARRIVAL_WIDTH_S]: the intruder starts outside every guardian's rho_a."""
    u = center_saturation(scenario)
    far = float(reach(np.array([r_min, 0.0]), np.array([0.0, v_max]), scenario.gains.k_center, u))
    t_in = 1.05 * (far + scenario.perception.rho_a) / scenario.v_t + scenario.timing.dt
    return [round(t_in, 6), round(t_in + ARRIVAL_WIDTH_S, 6)]


def orbit_cell(scenario: Scenario, r_min: float, v_max: float,
               hold_s: float | None = None) -> dict[str, Any]:
    """The overrides of one orbit cell (hold_s: capture_hold_s, None keeps the scenario's)."""
    cell = {"swarm.formation": "orbit", "swarm.r_min": float(r_min), "swarm.v_max": float(v_max),
            "swarm.eps": None, "swarm.omega": None,
            "intruder.arrival_window_s": arrival_window(scenario, r_min, v_max),
            "intruder.arrival_s": None}
    if hold_s is not None:
        cell["timing.capture_hold_s"] = float(hold_s)
    return cell


def _eps_omega(scenario: Scenario, r_min: float, v_max: float) -> tuple[float, float]:
    p = scenario.perception
    return theory.eps_omega_from_orbit(r_min, v_max, v_t=scenario.v_t,
                                       u_max=center_saturation(scenario), rho_p=p.rho_p,
                                       rho_a=p.rho_a)


def _meta(base: Scenario, seed: int, trials: int, started: float, total: int) -> dict[str, Any]:
    elapsed = time.perf_counter() - started
    return {"scenario": base.to_dict(), "seed": seed, "trials": trials, "seed_rule": SEED_RULE,
            "version": __version__, "elapsed_s": round(elapsed, 3),
            "trials_per_s": round(total / elapsed, 1) if elapsed > 0 else None}


def _best(results: dict[tuple[int, ...], CellResult]) -> tuple[tuple[int, ...], list]:
    """The cell with the highest P (first on ties) and every cell whose 95 % interval overlaps."""
    key = max(results, key=lambda c: (results[c].p, -results[c].n))
    lo_best = results[key].ci()[0]
    plateau = [list(c) for c, r in results.items() if r.ci()[1] >= lo_best]
    return key, plateau


# ---- Fig. 5 ----------------------------------------------------------------------------------


def fig5(gamma: float, *, grid: int = 20, trials: int = 1000, seed: int = 0,
         base: Scenario | None = None, v_hi: float | None = None, r_hi: float | None = None,
         hold_s: float = FIG_HOLD_S, workers: int | None = None, dask: str | None = None,
         progress: bool | None = None) -> dict[str, Any]:
    """P_capture over (R_min, v_max) (Fig. 5 c, d): N = 12, alpha = 0.5 in the fig5 preset.

    Axes: v_max = v_hi (j + 1) / grid, R_min = r_hi i / (grid - 1); defaults v_hi = 2.5
    sqrt(u rho_a), r_hi = 1.25 rho_a. Cells with R_min > v_max^2 / u (no such orbit, the grey
    region) are null.
    """
    started = time.perf_counter()
    base = with_overrides(base or load_scenario("fig5"),
                          {"intruder.gamma": float(gamma), "intruder.v_t": None})
    u, rho_a = center_saturation(base), base.perception.rho_a
    v_hi = v_hi if v_hi is not None else 2.5 * math.sqrt(u * rho_a)
    r_hi = r_hi if r_hi is not None else 1.25 * rho_a
    v_axis = [v_hi * (j + 1) / grid for j in range(grid)]
    r_axis = [r_hi * i / (grid - 1) for i in range(grid)]
    keys = [(i, j) for i, r in enumerate(r_axis) for j, v in enumerate(v_axis)
            if r <= v * v / u * (1 + 1e-9)]
    cells = [orbit_cell(base, r_axis[i], v_axis[j], hold_s) for i, j in keys]
    res = dict(zip(keys, run_cells(base, cells, trials=trials, seed=seed, workers=workers,
                                   dask=dask, progress=progress, desc=f"fig5 Gamma={gamma}"),
                   strict=True))
    table = [[None] * grid for _ in range(grid)]
    lo_t, hi_t, enc_t = ([[None] * grid for _ in range(grid)] for _ in range(3))
    for (i, j), r in res.items():
        table[i][j] = r.p
        lo_t[i][j], hi_t[i][j] = r.ci()
        enc_t[i][j] = r.encounters / r.n
    (bi, bj), plateau = _best(res)
    eps, omega = _eps_omega(base, r_axis[bi], v_axis[bj])
    best = {"p": res[bi, bj].p, "r_min": r_axis[bi], "v_max": v_axis[bj], "eps": eps,
            "omega": omega, "shape": shape_of(omega), "ci95": list(res[bi, bj].ci()),
            "k": res[bi, bj].k, "n": res[bi, bj].n}
    pl_omega = [_eps_omega(base, r_axis[i], v_axis[j])[1] for i, j in plateau]
    return {
        "figure": "fig5", "gamma": float(gamma), "alpha": base.alpha,
        "n_guardians": base.swarm.n, "v_t": base.v_t, "u_max": u, "grid": grid,
        "r_min": r_axis, "v_max": v_axis, "p_capture": table, "ci95_low": lo_t,
        "ci95_high": hi_t, "p_encounter": enc_t,
        "infeasible": "r_min > v_max^2 / u_max (no orbit of eq. 9 has that shape; grey in Fig. 5)",
        "best": best,
        "best_scenario": with_overrides(base, cells[keys.index((bi, bj))]).to_dict(),
        "capture_hold_s": hold_s,
        "plateau": {"cells": plateau, "omega_range": [min(pl_omega), max(pl_omega)],
                    "note": "cells whose 95 % interval reaches the best cell's lower bound"},
        "cell_overrides": "orbit_cell(): swarm.r_min, swarm.v_max, intruder.arrival_window_s = "
                          f"[t_in, t_in + {ARRIVAL_WIDTH_S}], t_in = 1.05 (R_reach + rho_a) / v_T"
                          " + dt",
        **_meta(base, seed, trials, started, len(cells) * trials),
    }


# ---- Fig. 6 ----------------------------------------------------------------------------------

FIG6_ALPHAS = (0.2, 0.35, 0.5, 0.65, 0.8)
FIG6_GAMMAS = (0.3, 0.5, 0.7, 0.9, 1.1)
FIG6_EPS = (0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.9, 1.1, 1.3, 1.6)
FIG6_OMEGAS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def fig6(*, alphas: Sequence[float] = FIG6_ALPHAS, gammas: Sequence[float] = FIG6_GAMMAS,
         eps: Sequence[float] = FIG6_EPS, omegas: Sequence[float] = FIG6_OMEGAS,
         trials: int = 200, seed: int = 0, base: Scenario | None = None,
         hold_s: float = FIG_HOLD_S, vary: str = "rho_p", workers: int | None = None,
         dask: str | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Optimal eps, omega and the P_capture they reach over (alpha, Gamma) (Fig. 6 a-c).

    vary = "rho_p": alpha sets rho_p = alpha rho_a (rho_a, u_max, N from the fig5 preset);
    vary = "rho_a": rho_p stays, rho_a = rho_p / alpha, and c keeps its ratio c rho_a / u_max
    (eq. 3). Each (alpha, Gamma) searches the (eps, omega) grid, turned into (R_min, v_max) by
    Remark 2 (saturated U).
    """
    started = time.perf_counter()
    base0 = base or load_scenario("fig5")
    rho_a, rho_p = base0.perception.rho_a, base0.perception.rho_p
    ratio = base0.gains.c * rho_a / base0.vehicle.u_max
    cells, keys, scen = [], [], {}
    for a_i, a in enumerate(alphas):
        if vary == "rho_p":
            ranges = {"perception.rho_p": a * rho_a}
        elif vary == "rho_a":
            ranges = {"perception.rho_a": rho_p / a, "perception.rho_p": rho_p,
                      "gains.c": ratio * base0.vehicle.u_max * a / rho_p}
        else:
            raise ValueError(f"vary = {vary!r} must be 'rho_p' or 'rho_a'")
        for g_i, g in enumerate(gammas):
            sc = with_overrides(base0, {**ranges, "intruder.gamma": g, "intruder.v_t": None})
            scen[a_i, g_i] = sc
            p = sc.perception
            for e_i, e in enumerate(eps):
                for o_i, o in enumerate(omegas):
                    r_min, v_max = theory.orbit_from_eps_omega(
                        e, o, v_t=sc.v_t, u_max=center_saturation(sc), rho_p=p.rho_p,
                        rho_a=p.rho_a)
                    cell = orbit_cell(sc, r_min, v_max, hold_s)
                    cell.update({**ranges, "intruder.gamma": g, "intruder.v_t": None})
                    cells.append(cell)
                    keys.append((a_i, g_i, e_i, o_i))
    res = dict(zip(keys, run_cells(base0, cells, trials=trials, seed=seed, workers=workers,
                                   dask=dask, progress=progress, desc="fig6"), strict=True))
    na, ng = len(alphas), len(gammas)
    p_opt, e_opt, o_opt, ci, maps, e_rng, o_rng = ([[None] * ng for _ in range(na)]
                                                   for _ in range(7))
    for a_i in range(na):
        for g_i in range(ng):
            sub = {(e_i, o_i): res[a_i, g_i, e_i, o_i] for e_i in range(len(eps))
                   for o_i in range(len(omegas))}
            (e_b, o_b), plateau = _best(sub)
            e_rng[a_i][g_i] = [min(eps[c[0]] for c in plateau), max(eps[c[0]] for c in plateau)]
            o_rng[a_i][g_i] = [min(omegas[c[1]] for c in plateau),
                               max(omegas[c[1]] for c in plateau)]
            p_opt[a_i][g_i] = sub[e_b, o_b].p
            e_opt[a_i][g_i], o_opt[a_i][g_i] = eps[e_b], omegas[o_b]
            ci[a_i][g_i] = list(sub[e_b, o_b].ci())
            maps[a_i][g_i] = [[sub[e_i, o_i].p for o_i in range(len(omegas))]
                              for e_i in range(len(eps))]
    return {
        "figure": "fig6", "vary": vary, "alpha": list(alphas), "gamma": list(gammas),
        "eps": list(eps),
        "omega": list(omegas), "p_capture": p_opt, "eps_opt": e_opt, "omega_opt": o_opt,
        "ci95": ci, "maps": maps, "capture_hold_s": hold_s,
        "eps_plateau": e_rng, "omega_plateau": o_rng,
        "plateau_note": "range of eps and omega over the orbits whose 95 % interval reaches the "
                        "best orbit's lower bound (statistically as good)",
        "maps_axes": "maps[alpha][gamma][eps][omega] = P_capture",
        "regions": {"prop1": [1.0] * na,
                    "cor2": [float(theory.gamma_cor2(a)) for a in alphas],
                    "cor1": [float(theory.gamma_cor1(a)) for a in alphas]},
        "cell_overrides": ("perception.rho_p = alpha rho_a" if vary == "rho_p" else
                           "perception.rho_a = rho_p / alpha, gains.c = (c rho_a / u_max) u_max "
                           "/ rho_a") + ", intruder.gamma = Gamma, then orbit_cell() of "
                          "orbit_from_eps_omega(eps, omega)",
        **_meta(base0, seed, trials, started, len(cells) * trials),
    }


# ---- Section IV-C: the testbed ---------------------------------------------------------------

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

"""The paper's numerical results as sweeps: Fig. 5 and Fig. 6 (the testbed of Section IV-C is
`simulator.testbed`).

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

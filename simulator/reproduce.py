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
from simulator import optimum
from simulator.batch import align_speeds, reach
from simulator.initial import center_saturation
from simulator.optimum import CRITERIA, shape_of  # noqa: F401  (shape_of: re-exported)
from simulator.sweep import CellResult, run_cells

ARRIVAL_WIDTH_S = 0.5
#: capture_hold_s of the Fig. 5 / Fig. 6 cells: every hold from 2 s to 10 s gave the very same
#: captures in the cells measured (docs/modelling.md), 1 s did not; 2 s ends captured trials
#: soonest
FIG_HOLD_S = 2.0
SEED_RULE = ("trial k of every cell uses seed + k (numpy default_rng), as `mosquito run --seed`; "
             "the screening of finalists seed + 2000000 + k, the confirmation of the optima "
             "seed + 1000000 + k")
#: fresh re-estimates of each optimum: trials per cell in Fig. 5 and in Fig. 6
FIG5_FRESH_TRIALS = 20000
FIG6_FRESH_TRIALS = 1000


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


def _meta(base: Scenario, seed: int, trials: int, started: float, total: int) -> dict[str, Any]:
    elapsed = time.perf_counter() - started
    return {"scenario": base.to_dict(), "seed": seed, "trials": trials, "seed_rule": SEED_RULE,
            "version": __version__, "elapsed_s": round(elapsed, 3),
            "trials_per_s": round(total / elapsed, 1) if elapsed > 0 else None}


def _runner(base: Scenario, hold_s: float, desc: str, seed: int, **kw: Any) -> optimum.Runner:
    """Runs (problem, orbit) cells on `base`: orbit_cell, then the problem's own overrides;
    both criteria (run_cells(align=True)); `seed` is the sweep's (others: fresh seeds)."""
    def run(items, trials: int, seed_now: int) -> list[CellResult]:
        cells = []
        for pb, (r_min, v_max) in items:
            cell = orbit_cell(pb.scenario, r_min, v_max, hold_s)
            cell.update(pb.extra)
            cells.append(cell)
        phase = {seed: "", seed + optimum.SCREEN_OFFSET: " (screening seeds)"}.get(
            seed_now, " (confirmation seeds)")
        run.trials += trials * len(cells)
        return run_cells(base, cells, trials=trials, seed=seed_now, align=True,
                         desc=desc + phase, **kw)
    run.trials = 0
    return run


def _grid_tables(results: dict, keys: list, points: list, shape: tuple[int, int]
                 ) -> dict[str, list]:
    """The per-cell tables of a map, both criteria (None where no orbit)."""
    names = ("p_capture", "ci95_low", "ci95_high", "p_encounter", "p_align", "ci95_align_low",
             "ci95_align_high", "p_align_bound")
    out = {k: [[None] * shape[1] for _ in range(shape[0])] for k in names}
    for (i, j), pt in zip(keys, points, strict=True):
        r = results[pt]
        lo, hi = r.ci()
        alo, ahi = r.ci_align()
        for name, x in zip(names, (r.p, lo, hi, r.encounters / r.n, r.p_align, alo, ahi,
                                   r.p_align_bound), strict=True):
            out[name][i][j] = x
    return out


def _plateau(pb: optimum.Problem, criterion: str, best: dict) -> dict[str, Any]:
    pts = optimum.plateau(pb, criterion, (best["r_min"], best["v_max"]))
    om = [optimum.eps_omega(pb.scenario, q)[1] for q in pts]
    return {"orbits": [list(q) for q in pts], "omega_range": [min(om), max(om)],
            "note": "orbits whose 95 % interval on the sweep's seeds reaches the optimum's lower "
                    "bound (an overlap, not a test: see `paired`)"}


# ---- Fig. 5 ----------------------------------------------------------------------------------


def _fig5_neighbours(scenario: Scenario, r_hi: float, v_hi: float, grid: int):
    """Refinement level L: the 8 orbits at +- 1 / 2^L of the grid's index step around a point
    in (R_min, v_max), R_min >= 0, v_max > 0, feasible (R_min <= v_max^2 / u). Computed in index
    space, R_min = r_hi x / (grid - 1), v_max = v_hi y / grid, so that a refined orbit on a grid
    line has the grid's very bits."""
    u = center_saturation(scenario)

    def around(pt, level):
        x = round(pt[0] * (grid - 1) / r_hi * 1024) / 1024
        y = round(pt[1] * grid / v_hi * 1024) / 1024
        h = 1.0 / 2**level
        out = []
        for a in (-1, 0, 1):
            for b in (-1, 0, 1):
                r, v = r_hi * (x + a * h) / (grid - 1), v_hi * (y + b * h) / grid
                if (a or b) and r >= 0 and v > 0 and r <= v * v / u * (1 + 1e-9):
                    out.append((r, v))
        return out
    return around


def fig5(gamma: float, *, grid: int = 20, trials: int = 1000, seed: int = 0,
         base: Scenario | None = None, v_hi: float | None = None, r_hi: float | None = None,
         hold_s: float = FIG_HOLD_S, refine: int = 1, fresh_trials: int = FIG5_FRESH_TRIALS,
         workers: int | None = None, dask: str | None = None,
         progress: bool | None = None) -> dict[str, Any]:
    """P over (R_min, v_max) (Fig. 5 c, d) under both capture criteria: N = 12, alpha = 0.5 in
    the fig5 preset.

    Axes: v_max = v_hi (j + 1) / grid, R_min = r_hi i / (grid - 1); defaults v_hi = 2.5
    sqrt(u rho_a), r_hi = 1.25 rho_a. Cells with R_min > v_max^2 / u (no such orbit, the grey
    region) are null. For each criterion the optimum is refined `refine` times around it,
    re-estimated on `fresh_trials` fresh seeds and compared with the best orbit of each shape
    by paired differences (`simulator.optimum`).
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
    points = [(r_axis[i], v_axis[j]) for i, j in keys]
    run = _runner(base, hold_s, f"fig5 Gamma={gamma}", seed, workers=workers, dask=dask,
                  progress=progress)
    pb = optimum.Problem(base, {}, {}, _fig5_neighbours(base, r_hi, v_hi, grid))
    pb.results.update(zip(points, run([(pb, q) for q in points], trials, seed), strict=True))
    tables = _grid_tables(pb.results, keys, points, (grid, grid))
    optimum.refine([pb], run, levels=refine, trials=trials, seed=seed)
    rep = optimum.report([pb], run, fresh_trials=fresh_trials, seed=seed)[0]
    best, best_align = rep["capture"], rep["align"]
    scen = {c: with_overrides(base, orbit_cell(base, b["r_min"], b["v_max"], hold_s)).to_dict()
            for c, b in (("capture", best), ("align", best_align))}
    v0, bound = align_speeds(base)
    return {
        "figure": "fig5", "gamma": float(gamma), "alpha": base.alpha,
        "n_guardians": base.swarm.n, "v_t": base.v_t, "u_max": u, "grid": grid,
        "r_min": r_axis, "v_max": v_axis, **tables,
        "criteria": CRITERIA_NOTE, "v0": v0, "v0_bound": bound,
        "infeasible": "r_min > v_max^2 / u_max (no orbit of eq. 9 has that shape; grey in Fig. 5)",
        "best": best, "best_align": best_align,
        "best_scenario": scen["capture"], "best_align_scenario": scen["align"],
        "refined": {"levels": refine, "orbits": [_refined_row(pb, q) for q in pb.refined],
                    "rule": "level L: R_min +- dr / 2^L, v_max +- dv / 2^L around each "
                            "criterion's best (dr, dv: the grid's spacing), same seeds as the "
                            "grid"},
        "selection": SELECTION_NOTE,
        "capture_hold_s": hold_s,
        "plateau": _plateau(pb, "capture", best),
        "plateau_align": _plateau(pb, "align", best_align),
        "cell_overrides": "orbit_cell(): swarm.r_min, swarm.v_max, intruder.arrival_window_s = "
                          f"[t_in, t_in + {ARRIVAL_WIDTH_S}], t_in = 1.05 (R_reach + rho_a) / v_T"
                          " + dt",
        "fresh_trials": fresh_trials,
        **_meta(base, seed, trials, started, run.trials),
    }


CRITERIA_NOTE = {
    "capture": "p_capture: a guardian pursues by eq. (5) from its encounter (within rho_p) and "
               "keeps the intruder within rho_a for capture_hold_s (Definition 1, simulated)",
    "align": "p_align: a guardian meets the intruder (within rho_p) with ||v_T - v_i|| <= v0 of "
             "eq. (6), v0 = sqrt(u_max (rho_a^2 - rho_p^2) / rho_a) (Section III-C's criterion); "
             "p_align_bound: the same with the bound of Prop. 2's proof, sqrt(c (rho_a^2 - "
             "rho_p^2))",
}
SELECTION_NOTE = (
    "per criterion, three sets of seeds (simulator/optimum.py): the sweep's (seed + k) rank "
    "every orbit, grid and refined (highest P, ties to the larger Clopper-Pearson lower bound, "
    "then the first listed: grid in row-major order, then refined orbits in order); the "
    "`finalists` best of each shape (circular omega >= 0.9, radial <= 0.1, blended between) "
    "are re-run on screening seeds (seed + 2000000 + k), where the best of each shape is its "
    "champion and the best champion the optimum; the champions are re-run on confirmation "
    "seeds (seed + 1000000 + k): `fresh` is the optimum's estimate there (the number to "
    "quote), `paired` the optimum minus each other champion on those common seeds with a 95 % "
    "normal interval of the mean per-trial difference; 'beats' only if it excludes 0")


def _refined_row(pb: optimum.Problem, q) -> dict[str, Any]:
    r = pb.results[q]
    e, o = optimum.eps_omega(pb.scenario, q)
    return {"r_min": q[0], "v_max": q[1], "eps": e, "omega": o, "p_capture": r.p,
            "p_align": r.p_align, "n": r.n}


# ---- Fig. 6 ----------------------------------------------------------------------------------

FIG6_ALPHAS = (0.2, 0.35, 0.5, 0.65, 0.8)
FIG6_GAMMAS = (0.3, 0.5, 0.7, 0.9, 1.1)
#: eps up to 3.2: under eq. (6)'s criterion a grid that stopped at 1.6 had its optima on the edge
FIG6_EPS = (0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.9, 1.1, 1.3, 1.6, 2.0, 2.5, 3.2)
FIG6_OMEGAS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def _orbit(sc: Scenario, e: float, o: float) -> tuple[float, float]:
    """(R_min, v_max) of (eps, omega) in a scenario, Remark 2 (saturated U)."""
    p = sc.perception
    r, v = theory.orbit_from_eps_omega(e, o, v_t=sc.v_t, u_max=center_saturation(sc),
                                       rho_p=p.rho_p, rho_a=p.rho_a)
    return float(r), float(v)


def _fig6_neighbours(sc: Scenario):
    """Refinement level L: the 8 orbits eps (1 +- 0.15 / 2^(L-1)), omega +- 0.1 / 2^(L-1)
    (omega clipped to [0, 1]) around a point: about half the (eps, omega) grid's spacing."""
    def around(pt, level):
        e, o = optimum.eps_omega(sc, pt)
        h_e, h_o = 0.15 / 2 ** (level - 1), 0.1 / 2 ** (level - 1)
        out = []
        for a in (-1, 0, 1):
            for b in (-1, 0, 1):
                o2 = min(1.0, max(0.0, o + b * h_o))
                if (a or b) and (a or o2 != o):
                    q = _orbit(sc, e * (1 + a * h_e), o2)
                    if q not in out:
                        out.append(q)
        return out
    return around


def fig6(*, alphas: Sequence[float] = FIG6_ALPHAS, gammas: Sequence[float] = FIG6_GAMMAS,
         eps: Sequence[float] = FIG6_EPS, omegas: Sequence[float] = FIG6_OMEGAS,
         trials: int = 200, seed: int = 0, base: Scenario | None = None,
         hold_s: float = FIG_HOLD_S, vary: str = "rho_p", refine: int = 1,
         fresh_trials: int = FIG6_FRESH_TRIALS, workers: int | None = None,
         dask: str | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Optimal eps, omega and the P they reach over (alpha, Gamma) (Fig. 6 a-c), under both
    capture criteria.

    vary = "rho_p": alpha sets rho_p = alpha rho_a (rho_a, u_max, N from the fig5 preset);
    vary = "rho_a": rho_p stays, rho_a = rho_p / alpha, and c keeps its ratio c rho_a / u_max
    (eq. 3). Each (alpha, Gamma) searches the (eps, omega) grid, turned into (R_min, v_max) by
    Remark 2 (saturated U), refines around each criterion's optimum, re-estimates it on fresh
    seeds and compares it with the best of each shape (`simulator.optimum`).
    """
    started = time.perf_counter()
    base0 = base or load_scenario("fig5")
    rho_a, rho_p = base0.perception.rho_a, base0.perception.rho_p
    ratio = base0.gains.c * rho_a / base0.vehicle.u_max
    run = _runner(base0, hold_s, "fig6", seed, workers=workers, dask=dask, progress=progress)
    problems, grids, todo = {}, {}, []
    for a_i, a in enumerate(alphas):
        if vary == "rho_p":
            ranges = {"perception.rho_p": a * rho_a}
        elif vary == "rho_a":
            ranges = {"perception.rho_a": rho_p / a, "perception.rho_p": rho_p,
                      "gains.c": ratio * base0.vehicle.u_max * a / rho_p}
        else:
            raise ValueError(f"vary = {vary!r} must be 'rho_p' or 'rho_a'")
        for g_i, g in enumerate(gammas):
            extra = {**ranges, "intruder.gamma": g, "intruder.v_t": None}
            sc = with_overrides(base0, extra)
            pb = optimum.Problem(sc, extra, {}, _fig6_neighbours(sc))
            problems[a_i, g_i] = pb
            for e_i, e in enumerate(eps):
                for o_i, o in enumerate(omegas):
                    q = _orbit(sc, e, o)
                    grids[a_i, g_i, e_i, o_i] = q
                    todo.append((pb, q))
    for (pb, q), r in zip(todo, run(todo, trials, seed), strict=True):
        pb.results[q] = r
    pbs = list(problems.values())
    optimum.refine(pbs, run, levels=refine, trials=trials, seed=seed)
    reps = dict(zip(problems, optimum.report(pbs, run, fresh_trials=fresh_trials, seed=seed),
                    strict=True))
    na, ng = len(alphas), len(gammas)

    def table(fn):
        return [[fn(a_i, g_i) for g_i in range(ng)] for a_i in range(na)]

    def plateau_range(a_i, g_i, crit, which):
        b = reps[a_i, g_i][crit]
        pts = optimum.plateau(problems[a_i, g_i], crit, (b["r_min"], b["v_max"]))
        vals = [optimum.eps_omega(problems[a_i, g_i].scenario, q)[which] for q in pts]
        return [min(vals), max(vals)]

    def grid_map(a_i, g_i, attr):
        res = problems[a_i, g_i].results
        return [[getattr(res[grids[a_i, g_i, e_i, o_i]], attr) for o_i in range(len(omegas))]
                for e_i in range(len(eps))]

    out = {"figure": "fig6", "vary": vary, "alpha": list(alphas), "gamma": list(gammas),
           "eps": list(eps), "omega": list(omegas), "criteria": CRITERIA_NOTE}
    for crit, suffix in (("capture", ""), ("align", "_align")):
        name = "p_capture" if crit == "capture" else "p_align"
        out[name] = table(lambda a, g, c=crit: reps[a, g][c]["p"])
        out["eps_opt" + suffix] = table(lambda a, g, c=crit: reps[a, g][c]["eps"])
        out["omega_opt" + suffix] = table(lambda a, g, c=crit: reps[a, g][c]["omega"])
        out["ci95" + suffix] = table(lambda a, g, c=crit: reps[a, g][c]["ci95"])
        out[name + "_fresh"] = table(lambda a, g, c=crit: reps[a, g][c]["fresh"]["p"])
        out["ci95" + suffix + "_fresh"] = table(
            lambda a, g, c=crit: reps[a, g][c]["fresh"]["ci95"])
        out["eps_plateau" + suffix] = table(lambda a, g, c=crit: plateau_range(a, g, c, 0))
        out["omega_plateau" + suffix] = table(lambda a, g, c=crit: plateau_range(a, g, c, 1))
    out["maps"] = table(lambda a, g: grid_map(a, g, "p"))
    out["maps_align"] = table(lambda a, g: grid_map(a, g, "p_align"))
    out["optima"] = table(lambda a, g: reps[a, g])
    out["refined"] = {"levels": refine,
                      "rule": "level L: eps (1 +- 0.15 / 2^(L-1)), omega +- 0.1 / 2^(L-1) "
                              "around each criterion's best, same seeds",
                      "orbits": table(lambda a, g: [_refined_row(problems[a, g], q)
                                                    for q in problems[a, g].refined])}
    out.update({
        "capture_hold_s": hold_s, "selection": SELECTION_NOTE, "fresh_trials": fresh_trials,
        "plateau_note": "range of eps and omega over the orbits whose 95 % interval reaches the "
                        "best orbit's lower bound (an overlap on the sweep's seeds, not a test)",
        "maps_axes": "maps[alpha][gamma][eps][omega] = P_capture, maps_align the same for "
                     "p_align (grid orbits only)",
        "regions": {"prop1": [1.0] * na,
                    "cor2": [float(theory.gamma_cor2(a)) for a in alphas],
                    "cor1": [float(theory.gamma_cor1(a)) for a in alphas]},
        "cell_overrides": ("perception.rho_p = alpha rho_a" if vary == "rho_p" else
                           "perception.rho_a = rho_p / alpha, gains.c = (c rho_a / u_max) u_max "
                           "/ rho_a") + ", intruder.gamma = Gamma, then orbit_cell() of "
                          "orbit_from_eps_omega(eps, omega)",
        **_meta(base0, seed, trials, started, run.trials),
    })
    return out

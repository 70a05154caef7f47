"""Sensitivity the paper does not show: the number of guardians N and the intruder's miss
distance d, each against Gamma (eq. 2), for the Fig. 5 swarm (alpha = 0.5).

Every Gamma flies its Fig. 6 optimal orbit at alpha = 0.5 (`FIG6_OPTIMA`, the (eps, omega) of
the simulated-pursuit optimum in docs/data/fig6.json, found with N = 12), turned into (R_min,
v_max) by Remark 2 (`agent.theory.orbit_from_eps_omega`, as `reproduce.fig6` does), with
`reproduce.orbit_cell`'s arrival window. Each cell is scored by both criteria of Section
III-C: the simulated pursuit (P_capture, Definition 1) and the encounter criterion (P_align:
some guardian's first encounter within rho_p at a relative speed <= eq. (6)'s v0), from the
same trials (`run_cells(align=True)`).

- `n_map`: N over Gamma, the intruder's line through O.
- `miss_map`: N = 12, the line passing O at d = f (R_reach + rho_p), f in [0, 1], where R_reach
  = U^-1(E) bounds how far a guardian on the orbit gets from O (`batch.reach`, Remark 1's
  energy): beyond R_reach + rho_p no guardian can ever know the intruder. Round orbits turn
  back sooner, at their apoapsis (`apoapsis`, recorded per orbit as r_apo).

Both return JSON-safe dicts with the full configuration (base scenario, every cell's overrides,
seed, trials, the seed rule) next to the numbers, like `reproduce.fig5`; results in
docs/reproduction.md.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agent import __version__, theory
from agent.config import Scenario, load_scenario, with_overrides
from agent.errors import ConfigError
from simulator.batch import align_speeds, reach
from simulator.initial import center_saturation
from simulator.reproduce import FIG_HOLD_S, orbit_cell
from simulator.sweep import CellResult, run_cells

#: Gamma -> the optimal (eps, omega) of Fig. 6 at alpha = 0.5 under simulated pursuit, as
#: stored in docs/data/fig6.json (``optima[alpha][Gamma]["capture"]``; ``mosquito sweep fig6``:
#: N = 12, 200 trials per orbit, refined once, the optimum chosen on screening seeds by
#: `simulator.optimum`; tests/test_reproduction_data.py checks they are the committed ones)
FIG6_OPTIMA: dict[float, tuple[float, float]] = {
    0.3: (0.9350000000000004, 0.0), 0.5: (0.6899999999999998, 0.2), 0.7: (0.45, 1.0),
    0.9: (0.45000000000000007, 0.8000000000000002), 1.1: (0.10000000000000002, 0.0)}
SENS_GAMMAS = tuple(FIG6_OPTIMA)
SENS_NS = (4, 6, 8, 12, 18, 24, 36, 48)
#: d / (R_reach + rho_p): 0 is through O; from 1 on nobody can meet the line (up to the
#: sampled orbit's energy drift)
MISS_FRACTIONS = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0)
#: N of the miss-distance map (the paper's Fig. 5 and Fig. 6)
MISS_N = 12
#: the small (eps, omega) grid searched per (N, Gamma) by `best_orbits`, with eps up to 1.6
#: for P_align, which wants fast orbits; each Gamma's `FIG6_OPTIMA` orbit joins it exactly
#: (`search_set`), since a refined optimum need not lie on it
SEARCH_EPS = (0.1, 0.3, 0.45, 0.6, 1.1, 1.6)
SEARCH_OMEGAS = (0.0, 0.2, 0.4, 0.8, 1.0)
WHATS = ("n", "miss", "both")
SEED_RULE = "trial k of every cell uses seed + k (numpy default_rng), as `mosquito run --seed`"


def _gamma_scenario(base: Scenario, gamma: float) -> Scenario:
    return with_overrides(base, {"intruder.gamma": float(gamma), "intruder.v_t": None})


def apoapsis(r_min: float, v_max: float, *, u_max: float, k_center: float) -> float:
    """The farthest an orbit gets from O [m]: the outer turning point of its radial motion,
    h^2 / (2 r^2) + U(r) = E, with E of eq. (10), U of Remark 1 and the angular momentum
    h = R_min v_max (`orbit_cell` starts every guardian with its velocity tangential at R_min).
    R_reach = U^-1(E) (`batch.reach`) bounds it, and equals it for a radial orbit (h = 0); a
    circular one (R_min = v_max^2 / u_max) never leaves R_min."""
    def pot(r: float) -> float:
        return float(theory.potential_energy(r, u_max=u_max, potential="general",
                                             k_center=k_center))

    e = 0.5 * v_max * v_max + pot(r_min)  # eq. (10)
    h = r_min * v_max
    lo = r_min
    hi = float(reach(np.array([r_min, 0.0]), np.array([0.0, v_max]), k_center, u_max))
    if h == 0.0:
        return hi
    for _ in range(60):  # bisection: no radial kinetic energy is left beyond the turning point
        mid = 0.5 * (lo + hi)
        if 0.5 * h * h / (mid * mid) + pot(mid) <= e:
            lo = mid
        else:
            hi = mid
    return hi


def orbit_of(base: Scenario, gamma: float, eps: float, omega: float) -> dict[str, float]:
    """The orbit of energy eps (eq. 11) and roundness omega (eq. 12) at Gamma: R_min [m] and
    v_max [m/s] by Remark 2, its reach R_reach = U^-1(E) [m] (Remark 1's potential) and its
    true farthest distance `apoapsis` [m], the intruder's speed v_T [m/s], and whether eq. (6)
    can hold on it at all: a guardian's speed never exceeds v_max, so ||v_T - v_i|| <= v0
    needs v_max >= v_T - v0."""
    sc = _gamma_scenario(base, gamma)
    u, p = center_saturation(sc), sc.perception
    r_min, v_max = theory.orbit_from_eps_omega(eps, omega, v_t=sc.v_t, u_max=u, rho_p=p.rho_p,
                                               rho_a=p.rho_a)
    far = reach(np.array([r_min, 0.0]), np.array([0.0, v_max]), sc.gains.k_center, u)
    slowest = sc.v_t - align_speeds(sc)[0]  # eq. (6): |v_i| >= v_T - v0
    return {"gamma": float(gamma), "eps": float(eps), "omega": float(omega),
            "r_min": float(r_min), "v_max": float(v_max), "reach": float(far),
            "r_apo": apoapsis(float(r_min), float(v_max), u_max=u, k_center=sc.gains.k_center),
            "v_t": float(sc.v_t), "v_t_minus_v0": float(slowest),
            "align_possible": bool(v_max >= slowest)}


def optimal_orbit(base: Scenario, gamma: float) -> dict[str, float]:
    """`orbit_of` Gamma's Fig. 6 optimum (`FIG6_OPTIMA`)."""
    if gamma not in FIG6_OPTIMA:
        raise ConfigError(f"Gamma = {gamma} has no Fig. 6 optimum here: use one of "
                          f"{', '.join(map(str, FIG6_OPTIMA))}")
    return orbit_of(base, gamma, *FIG6_OPTIMA[gamma])


def sensitivity_cell(base: Scenario, orbit: Mapping[str, float], *, n: int,
                     miss_distance: float = 0.0, hold_s: float = FIG_HOLD_S) -> dict[str, Any]:
    """The overrides of one cell: `orbit_cell` of the orbit at its Gamma, N guardians, the
    intruder's line `miss_distance` [m] to the side of O."""
    sc = _gamma_scenario(base, orbit["gamma"])
    return {**orbit_cell(sc, orbit["r_min"], orbit["v_max"], hold_s),
            "intruder.gamma": orbit["gamma"], "intruder.v_t": None, "swarm.n": int(n),
            "intruder.miss_distance": float(miss_distance)}


def cell_numbers(r: CellResult) -> dict[str, Any]:
    """Both criteria of one cell with their 95 % Clopper-Pearson intervals."""
    out = {"n_trials": r.n, "encounters": r.encounters, "p_encounter": r.encounters / r.n}
    for name, key in (("capture", "p_capture"), ("align", "p_align"),
                      ("align_bound", "p_align_bound")):
        k, p, ci = r.criterion(name)
        out.update({f"k_{name}": k, key: p, f"ci95_{name}": list(ci)})
    return out


def _check_axes(gammas: Sequence[float], values: Sequence[float], name: str, ok, rule: str
                ) -> None:
    if not gammas or not values:
        raise ConfigError(f"the sensitivity map needs at least one Gamma and one {name}")
    bad = [v for v in values if not ok(v)]
    if bad:
        raise ConfigError(f"{name} {bad}: {rule}")


def _run_map(base: Scenario, keys: list[tuple[int, int]], cells: list[dict[str, Any]],
             shape: tuple[int, int], *, trials: int, seed: int, desc: str,
             **run: Any) -> dict[str, Any]:
    """Run the cells and lay both criteria out as [row][column] tables."""
    results = run_cells(base, cells, trials=trials, seed=seed, align=True, desc=desc, **run)
    tables: dict[str, list[list[Any]]] = {}
    for (i, j), r in zip(keys, results, strict=True):
        for key, value in cell_numbers(r).items():
            tables.setdefault(key, [[None] * shape[1] for _ in range(shape[0])])[i][j] = value
    listed = [{"row": i, "column": j, "overrides": c} for (i, j), c in zip(keys, cells,
                                                                             strict=True)]
    return {**tables, "cells": listed}


def n_map(*, ns: Sequence[int] = SENS_NS, gammas: Sequence[float] = SENS_GAMMAS,
          trials: int = 1000, seed: int = 0, base: Scenario | None = None,
          hold_s: float = FIG_HOLD_S, **run: Any) -> dict[str, Any]:
    """P_capture and P_align over (N, Gamma), rows N, columns Gamma, the line through O.

    run: `run_cells`' workers, dask, progress."""
    _check_axes(gammas, ns, "N", lambda v: int(v) == v and v >= 1, "every N must be >= 1")
    base = base or load_scenario("fig5")
    orbits = [optimal_orbit(base, g) for g in gammas]
    keys = [(i, j) for i in range(len(ns)) for j in range(len(gammas))]
    cells = [sensitivity_cell(base, orbits[j], n=ns[i], hold_s=hold_s) for i, j in keys]
    out = _run_map(base, keys, cells, (len(ns), len(gammas)), trials=trials, seed=seed,
                   desc="sensitivity N", **run)
    return {"map": "n", "rows": "n_guardians", "n_guardians": [int(n) for n in ns],
            "gamma": [float(g) for g in gammas], "orbits": orbits, "miss_distance": 0.0,
            **out}


def miss_map(*, fractions: Sequence[float] = MISS_FRACTIONS,
             gammas: Sequence[float] = SENS_GAMMAS, n: int = MISS_N, trials: int = 1000,
             seed: int = 0, base: Scenario | None = None, hold_s: float = FIG_HOLD_S,
             **run: Any) -> dict[str, Any]:
    """P_capture and P_align over (d, Gamma), rows d = f (R_reach + rho_p), columns Gamma.

    The intruder's line passes O at d [m] to the left of its (uniform) heading; f > 1 is
    allowed (nobody can meet it there). run: `run_cells`' workers, dask, progress."""
    _check_axes(gammas, fractions, "miss fraction", lambda v: v >= 0,
                "every d / (R_reach + rho_p) must be >= 0")
    base = base or load_scenario("fig5")
    rho_p = base.perception.rho_p
    orbits = [optimal_orbit(base, g) for g in gammas]
    d = [[f * (o["reach"] + rho_p) for o in orbits] for f in fractions]
    keys = [(i, j) for i in range(len(fractions)) for j in range(len(gammas))]
    cells = [sensitivity_cell(base, orbits[j], n=n, miss_distance=d[i][j], hold_s=hold_s)
             for i, j in keys]
    out = _run_map(base, keys, cells, (len(fractions), len(gammas)), trials=trials, seed=seed,
                   desc="sensitivity miss", **run)
    return {"map": "miss", "rows": "miss_fraction", "miss_fraction": [float(f) for f in fractions],
            "gamma": [float(g) for g in gammas], "orbits": orbits, "n_guardians": int(n),
            "miss_distance": d, "miss_note": "d = miss_fraction (R_reach + rho_p) [m], "
            "miss_distance[row][column]", **out}


def _best_by(results: Mapping[tuple[float, float], CellResult], name: str) -> dict[str, Any]:
    """The orbit with the highest P under criterion `name` (the first listed on ties), and
    every orbit whose 95 % interval reaches its lower bound (statistically as good)."""
    score = {o: r.criterion(name) for o, r in results.items()}
    best = max(score, key=lambda o: score[o][1])
    k, p, ci = score[best]
    plateau = [list(o) for o, (_, _, c) in score.items() if c[1] >= ci[0]]
    return {"eps": best[0], "omega": best[1], "k": k, "p": p, "ci95": list(ci),
            "plateau": plateau}


def search_set(gamma: float, eps: Sequence[float] = SEARCH_EPS,
               omegas: Sequence[float] = SEARCH_OMEGAS) -> list[tuple[float, float]]:
    """The (eps, omega) orbits `best_orbits` tries at Gamma: Gamma's Fig. 6 optimum first,
    exactly as `FIG6_OPTIMA` holds it (if Gamma has one), then the eps x omega grid in row-major
    order without the grid point that is that optimum up to rounding (within 1e-9). So the
    search always contains the orbit the N map flies, bit for bit, and ties go to it."""
    fixed = FIG6_OPTIMA.get(gamma)
    grid = [(float(e), float(o)) for e in eps for o in omegas]
    if fixed is None:
        return grid
    return [fixed, *(g for g in grid
                     if not (abs(g[0] - fixed[0]) <= 1e-9 and abs(g[1] - fixed[1]) <= 1e-9))]


def best_orbits(*, ns: Sequence[int] = SENS_NS, gammas: Sequence[float] = SENS_GAMMAS,
                eps: Sequence[float] = SEARCH_EPS, omegas: Sequence[float] = SEARCH_OMEGAS,
                trials: int = 1000, seed: int = 0, base: Scenario | None = None,
                hold_s: float = FIG_HOLD_S, **run: Any) -> dict[str, Any]:
    """Per (N, Gamma) the best orbit of `search_set` (the eps x omega grid and Gamma's Fig. 6
    optimum), separately for P_capture and for P_align, the line through O. The maximum over
    many noisy cells is biased up by about a standard error; `plateau` lists the orbits as good
    within the 95 % intervals."""
    _check_axes(gammas, ns, "N", lambda v: int(v) == v and v >= 1, "every N must be >= 1")
    base = base or load_scenario("fig5")
    sets = {g: search_set(g, eps, omegas) for g in gammas}
    shapes = {(g, e, o): orbit_of(base, g, e, o) for g in gammas for e, o in sets[g]}
    keys = [(n, g, e, o) for n in ns for g in gammas for e, o in sets[g]]
    cells = [sensitivity_cell(base, shapes[g, e, o], n=n, hold_s=hold_s) for n, g, e, o in keys]
    res = dict(zip(keys, run_cells(base, cells, trials=trials, seed=seed, align=True,
                                   desc="sensitivity search", **run), strict=True))
    tables: dict[str, list[list[Any]]] = {c: [[None] * len(gammas) for _ in ns]
                                          for c in ("capture", "align")}
    for i, n in enumerate(ns):
        for j, g in enumerate(gammas):
            sub = {(e, o): res[n, g, e, o] for e, o in sets[g]}
            for name, table in tables.items():
                table[i][j] = _best_by(sub, name)
    return {"n_guardians": [int(n) for n in ns], "gamma": [float(g) for g in gammas],
            "eps": [float(e) for e in eps], "omega": [float(o) for o in omegas],
            "orbits": [[list(o) for o in sets[g]] for g in gammas],
            "n_cells": len(keys),
            "best_capture": tables["capture"], "best_align": tables["align"],
            "note": "best[N][Gamma] over orbits[Gamma] (search_set(): the Fig. 6 optimum "
                    "first, then the eps x omega grid), each orbit by orbit_of() and "
                    "sensitivity_cell(); the same seeds in every orbit; ties to the first "
                    "listed"}


def sensitivity(what: str = "both", *, trials: int = 1000, seed: int = 0,
                base: Scenario | None = None, hold_s: float = FIG_HOLD_S,
                ns: Sequence[int] = SENS_NS, fractions: Sequence[float] = MISS_FRACTIONS,
                gammas: Sequence[float] = SENS_GAMMAS, search: bool = False,
                **run: Any) -> dict[str, Any]:
    """`n_map` and/or `miss_map` (what = "n", "miss" or "both") with their configuration;
    search: also `best_orbits` over the N map's cells (`search_set`: SEARCH_EPS x SEARCH_OMEGAS
    and each Gamma's Fig. 6 optimum)."""
    if what not in WHATS:
        raise ConfigError(f"what = {what!r} must be one of {', '.join(WHATS)}")
    started = time.perf_counter()
    base = base or load_scenario("fig5")
    common = {"trials": trials, "seed": seed, "base": base, "hold_s": hold_s,
              "gammas": gammas, **run}
    out: dict[str, Any] = {"figure": "sensitivity", "what": what, "alpha": base.alpha,
                           "n_map": None, "miss_map": None}
    total = 0
    if what in ("n", "both"):
        out["n_map"] = n_map(ns=ns, **common)
        total += len(ns) * len(gammas) * trials
        if search:
            out["n_map"]["search"] = best_orbits(ns=ns, **common)
            total += out["n_map"]["search"]["n_cells"] * trials
    if what in ("miss", "both"):
        out["miss_map"] = miss_map(fractions=fractions, **common)
        total += len(fractions) * len(gammas) * trials
    v0, bound = align_speeds(base)
    elapsed = time.perf_counter() - started
    return {**out, "v0": v0, "v0_bound": bound, "capture_hold_s": hold_s,
            "optima_source": "Fig. 6 at alpha = 0.5 (docs/data/fig6.json optima[alpha][Gamma]"
            "['capture'], mosquito sweep fig6: N = 12, 200 trials per orbit, refined once, "
            "chosen on screening seeds), (eps, omega) -> (R_min, v_max) by "
            "theory.orbit_from_eps_omega",
            "cell_overrides": "sensitivity_cell(): orbit_cell() of the orbit, intruder.gamma, "
            "swarm.n, intruder.miss_distance (every cell's overrides under cells)",
            "criteria": "p_capture: Definition 1 (simulated pursuit, hold capture_hold_s); "
            "p_align: some guardian's first encounter within rho_p at ||v_T - v_i|| <= v0 "
            "(eq. 6); p_align_bound: the same with sqrt(c (rho_a^2 - rho_p^2))",
            "scenario": base.to_dict(), "seed": seed, "trials": trials, "seed_rule": SEED_RULE,
            "version": __version__, "elapsed_s": round(elapsed, 3),
            "trials_per_s": round(total / elapsed, 1) if elapsed > 0 else None}


def _table(m: Mapping[str, Any], label: str, rows: Sequence[Any]) -> list[str]:
    head = f"{label:>6}  " + "  ".join(f"G={g:<9.2g}" for g in m["gamma"])
    lines = [head]
    for i, row in enumerate(rows):
        cells = "  ".join(f"{m['p_capture'][i][j]:.3f}/{m['p_align'][i][j]:.3f}"
                          for j in range(len(m["gamma"])))
        lines.append(f"{row:>6}  {cells}")
    return lines


def summary(result: Mapping[str, Any]) -> str:
    """The terminal summary: P_capture / P_align per cell of each map."""
    lines = [f"sensitivity ({result['trials']} trials/cell, seed {result['seed']}, "
             f"{result['elapsed_s']:.1f} s): P_capture/P_align"]
    if result["n_map"]:
        lines += ["N over Gamma (line through O):",
                  *_table(result["n_map"], "N", result["n_map"]["n_guardians"])]
        search = result["n_map"].get("search")
        if search:
            lines.append("best orbit of the eps x omega set, P_capture (eps, omega):")
            for i, n in enumerate(search["n_guardians"]):
                lines.append(f"{n:>6}  " + "  ".join(
                    f"{b['p']:.3f} ({b['eps']:g}, {b['omega']:g})"
                    for b in search["best_capture"][i]))
    if result["miss_map"]:
        m = result["miss_map"]
        lines += [f"d / (R_reach + rho_p) over Gamma (N = {m['n_guardians']}):",
                  *_table(m, "d/R", m["miss_fraction"])]
    return "\n".join(lines)

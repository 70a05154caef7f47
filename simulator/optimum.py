"""Reporting the best orbit of a sweep honestly: refinement, fresh seeds and paired comparisons.

A sweep's optimum is the maximum over hundreds of cells estimated on the same seeds, so its own
estimate is biased upwards (the winner's curse): the cell that won is, more often than not, one
whose seeds happened to be kind to it. And two cells estimated on the same seeds (common random
numbers) are not independent, so comparing their Clopper-Pearson intervals is the wrong test
both ways. This module does what `reproduce.fig5` and `reproduce.fig6` report instead, for each
capture criterion separately ("capture": the simulated pursuit of Definition 1; "align": an
encounter within eq. (6)'s v0), in three sets of seeds that never overlap:

1. Sweep seeds (seed + k). Every orbit of the grid; `refine` times, the neighbours that
   `Problem.neighbours` proposes around the current best (half the grid's spacing, then a
   quarter...) join them. Ranking everywhere: the highest P, ties to the larger Clopper-Pearson
   lower bound (the larger n), then to the orbit listed first (grid cells in row-major order,
   then refined ones in the order they were added).
2. Screening seeds (seed + SCREEN_OFFSET + k, `screen_trials` each): the `finalists` best
   orbits of each shape (circular, blended, radial) on the sweep's seeds are re-run; the best of
   each shape there is its champion, and the best champion is the optimum. Selecting on seeds
   of their own removes most of the sweep's luck from the choice.
3. Confirmation seeds (seed + FRESH_OFFSET + k, `fresh_trials` each): the champions are re-run
   once more. The optimum's estimate there (`fresh`) is unbiased, the number to quote; the
   paired differences there between the optimum and each other shape's champion, with their 95 %
   interval (`stats.paired_difference`), are the test: "beats" needs the interval to exclude 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from agent import theory
from agent.config import Scenario
from simulator.initial import center_saturation
from simulator.stats import paired_difference
from simulator.sweep import CellResult

#: the capture criteria a sweep reports: simulated pursuit, and eq. (6) at the encounter
CRITERIA = ("capture", "align")
#: screening and confirmation seeds start this far above the sweep's seed (no stage runs 10^6
#: trials per cell, so the three sets never overlap)
SCREEN_OFFSET = 2_000_000
FRESH_OFFSET = 1_000_000
#: orbits of each shape that go from the sweep to the screening stage
FINALISTS = 3
#: omega above this is called circular, below OMEGA_RADIAL radial, blended in between
OMEGA_CIRCULAR = 0.9
OMEGA_RADIAL = 0.1
SHAPES = ("circular", "blended", "radial")

Point = tuple[float, float]
"""an orbit (R_min [m], v_max [m/s])"""


def shape_of(omega: float) -> str:
    """"circular", "radial" or "blended" for a roundness omega of eq. (12)."""
    if not math.isfinite(omega) or omega <= OMEGA_RADIAL:
        return "radial"
    return "circular" if omega >= OMEGA_CIRCULAR else "blended"


def eps_omega(scenario: Scenario, point: Point) -> tuple[float, float]:
    """(eps, omega) of eqs. (11), (12) of an orbit in a scenario (saturated U)."""
    p = scenario.perception
    return theory.eps_omega_from_orbit(point[0], point[1], v_t=scenario.v_t,
                                       u_max=center_saturation(scenario), rho_p=p.rho_p,
                                       rho_a=p.rho_a)


@dataclass(eq=False)
class Problem:
    """One optimisation: a scenario's orbits, the results on the sweep's seeds so far."""

    scenario: Scenario
    """the cells' scenario (gamma, ranges) before the orbit's overrides"""
    extra: dict[str, Any]
    """overrides every cell adds after `reproduce.orbit_cell`"""
    results: dict[Point, CellResult]
    """every orbit run on the sweep's seeds, grid first (row-major), then refined ones"""
    neighbours: Callable[[Point, int], Sequence[Point]]
    """the orbits around a point at refinement level 1, 2, ... (feasible ones only)"""
    refined: list[Point] = field(default_factory=list)
    """the orbits `refine` added, in order"""


Runner = Callable[[Sequence[tuple[Problem, Point]], int, int], list[CellResult]]
"""run (problem, orbit) cells with run_cells(align=True): (cells, trials, seed) -> results"""


def ranked(pb: Problem, criterion: str, shape: str | None = None) -> list[Point]:
    """The orbits run so far (of one shape, or all), best first: the highest P on the sweep's
    seeds, ties to the larger Clopper-Pearson lower bound, then to the orbit listed first."""
    pts = [pt for pt in pb.results
           if shape is None or shape_of(eps_omega(pb.scenario, pt)[1]) == shape]
    order = sorted(range(len(pts)), key=lambda i: (
        tuple(-x for x in _rank(pb.results[pts[i]], criterion)), i))
    return [pts[i] for i in order]


def best(pb: Problem, criterion: str) -> Point:
    """The best orbit run so far (`ranked`)."""
    return ranked(pb, criterion)[0]


def refine(problems: Sequence[Problem], run: Runner, *, levels: int, trials: int,
           seed: int) -> None:
    """Step 2 for every problem and criterion at once (one batch of cells per level)."""
    for level in range(1, levels + 1):
        todo: list[tuple[Problem, Point]] = []
        for pb in problems:
            for crit in CRITERIA:
                for q in pb.neighbours(best(pb, crit), level):
                    if q not in pb.results and (pb, q) not in todo:
                        todo.append((pb, q))
        if not todo:
            return
        for (pb, q), r in zip(todo, run(todo, trials, seed), strict=True):
            pb.results[q] = r
            pb.refined.append(q)


def _stats(r: CellResult, criterion: str) -> dict[str, Any]:
    k, p, ci = r.criterion(criterion)
    return {"p": p, "ci95": list(ci), "k": k, "n": r.n}


def _outcomes(r: CellResult, criterion: str):
    return r.captured if criterion == "capture" else r.aligned


def describe(pb: Problem, pt: Point, criterion: str) -> dict[str, Any]:
    """An orbit's JSON fields: R_min, v_max, eps, omega, shape, and P on the sweep's seeds."""
    e, o = eps_omega(pb.scenario, pt)
    return {"r_min": pt[0], "v_max": pt[1], "eps": e, "omega": o, "shape": shape_of(o),
            **_stats(pb.results[pt], criterion)}


def _rank(r: CellResult, criterion: str) -> tuple[float, float]:
    _, p, ci = r.criterion(criterion)
    return p, ci[0]


def _batch(run: Runner, needs: list[tuple[Problem, Point]], trials: int, seed: int) -> dict:
    unique = list(dict.fromkeys(needs))
    return dict(zip(unique, run(unique, trials, seed), strict=True)) if unique else {}


def report(problems: Sequence[Problem], run: Runner, *, fresh_trials: int, seed: int,
           screen_trials: int | None = None, finalists: int = FINALISTS
           ) -> list[dict[str, dict[str, Any]]]:
    """Steps 2 and 3 for every problem and criterion (one batch of cells per stage): for each
    problem, {criterion: the optimum's description (P on the sweep's seeds), with `screen` and
    `fresh` (p, ci95, k, n, seed), `finalists` (each shape's orbits screened, with their
    screening P) and `paired` ({shape: that shape's champion, its fresh P, difference, ci95, n,
    discordant, verdict}, None for the optimum's own shape or a shape the sweep has no orbit
    of)}. screen_trials: default fresh_trials // 4 (at least 2)."""
    screen_trials = screen_trials or max(2, fresh_trials // 4)
    screen_seed, fresh_seed = seed + SCREEN_OFFSET, seed + FRESH_OFFSET
    shortlist = {(id(pb), crit, s): ranked(pb, crit, s)[:finalists]
                 for pb in problems for crit in CRITERIA for s in SHAPES}
    screened = _batch(run, [(pb, pt) for pb in problems for crit in CRITERIA for s in SHAPES
                            for pt in shortlist[id(pb), crit, s]], screen_trials, screen_seed)
    champions = {}
    for pb in problems:
        for crit in CRITERIA:
            for s in SHAPES:
                pts = shortlist[id(pb), crit, s]
                champions[id(pb), crit, s] = max(
                    pts, key=lambda q, c=crit: (_rank(screened[pb, q], c), -pts.index(q)),
                    default=None)
    fresh = _batch(run, [(pb, champions[id(pb), crit, s]) for pb in problems
                         for crit in CRITERIA for s in SHAPES
                         if champions[id(pb), crit, s] is not None], fresh_trials, fresh_seed)
    out = []
    for pb in problems:
        entry = {}
        for crit in CRITERIA:
            champ = {s: champions[id(pb), crit, s] for s in SHAPES}
            opt = max((q for q in champ.values() if q is not None),
                      key=lambda q, c=crit: (_rank(screened[pb, q], c),
                                             -list(pb.results).index(q)))
            d = describe(pb, opt, crit)
            d["screen"] = {**_stats(screened[pb, opt], crit), "seed": screen_seed}
            d["fresh"] = {**_stats(fresh[pb, opt], crit), "seed": fresh_seed}
            d["finalists"] = {s: [{"r_min": q[0], "v_max": q[1],
                                   "p_sweep": _stats(pb.results[q], crit)["p"],
                                   "p_screen": _stats(screened[pb, q], crit)["p"]}
                                  for q in shortlist[id(pb), crit, s]] for s in SHAPES}
            d["paired"] = {}
            for s, q in champ.items():
                if q is None or q == opt:
                    d["paired"][s] = None
                    continue
                diff = paired_difference(_outcomes(fresh[pb, opt], crit),
                                         _outcomes(fresh[pb, q], crit))
                lo, hi = diff["ci95"]
                verdict = "beats" if lo > 0 else "worse" if hi < 0 else "not distinguishable"
                d["paired"][s] = {"cell": describe(pb, q, crit),
                                  "fresh": {**_stats(fresh[pb, q], crit), "seed": fresh_seed},
                                  **diff, "verdict": verdict}
            entry[crit] = d
        out.append(entry)
    return out


def plateau(pb: Problem, criterion: str, opt: Point) -> list[Point]:
    """The orbits whose 95 % interval reaches the optimum's lower bound on the sweep's seeds
    (an overlap, not a test: the paired differences are the test)."""
    lo = pb.results[opt].criterion(criterion)[2][0]
    return [pt for pt, r in pb.results.items() if r.criterion(criterion)[2][1] >= lo]

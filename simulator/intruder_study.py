"""Beyond the paper: several intruders (issue 16). The Fig. 5 swarm (N = 12, alpha = 0.5)
against K = 1..4 intruders of each strategy (`agent.intruders`), over Gamma (eq. 2), under
both assignment rules (`perception.assignment`: "none", the paper's nearest-target rule, and
"nearer": leave an intruder to a perceived teammate nearer to it).

Every Gamma flies a committed Fig. 5 optimum under simulated pursuit (`FIG5_OPTIMA`, the
`best` orbit of docs/data/fig5_gamma0.5.json and fig5_gamma0.9.json), the one of the nearest
Gamma (`study_orbit`), with `reproduce.orbit_cell`'s arrival window and hold: every one of the K
intruders draws its own heading and arrival time in that window (`simulator.initial`), so they
come at O together. A decoy intruder is a pair of bodies (lead and follower): its K counts
pairs, so it flies 2K bodies (`bodies` in each cell). Strategy parameters are the defaults.

Each cell is scored per trial by `simulator.multi.simulate_multi` under both criteria: Definition
1 (a guardian captured that intruder) and eq. (6) (some guardian met it within rho_p at
||v_T - v_i|| <= v0, `MultiOutcome.aligned`): P(every body captured) and P(at least one), both
with Clopper-Pearson intervals, the mean fraction captured with Hoeffding's (`simulator.stats`);
the rule's effect is the paired difference nearer - none on the same seeds. Trial k of every
cell uses seed + k. `reference` re-runs K = 1 straight/none with the Fig. 5 sweeps' own seed and
trial count, which must give their committed P exactly. Results in docs/reproduction.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agent import __version__
from agent.config import Assignment, Scenario, load_scenario, with_overrides
from agent.errors import ConfigError
from agent.intruders import intruder_specs, strategy
from simulator.batch import align_speeds, trial_seeds
from simulator.reproduce import FIG_HOLD_S, orbit_cell
from simulator.stats import clopper_pearson, hoeffding_halfwidth, paired_difference
from simulator.sweep import execute

#: Gamma -> the Fig. 5 optimum (R_min [m], v_max [m/s]) under simulated pursuit, as stored in
#: docs/data/fig5_gamma<Gamma>.json (``best``; ``mosquito sweep fig5 --gamma G``: 20 x 20
#: grid, 1000 trials, seed 0, refined once; tests/test_reproduction_data.py checks them)
FIG5_OPTIMA: dict[float, tuple[float, float]] = {
    0.5: (0.0, 1.625), 0.9: (0.13157894736842105, 0.375)}
#: the seed and trials per cell of those sweeps (what `reference` re-runs)
FIG5_SEED, FIG5_TRIALS = 0, 1000
STUDY_KS = (1, 2, 3, 4)
STUDY_STRATEGIES = ("straight", "offset", "weave", "evasive", "decoy")
STUDY_GAMMAS = (0.3, 0.5, 0.9, 1.2)
STUDY_ASSIGNMENTS = ("none", "nearer")
#: trials per task: each task is one cell's slice of seeds
TASK_TRIALS = 200
SEED_RULE = "trial k of every cell uses seed + k (numpy default_rng), as `mosquito run --seed`"


def study_orbit(gamma: float) -> dict[str, float]:
    """The orbit Gamma flies: the `FIG5_OPTIMA` entry of the nearest Gamma (ties: the lower)."""
    src = min(FIG5_OPTIMA, key=lambda g: (abs(g - gamma), g))
    r_min, v_max = FIG5_OPTIMA[src]
    return {"gamma": float(gamma), "orbit_of_gamma": src, "r_min": r_min, "v_max": v_max}


def study_cell(base: Scenario, gamma: float, k: int, strategy_name: str, assignment: str,
               hold_s: float = FIG_HOLD_S) -> dict[str, Any]:
    """The overrides of one cell: Gamma, `orbit_cell` of its orbit (as `reproduce.fig5` builds
    it), K copies of the strategy's intruder table (default parameters) and the rule."""
    sc = with_overrides(base, {"intruder.gamma": float(gamma), "intruder.v_t": None})
    o = study_orbit(gamma)
    return {"intruder.gamma": float(gamma), "intruder.v_t": None,
            **orbit_cell(sc, o["r_min"], o["v_max"], hold_s),
            "intruder.count": int(k), "intruder.strategy": strategy_name,
            "intruder.params": {}, "perception.assignment": assignment}


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """One cell's seeds seed+start .. (picklable in and out): per trial and body, captured
    (Definition 1) and aligned (eq. 6 with v0)."""
    from simulator.multi import simulate_multi

    sc, v0 = task["scenario"], task["v0"]
    out = simulate_multi(sc, trial_seeds(task["seed"], task["count"], task["start"]), align=v0)
    return {"cell": task["cell"], "start": task["start"], "captured": np.asarray(out.captured),
            "aligned": np.asarray(out.aligned(v0)), "t_capture": np.asarray(out.t_capture)}


def run_study_cells(base: Scenario, cells: Sequence[Mapping[str, Any]], *, trials: int,
                    seed: int, workers: int | None = None, dask: str | None = None,
                    progress: bool | None = None, desc: str = "intruders"
                    ) -> list[dict[str, np.ndarray]]:
    """Each cell's (trials, bodies) `captured` and `aligned` arrays in seed order, and the
    `t_capture` of every body [s] (NaN: not captured)."""
    from agent.progress import bar

    scenarios = [with_overrides(base, c) for c in cells]
    tasks = [{"cell": c, "scenario": sc, "seed": seed, "start": s,
              "count": min(TASK_TRIALS, trials - s), "v0": align_speeds(sc)[0]}
             for c, sc in enumerate(scenarios) for s in range(0, trials, TASK_TRIALS)]
    tasks.sort(key=lambda t: -len(intruder_specs(t["scenario"])) * t["count"])  # longest first
    out: list[dict[str, np.ndarray]] = []
    for sc in scenarios:
        kb = len(intruder_specs(sc))
        out.append({"captured": np.zeros((trials, kb), dtype=bool),
                    "aligned": np.zeros((trials, kb), dtype=bool),
                    "t_capture": np.full((trials, kb), np.nan)})
    with bar(trials * len(cells), desc, "trial", enabled=progress) as b:
        for _task, res in execute(run_task, tasks, workers, dask):
            b.update(len(res["captured"]))
            sl = slice(res["start"], res["start"] + len(res["captured"]))
            for key in ("captured", "aligned", "t_capture"):
                out[res["cell"]][key][sl] = res[key]
    return out


def criterion_numbers(hit: np.ndarray) -> dict[str, Any]:
    """From (trials, bodies) bool: P(every body), P(at least one), both with 95 %
    Clopper-Pearson intervals, and the mean fraction with Hoeffding's 95 % interval."""
    n = hit.shape[0]
    every, some = hit.all(axis=1), hit.any(axis=1)
    frac = float(hit.mean()) if hit.size else float("nan")
    h = hoeffding_halfwidth(n)
    out: dict[str, Any] = {}
    for name, x in (("all", every), ("any", some)):
        k = int(np.count_nonzero(x))
        out.update({f"k_{name}": k, f"p_{name}": k / n,
                    f"ci95_{name}": list(clopper_pearson(k, n))})
    out.update({"mean_fraction": frac, "ci95_fraction": [max(0.0, frac - h), min(1.0, frac + h)]})
    return out


def _cell_record(key: tuple, ov: Mapping[str, Any], res: Mapping[str, np.ndarray]
                 ) -> dict[str, Any]:
    g, k, name, rule = key
    cap = res["captured"]
    t = res["t_capture"][cap]
    return {"gamma": g, "strategy": name, "k": k, "assignment": rule, "bodies": cap.shape[1],
            "n_trials": cap.shape[0], "capture": criterion_numbers(cap),
            "align": criterion_numbers(res["aligned"]),
            "mean_t_capture_s": round(float(t.mean()), 4) if t.size else None,
            "overrides": dict(ov)}


def _effects(keys: list[tuple], results: list[Mapping[str, np.ndarray]]) -> list[dict[str, Any]]:
    """nearer - none, paired on the common seeds, per (Gamma, K, strategy) with both rules."""
    by = dict(zip(keys, results, strict=True))
    out = []
    for g, k, name, rule in keys:
        if rule != "nearer" or (g, k, name, "none") not in by:
            continue
        a, b = by[g, k, name, "nearer"], by[g, k, name, "none"]
        rec: dict[str, Any] = {"gamma": g, "strategy": name, "k": k}
        for crit, arr in (("capture", "captured"), ("align", "aligned")):
            rec[crit] = {"all": paired_difference(a[arr].all(1), b[arr].all(1)),
                         "any": paired_difference(a[arr].any(1), b[arr].any(1)),
                         "mean_fraction": float(a[arr].mean() - b[arr].mean())}
        out.append(rec)
    return out


def reference(base: Scenario, gammas: Sequence[float], *, hold_s: float = FIG_HOLD_S,
              **run: Any) -> list[dict[str, Any]]:
    """K = 1 straight/none at each Gamma of `FIG5_OPTIMA` in `gammas`, with the Fig. 5 sweeps'
    seed and trials: its P_capture is their committed P at that orbit, bit for bit."""
    gs = [g for g in gammas if g in FIG5_OPTIMA]
    cells = [study_cell(base, g, 1, "straight", "none", hold_s) for g in gs]
    res = run_study_cells(base, cells, trials=FIG5_TRIALS, seed=FIG5_SEED,
                          desc="intruders reference", **run) if cells else []
    out = []
    for g, c, r in zip(gs, cells, res, strict=True):
        k = int(r["captured"].sum())
        out.append({"gamma": g, "r_min": c["swarm.r_min"], "v_max": c["swarm.v_max"],
                    "seed": FIG5_SEED, "trials": FIG5_TRIALS, "k_capture": k,
                    "p_capture": k / FIG5_TRIALS, "k_align": int(r["aligned"].sum())})
    return out


def _check(ks, strategies, gammas, assignments, trials, seed) -> None:
    if not (ks and strategies and gammas and assignments):
        raise ConfigError("the intruder study needs at least one K, strategy, Gamma and rule")
    if any(int(k) != k or k < 1 for k in ks):
        raise ConfigError(f"--ks {list(ks)}: every K must be a whole number >= 1")
    if any(not g > 0 for g in gammas):
        raise ConfigError(f"--gammas {list(gammas)}: every Gamma must be > 0")
    bad = [a for a in assignments if a not in {x.value for x in Assignment}]
    if bad:
        raise ConfigError(f"--assignments {bad}: use none or nearer")
    for name in strategies:
        strategy(name)  # ConfigError listing the installed ones
    if trials < 1 or seed < 0:
        raise ConfigError(f"--trials = {trials} must be >= 1 and --seed = {seed} >= 0")


def intruder_study(*, ks: Sequence[int] = STUDY_KS,
                   strategies: Sequence[str] = STUDY_STRATEGIES,
                   gammas: Sequence[float] = STUDY_GAMMAS,
                   assignments: Sequence[str] = STUDY_ASSIGNMENTS, trials: int = 400,
                   seed: int = 0, base: Scenario | None = None, hold_s: float = FIG_HOLD_S,
                   with_reference: bool = True, workers: int | None = None,
                   dask: str | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Every (Gamma, K, strategy, rule) cell, the rule's paired effect, and `reference`; a
    JSON-safe dict with the full configuration."""
    _check(ks, strategies, gammas, assignments, trials, seed)
    started = time.perf_counter()
    base = base or load_scenario("fig5")
    keys = [(float(g), int(k), s, a) for g in gammas for k in ks for s in strategies
            for a in assignments]
    cells = [study_cell(base, g, k, s, a, hold_s) for g, k, s, a in keys]
    run = {"workers": workers, "dask": dask, "progress": progress}
    res = run_study_cells(base, cells, trials=trials, seed=seed, **run)
    params = {s: dataclasses.asdict(intruder_specs(with_overrides(base, {
        "intruder.strategy": s, "intruder.params": {}}))[0].params) for s in strategies}
    ref = reference(base, gammas, hold_s=hold_s, **run) if with_reference else []
    v0, bound = align_speeds(base)
    elapsed = time.perf_counter() - started
    total = trials * len(cells) + FIG5_TRIALS * len(ref)
    return {"figure": "intruders", "alpha": base.alpha, "n_guardians": base.swarm.n,
            "ks": [int(k) for k in ks], "strategies": list(strategies),
            "gammas": [float(g) for g in gammas], "assignments": list(assignments),
            "orbits": [study_orbit(g) for g in gammas], "strategy_params": params,
            "cells": [_cell_record(k, c, r) for k, c, r in zip(keys, cells, res, strict=True)],
            "assignment_effect": _effects(keys, res), "reference": ref,
            "v0": v0, "v0_bound": bound, "capture_hold_s": hold_s,
            "orbit_source": "FIG5_OPTIMA: the Fig. 5 optimum under simulated pursuit (best in "
            "docs/data/fig5_gamma<G>.json) of the committed Gamma nearest the cell's",
            "k_note": "K: intruder.count, copies of one intruder table, each with its own "
            "draws; a decoy copy is a pair (lead, follower), so it has 2 K bodies; 'all' and "
            "'fraction' count bodies",
            "criteria": "capture: Definition 1 per body (simulated pursuit, hold "
            "capture_hold_s); align: some guardian's first encounter with the body within "
            "rho_p at ||v_T - v_i|| <= v0 (eq. 6); all / any: every body / at least one; "
            "ci95_all, ci95_any Clopper-Pearson, ci95_fraction Hoeffding",
            "effect_note": "assignment_effect: nearer - none on the same seeds "
            "(stats.paired_difference; mean_fraction: the plain difference)",
            "scenario": base.to_dict(), "seed": seed, "trials": trials, "seed_rule": SEED_RULE,
            "version": __version__, "elapsed_s": round(elapsed, 3),
            "trials_per_s": round(total / elapsed, 1) if elapsed > 0 else None}


# ---- the command line and the figure ---------------------------------------------------------


def summary(r: Mapping[str, Any]) -> str:
    """A few lines per Gamma: P(all) / P(any) under Definition 1 for each strategy and K."""
    lines = [f"intruders ({r['trials']} trials/cell, seed {r['seed']}, {r['elapsed_s']:.1f} s):"
             " P(all)/P(any), Definition 1"]
    for c in r["cells"]:
        lines.append(f"  Gamma {c['gamma']:g}  K {c['k']}  {c['strategy']:<9} "
                     f"{c['assignment']:<6}  {c['capture']['p_all']:.3f}/"
                     f"{c['capture']['p_any']:.3f}")
    for x in r["reference"]:
        lines.append(f"  reference K 1 straight none, Gamma {x['gamma']:g}: P_capture "
                     f"{x['p_capture']:.3f} ({x['k_capture']}/{x['trials']}, seed {x['seed']})")
    return "\n".join(lines)


def plot(r: Mapping[str, Any], path: str | Path) -> Path:
    """Per strategy (columns) and rule (rows): P(all) (solid) and P(any) (dotted) under
    Definition 1 against K, one colour per Gamma."""
    from agent.extras import require

    require("matplotlib", "plot").use("Agg")
    plt = require("matplotlib.pyplot", "plot")
    rules, strats = r["assignments"], r["strategies"]
    fig, axes = plt.subplots(len(rules), len(strats), figsize=(2.3 * len(strats),
                             2.2 * len(rules) + 0.5), dpi=80, sharex=True, sharey=True,
                             squeeze=False)
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, len(r["gammas"])))
    for i, rule in enumerate(rules):
        for j, name in enumerate(strats):
            ax = axes[i][j]
            for g, col in zip(r["gammas"], colours, strict=True):
                cs = sorted((c for c in r["cells"] if (c["gamma"], c["strategy"],
                             c["assignment"]) == (g, name, rule)), key=lambda c: c["k"])
                ks = [c["k"] for c in cs]
                ax.plot(ks, [c["capture"]["p_all"] for c in cs], "-o", color=col, ms=3,
                        lw=1.2, label=f"Γ = {g:g}")
                ax.plot(ks, [c["capture"]["p_any"] for c in cs], ":", color=col, lw=1.0)
            ax.set_ylim(-0.03, 1.03)
            ax.set_xticks(r["ks"])
            ax.tick_params(labelsize=7)
            ax.set_title(f"{name}, {rule}", fontsize=8)
            if i == len(rules) - 1:
                ax.set_xlabel("K (decoy: pairs)", fontsize=7.5)
            if j == 0:
                ax.set_ylabel("P", fontsize=7.5)
    axes[0][0].legend(fontsize=6, loc="center right")
    fig.suptitle(f"N = {r['n_guardians']} at the Fig. 5 optima, {r['trials']} trials/cell: "
                 "P(every intruder captured) solid, P(at least one) dotted (Definition 1)",
                 fontsize=8.5)
    from simulator.sweep_plot import save_figure

    return save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    """The handler of `mosquito sweep intruders`: study, write --out (or --json OUT) and --plot,
    print the summary (or, with a bare --json, the result)."""
    from simulator.sweep_report import parse_overrides

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers = {args.workers} must be at least 1")
    base = load_scenario(args.scenario, parse_overrides(args.overrides))
    pick = {k: v for k, v in (("ks", args.ks), ("strategies", args.strategies),
                              ("gammas", args.gammas), ("assignments", args.assignments))
            if v is not None}
    stdout = args.json_out is not None and str(args.json_out) == "-"
    out = Path(args.json_out) if args.json_out is not None and not stdout else args.out
    if args.out is not None and out != args.out:
        raise ConfigError(f"--out {args.out} and --json {args.json_out}: give one file")
    result = intruder_study(trials=args.trials, seed=args.seed, base=base, workers=args.workers,
                            dask=args.dask, progress=False if stdout else args.progress, **pick)
    result["options"] = {k: (str(v) if isinstance(v, Path) else v)
                         for k, v in vars(args).items() if k != "handler"}
    text = json.dumps(result, indent=1, allow_nan=False)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    if args.plot is not None:
        plot(result, args.plot)
    print(text if stdout else summary(result))
    return 0

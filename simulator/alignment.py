"""Beyond the paper: velocity alignment before detection (issue 17). The paper asks "how the
velocity alignment behavior between the guardians (which occurs before target detection) will
improve the probability of successful pursuit"; this map answers it for the Fig. 5 swarm (fig5
preset: N = 12, alpha = 0.5).

Every guardian adds F_align = K_align (vbar_i - v_i) to its swarming bracket (`agent.control.
align_force`, docs/theory.md): vbar_i is the mean velocity of the teammates it perceives within
rho_align (default rho_a). The map runs K_align (rows) against Gamma (eq. 2, columns). Each
Gamma flies the committed Fig. 5 optimum under simulated pursuit of the nearest Gamma
(`intruder_study.study_orbit`, `FIG5_OPTIMA`), with `reproduce.orbit_cell`'s arrival window and
hold, as `mosquito sweep fig5` builds the cell. Every cell is scored by both criteria of Section
III-C from the same trials (`run_cells(align=True)`): P_capture (Definition 1) and P_align (eq.
6), with 95 % Clopper-Pearson intervals, and the paired difference against K_align = 0 on the
common seeds (`stats.paired_difference`): trial k of every cell uses seed + k. With K_align > 0
no proof bounds a swarming guardian's energy (`batch.escape_rule` is None), so those trials run
to the horizon. Results in docs/reproduction.md.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agent import __version__, theory
from agent.config import Scenario, load_scenario, with_overrides
from agent.control import guardian_accel, law_params
from agent.errors import ConfigError
from simulator.batch import align_speeds, initial_trials, trial_seeds
from simulator.dynamics import initial_state, step
from simulator.initial import center_saturation
from simulator.intruder_study import study_orbit
from simulator.reproduce import FIG_HOLD_S, orbit_cell
from simulator.sensitivity import cell_numbers
from simulator.stats import paired_difference
from simulator.sweep import run_cells

ALIGN_GAINS = (0.0, 0.25, 0.5, 1.0, 2.0)
ALIGN_GAMMAS = (0.3, 0.5, 0.9, 1.2)
#: trials of `swarm_energy` per cell (the first seeds of the map's)
ENERGY_TRIALS = 100
SEED_RULE = "trial k of every cell uses seed + k (numpy default_rng), as `mosquito run --seed`"


def alignment_cell(base: Scenario, gamma: float, k_align: float,
                   rho_align: float | None = None, hold_s: float = FIG_HOLD_S
                   ) -> dict[str, Any]:
    """The overrides of one cell: Gamma, `orbit_cell` of its `study_orbit`, and F_align's gain
    K_align [1/s] and range rho_align [m] (None: rho_a)."""
    sc = with_overrides(base, {"intruder.gamma": float(gamma), "intruder.v_t": None})
    o = study_orbit(gamma)
    return {"intruder.gamma": float(gamma), "intruder.v_t": None,
            **orbit_cell(sc, o["r_min"], o["v_max"], hold_s),
            "gains.k_align": float(k_align), "gains.rho_align": rho_align}


def swarm_energy(sc: Scenario, seeds: np.ndarray) -> dict[str, float]:
    """The swarm before detection: every guardian swarming (lambda = 0, no intruder) from the
    cell's initial orbits up to the start of its arrival window t_in; the mean over guardians
    and trials of E = |v|^2 / 2 + U(|r|) (eq. 10, Remark 1's general potential) and of |v| at
    t_in, over their values at t = 0. F_center alone conserves E (Remark 1); F_align drains
    the part of the kinetic energy that is not shared with the perceived teammates."""
    veh, dt = sc.vehicle, sc.timing.dt
    p, u, k = law_params(sc), center_saturation(sc), sc.gains.k_center
    tr = initial_trials(sc, seeds)
    st = initial_state(tr.pos, tr.vel, veh, dt)
    n = tr.pos.shape[1]

    def energy(pos: np.ndarray, vel: np.ndarray) -> tuple[float, float]:
        speed = np.sqrt(np.sum(vel * vel, axis=-1))
        rho = np.sqrt(np.sum(pos * pos, axis=-1))
        pot = theory.potential_energy(rho, u_max=u, potential="general", k_center=k)
        return float(np.mean(0.5 * speed * speed + pot)), float(np.mean(speed))

    e0, s0 = energy(st.pos, st.vel)
    for _ in range(round(sc.intruder.arrival_window_s[0] / dt)):
        diff = st.pos[:, None, :, :] - st.pos[:, :, None, :]
        seen = np.sqrt(np.sum(diff * diff, axis=-1)) <= sc.sense_range  # as decide selects
        seen[:, np.arange(n), np.arange(n)] = False
        nb = (np.broadcast_to(st.pos[:, None], (*seen.shape, 2)),
              np.broadcast_to(st.vel[:, None], (*seen.shape, 2)), seen)
        st = step(st, guardian_accel(st.pos, st.vel, 0.0, None, None, *nb, p), veh, dt)
    e1, s1 = energy(st.pos, st.vel)
    return {"energy_ratio": e1 / e0, "speed_ratio": s1 / s0,
            "t_s": round(sc.intruder.arrival_window_s[0] / dt) * dt}


def _check(gains: Sequence[float], gammas: Sequence[float], trials: int, seed: int) -> None:
    if not gains or not gammas:
        raise ConfigError("the alignment map needs at least one K_align and one Gamma")
    if 0.0 not in gains:
        raise ConfigError(f"--gains {list(gains)}: include 0 (the paired differences are "
                          "against K_align = 0)")
    if any(not g >= 0 for g in gains):
        raise ConfigError(f"--gains {list(gains)}: every K_align must be >= 0")
    if any(not g > 0 for g in gammas):
        raise ConfigError(f"--gammas {list(gammas)}: every Gamma must be > 0")
    if trials < 2 or seed < 0:
        raise ConfigError(f"--trials = {trials} must be >= 2 and --seed = {seed} >= 0")


def alignment_map(*, gains: Sequence[float] = ALIGN_GAINS,
                  gammas: Sequence[float] = ALIGN_GAMMAS, rho_align: float | None = None,
                  trials: int = 500, seed: int = 0, base: Scenario | None = None,
                  hold_s: float = FIG_HOLD_S, **run: Any) -> dict[str, Any]:
    """P_capture and P_align over (K_align, Gamma), rows K_align, columns Gamma, and each
    cell minus the K_align = 0 cell of its Gamma, paired on the common seeds; a JSON-safe dict
    with the full configuration. run: `run_cells`' workers, dask, progress."""
    gains, gammas = [float(g) for g in gains], [float(g) for g in gammas]
    _check(gains, gammas, trials, seed)
    started = time.perf_counter()
    base = base or load_scenario("fig5")
    keys = [(i, j) for i in range(len(gains)) for j in range(len(gammas))]
    cells = [alignment_cell(base, gammas[j], gains[i], rho_align, hold_s) for i, j in keys]
    with_overrides(base, cells[0])  # a bad rho_align: ConfigError before any work
    results = run_cells(base, cells, trials=trials, seed=seed, align=True, desc="alignment",
                        **run)
    by = dict(zip(keys, results, strict=True))
    zero = gains.index(0.0)
    tables: dict[str, list[list[Any]]] = {}
    for (i, j), r in by.items():
        numbers = cell_numbers(r)
        ref = by[zero, j]
        numbers["diff_capture"] = paired_difference(r.captured, ref.captured)
        numbers["diff_align"] = paired_difference(r.aligned, ref.aligned)
        for key, value in numbers.items():
            tables.setdefault(key, [[None] * len(gammas) for _ in gains])[i][j] = value
    seeds = trial_seeds(seed, min(ENERGY_TRIALS, trials))
    for (i, j), c in zip(keys, cells, strict=True):
        for key, value in swarm_energy(with_overrides(base, c), seeds).items():
            tables.setdefault(key, [[None] * len(gammas) for _ in gains])[i][j] = value
    v0, bound = align_speeds(base)
    elapsed = time.perf_counter() - started
    rho = rho_align if rho_align is not None else base.perception.rho_a
    return {"figure": "alignment", "rows": "gains (k_align [1/s])", "gains": gains, "gamma": gammas,
            "rho_align": float(rho), "alpha": base.alpha, "n_guardians": base.swarm.n,
            "orbits": [study_orbit(g) for g in gammas], **tables,
            "cells": [{"row": i, "column": j, "overrides": c}
                      for (i, j), c in zip(keys, cells, strict=True)],
            "v0": v0, "v0_bound": bound, "capture_hold_s": hold_s,
            "law": "F_align = k_align (mean velocity of the teammates perceived within "
            "rho_align - v_i), times (1 - lambda_i): swarming only (agent.control.align_force)",
            "orbit_source": "FIG5_OPTIMA (simulator.intruder_study): the Fig. 5 optimum under "
            "simulated pursuit (best in docs/data/fig5_gamma<G>.json) of the committed Gamma "
            "nearest the cell's",
            "criteria": "p_capture: Definition 1 (simulated pursuit, hold capture_hold_s); "
            "p_align: some guardian's first encounter within rho_p at ||v_T - v_i|| <= v0 "
            "(eq. 6); diff_*: the cell minus k_align = 0 at its Gamma on the same seeds "
            "(stats.paired_difference)",
            "energy_note": "energy_ratio, speed_ratio: swarm_energy() on the first "
            f"{min(ENERGY_TRIALS, trials)} seeds: mean E = |v|^2/2 + U(|r|) and mean |v| of the "
            "guardians swarming alone up to t_s (the arrival window's start) over their t = 0 "
            "values",
            "scenario": base.to_dict(), "seed": seed, "trials": trials, "seed_rule": SEED_RULE,
            "version": __version__, "elapsed_s": round(elapsed, 3),
            "trials_per_s": round(len(cells) * trials / elapsed, 1) if elapsed > 0 else None}


# ---- the command line and the figure ---------------------------------------------------------


def summary(r: Mapping[str, Any]) -> str:
    """P_capture/P_align per cell and the paired difference of P_capture against K_align = 0."""
    lines = [f"alignment ({r['trials']} trials/cell, seed {r['seed']}, rho_align "
             f"{r['rho_align']:g} m, {r['elapsed_s']:.1f} s): P_capture/P_align, "
             "P_capture minus K_align = 0",
             "K_align  " + "  ".join(f"G={g:<22g}" for g in r["gamma"])]
    for i, k in enumerate(r["gains"]):
        cells = "  ".join(f"{r['p_capture'][i][j]:.3f}/{r['p_align'][i][j]:.3f} "
                          f"{r['diff_capture'][i][j]['difference']:+.3f}"
                          for j in range(len(r["gamma"])))
        lines.append(f"{k:>7g}  {cells}")
    return "\n".join(lines)


def plot(r: Mapping[str, Any], path: str | Path) -> Path:
    """P_capture (left) and P_align (right) against K_align, one line per Gamma, with the 95 %
    Clopper-Pearson intervals."""
    from agent.extras import require

    require("matplotlib", "plot").use("Agg")
    plt = require("matplotlib.pyplot", "plot")
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.2), dpi=80, sharex=True)
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, len(r["gamma"])))
    ks = np.asarray(r["gains"])
    for ax, (key, ci, title) in zip(axes, (("p_capture", "ci95_capture", "P_capture "
                                            "(Definition 1)"),
                                           ("p_align", "ci95_align", "P_align (eq. 6)")),
                                    strict=True):
        for j, (g, col) in enumerate(zip(r["gamma"], colours, strict=True)):
            p = np.array([row[j] for row in r[key]])
            lo = np.array([row[j][0] for row in r[ci]])
            hi = np.array([row[j][1] for row in r[ci]])
            ax.errorbar(ks, p, yerr=[p - lo, hi - p], fmt="-o", color=col, ms=3, lw=1.2,
                        capsize=2, label=f"Γ = {g:g}")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("K_align [1/s]", fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"N = {r['n_guardians']} at the Fig. 5 optima, rho_align = {r['rho_align']:g} "
                 f"m, {r['trials']} trials/cell, 95 % intervals", fontsize=9)
    from simulator.sweep_plot import save_figure

    return save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    """The handler of `mosquito sweep alignment`: the map, --json OUT ('-': stdout), --plot,
    and the summary."""
    from simulator.sweep_report import parse_overrides

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers = {args.workers} must be at least 1")
    base = load_scenario(args.scenario, parse_overrides(args.overrides))
    pick = {k: v for k, v in (("gains", args.gains), ("gammas", args.gammas)) if v is not None}
    stdout = args.json_out is not None and str(args.json_out) == "-"
    result = alignment_map(trials=args.trials, seed=args.seed, base=base,
                           rho_align=args.rho_align, workers=args.workers, dask=args.dask,
                           progress=False if stdout else args.progress, **pick)
    result["options"] = {k: (str(v) if isinstance(v, Path) else v)
                         for k, v in vars(args).items() if k != "handler"}
    text = json.dumps(result, indent=1, allow_nan=False)
    if args.json_out is not None and not stdout:
        out = Path(args.json_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    if args.plot is not None:
        plot(result, args.plot)
    print(text if stdout else summary(result))
    return 0

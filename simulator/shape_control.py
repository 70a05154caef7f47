"""Beyond the paper: orbit-shape control (issue 17). The ``shape`` swarming law (`agent.laws`)
flies the orbit of eq. (9) with a commanded shape (eps, omega) of eqs. (11)-(12); this module
measures how well it gets there and what it does to P_capture.

- `tracking`: the Fig. 5 swarm (N = 12, alpha = 0.5) commanded to each Gamma's Fig. 6 optimum
  (`sensitivity.FIG6_OPTIMA`), from rest at random positions in the disk of radius
  `swarm.ring_radius` and from the preset's Fig. 5 orbit formation (another shape), without and
  with collision avoidance (eq. 14, `AVOID`), no intruder. After `SETTLE_S` each guardian's
  R_min is its closest approach to O over `WINDOW_PERIODS` periods of the commanded orbit (on
  the integrator's own piecewise-parabolic path between ticks), v_max its speed there, mapped
  back to (eps, omega) by `agent.theory.eps_omega_from_orbit` as the orbit formation maps them.
- `capture`: P_capture (Definition 1) and P_align (eq. 6) of the Fig. 6 swarm at the Fig. 6
  optimum of a few (alpha, Gamma) cells (docs/data/fig6.json), flown on the ideal orbits with
  the paper's law (which must give the committed numbers, bit for bit: same cell, seeds and
  trials), with the ``shape`` law from those orbits, and with it from rest, with and without
  avoidance; paired differences on the same seeds. From rest the guardians reach their orbits
  nearly in phase (each falls from rest within about a second), so the intruder arrives
  `SETTLE_S` later over one period of the orbit rather than `orbit_cell`'s short window.

Trial k of every cell uses seed + k. Results in docs/reproduction.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agent import __version__, theory
from agent.config import Scenario, load_scenario, with_overrides
from agent.control import law_params
from agent.errors import ConfigError
from agent.shape_law import ShapeParams
from simulator.batch import _neighbours, initial_trials, integrate, trial_seeds
from simulator.dynamics import initial_state
from simulator.initial import center_saturation, orbit_parameters
from simulator.reproduce import FIG_HOLD_S, orbit_cell
from simulator.sensitivity import FIG6_OPTIMA
from simulator.stats import clopper_pearson, paired_difference

#: seconds a guardian gets to reach its orbit: before the measurement, before the intruder
SETTLE_S = 30.0
#: periods of the commanded orbit over which R_min is taken
WINDOW_PERIODS = 3.0
#: collision avoidance (eq. 14) where it is on: the Fig. 5 swarm's scale (u_max = 1 m/s^2,
#: rho_a = 1 m; the testbed's k_avoid = 3, rho_avoid = 2 m are for u_max = 6 and 5 vehicles)
AVOID = {"gains.k_avoid": 0.01, "gains.rho_avoid": 0.2}
STARTS = ("rest", "fig5")
TRACK_TRIALS = 20
#: (alpha, Gamma) of the P_capture comparison
CAPTURE_CELLS = ((0.5, 0.5), (0.5, 0.7), (0.5, 0.9), (0.2, 0.7), (0.8, 0.7))
#: the Fig. 6 sweep's seed and trials per cell (its optima's committed P)
FIG6_SEED, FIG6_TRIALS = 0, 200
CAPTURE_VARIANTS = ("ideal", "shape_orbit", "shape_rest", "shape_rest_avoid")
SEED_RULE = "trial k of every cell uses seed + k (numpy default_rng), as `mosquito run --seed`"


def shape_law(eps: float, omega: float) -> dict[str, Any]:
    """The overrides that fly the ``shape`` law toward (eps, omega)."""
    return {"swarm.law": "shape", "swarm.law_params": {"eps": float(eps),
                                                       "omega": float(omega)}}


def period(r_min: float, v_max: float, u: float) -> float:
    """A bound on one pericentre-to-pericentre period [s], as `initial.orbit_table` takes it."""
    return 4.0 * v_max / u + 2.0 * math.pi * max(r_min, 1e-6) / max(v_max, 1e-9)


def _closest(r0: np.ndarray, v0: np.ndarray, v1: np.ndarray, dt: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """The closest approach to O within a tick and the speed there [m, m/s]: the tick's path is
    r0 + v0 s + a s^2 / 2 with the constant a = (v1 - v0) / dt (`simulator.dynamics`' zero-order
    hold); s* minimizes |r0 + v0 s| on [0, dt] (its error is O(a dt^2))."""
    a = (v1 - v0) / dt
    vv = np.maximum(np.sum(v0 * v0, axis=-1), 1e-300)
    s = np.clip(-np.sum(r0 * v0, axis=-1) / vv, 0.0, dt)[..., None]
    r = r0 + v0 * s + 0.5 * a * s * s
    v = v0 + a * s
    return np.sqrt(np.sum(r * r, axis=-1)), np.sqrt(np.sum(v * v, axis=-1))


def track(scenario: Scenario, seeds: np.ndarray, settle_s: float, window_s: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """(R_min, v_max) of every guardian, (trials, N), over [settle_s, settle_s + window_s]: the
    swarm flies its law (with eq. 14 where gains.k_avoid > 0), no intruder."""
    p = law_params(scenario)
    tr = initial_trials(scenario, seeds)
    dt = scenario.timing.dt
    st = initial_state(tr.pos, tr.vel, scenario.vehicle, dt)
    size = len(seeds)
    far, still = np.full((size, 2), 1e9), np.zeros((size, 2))
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    r_min = np.full(tr.pos.shape[:2], np.inf)
    v_at = np.full(tr.pos.shape[:2], np.nan)
    start, end = int(round(settle_s / dt)), int(round((settle_s + window_s) / dt))
    for k in range(end):
        nb = (_neighbours(scenario, st.pos, st.vel, far, still, None) if p.k_avoid > 0
              else (None, None, None))
        r0, v0 = st.pos.copy(), st.vel.copy()
        st = integrate(scenario, p, st, nb, empty, None, None)
        if k >= start:
            d, s = _closest(r0, v0, st.vel, dt)
            closer = d < r_min
            r_min, v_at = np.where(closer, d, r_min), np.where(closer, s, v_at)
    return r_min, v_at


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"mean": None, "std": None, "median": None}
    return {"mean": float(x.mean()), "std": float(x.std()), "median": float(np.median(x))}


def tracking_cell(base: Scenario, gamma: float, start: str, avoid: bool, *, trials: int,
                  seed: int, settle_s: float = SETTLE_S) -> dict[str, Any]:
    """Commanded against achieved (eps, omega) of one (Gamma, start, avoidance) case."""
    eps, omega = FIG6_OPTIMA[gamma]
    ov: dict[str, Any] = {"intruder.gamma": float(gamma), "intruder.v_t": None,
                          **shape_law(eps, omega)}
    ov["swarm.formation"] = "random" if start == "rest" else "orbit"
    if avoid:
        ov.update(AVOID)
    sc = with_overrides(base, ov)
    u, pp = center_saturation(sc), sc.perception
    target = law_params(sc).law_args
    window = WINDOW_PERIODS * period(target.r_min, target.v_max, u)
    r_min, v_max = track(sc, trial_seeds(seed, trials), settle_s, window)
    e, o = theory.eps_omega_from_orbit(r_min, v_max, v_t=sc.v_t, u_max=u, rho_p=pp.rho_p,
                                       rho_a=pp.rho_a)
    rec: dict[str, Any] = {"gamma": float(gamma), "start": start, "avoid": bool(avoid),
                           "eps": eps, "omega": omega, "r_min": target.r_min,
                           "v_max": target.v_max, "window_s": round(window, 4),
                           "guardians": int(r_min.size), "eps_achieved": _stats(np.asarray(e)),
                           "omega_achieved": _stats(np.asarray(o)),
                           "r_min_achieved": _stats(r_min), "v_max_achieved": _stats(v_max),
                           "overrides": ov}
    if start == "fig5":
        r0, v0 = orbit_parameters(sc)
        e0, o0 = theory.eps_omega_from_orbit(r0, v0, v_t=sc.v_t, u_max=u, rho_p=pp.rho_p,
                                             rho_a=pp.rho_a)
        rec["start_orbit"] = {"r_min": r0, "v_max": v0, "eps": float(e0), "omega": float(o0)}
    return rec


def tracking(base: Scenario, *, gammas: Sequence[float], trials: int, seed: int,
             settle_s: float = SETTLE_S) -> list[dict[str, Any]]:
    return [tracking_cell(base, g, s, a, trials=trials, seed=seed, settle_s=settle_s)
            for g in gammas for s in STARTS for a in (False, True)]


# ---- P_capture -------------------------------------------------------------------------------


def fig6_optimum(fig6: Mapping[str, Any], alpha: float, gamma: float) -> dict[str, Any]:
    """The committed capture optimum of one (alpha, Gamma) cell of docs/data/fig6.json."""
    i, j = fig6["alpha"].index(alpha), fig6["gamma"].index(gamma)
    return fig6["optima"][i][j]["capture"]


def capture_cells(base: Scenario, alpha: float, gamma: float, opt: Mapping[str, Any],
                  settle_s: float = SETTLE_S) -> dict[str, dict[str, Any]]:
    """Each variant's overrides: the Fig. 6 sweep's cell (`reproduce.fig6`: orbit_cell, then
    rho_p = alpha rho_a and Gamma), then the law, the start and avoidance."""
    extra = {"perception.rho_p": alpha * base.perception.rho_a, "intruder.gamma": float(gamma),
             "intruder.v_t": None}
    sc = with_overrides(base, extra)
    ideal = {**orbit_cell(sc, opt["r_min"], opt["v_max"], FIG_HOLD_S), **extra}
    law = {**ideal, **shape_law(opt["eps"], opt["omega"])}
    lo = ideal["intruder.arrival_window_s"][0] + settle_s
    t_orbit = period(opt["r_min"], opt["v_max"], float(center_saturation(sc)))
    rest = {**law, "swarm.formation": "random",  # from rest the phases are nearly in step:
            "intruder.arrival_window_s": [round(lo, 6), round(lo + t_orbit, 6)],  # a period
            "timing.duration_s": base.timing.duration_s + settle_s + t_orbit}
    return {"ideal": ideal, "shape_orbit": law, "shape_rest": rest,
            "shape_rest_avoid": {**rest, **AVOID}}


def _distinct_physics(base: Scenario, ovs: Sequence[Mapping[str, Any]]) -> None:
    """`sweep.plan` batches cells whose `physics_key` agrees and flies them with the first one's
    law parameters; the shape law's targets depend on v_T (E0 of eq. 11), which that key leaves
    out: refuse two such cells with different intruder speeds."""
    from simulator.sweep import physics_key

    seen: dict[Scenario, float] = {}
    for ov in ovs:
        sc = with_overrides(base, ov)
        if sc.swarm.law != "shape":
            continue
        v = seen.setdefault(physics_key(sc), sc.v_t)
        if v != sc.v_t:
            raise ConfigError("two shape-law cells share their physics but not v_T: run them "
                              "apart")


def capture(base: Scenario, fig6: Mapping[str, Any], *, cells: Sequence[tuple[float, float]],
            trials: int, seed: int, workers: int | None = None, dask: str | None = None,
            progress: bool | None = None) -> list[dict[str, Any]]:
    """Both criteria of every variant of every cell, and shape - ideal paired on the seeds."""
    from simulator.sweep import run_cells

    keys, ovs = [], []
    for a, g in cells:
        for name, ov in capture_cells(base, a, g, fig6_optimum(fig6, a, g)).items():
            keys.append((a, g, name))
            ovs.append(ov)
    _distinct_physics(base, ovs)
    res = dict(zip(keys, run_cells(base, ovs, trials=trials, seed=seed, align=True,
                                   workers=workers, dask=dask, progress=progress,
                                   desc="shape"),
                   strict=True))
    out = []
    for a, g in cells:
        opt = fig6_optimum(fig6, a, g)
        rec: dict[str, Any] = {"alpha": a, "gamma": g, "eps": opt["eps"], "omega": opt["omega"],
                               "r_min": opt["r_min"], "v_max": opt["v_max"],
                               "committed": {"k": opt["k"], "n": opt["n"], "p": opt["p"]}}
        ideal = res[a, g, "ideal"]
        for name in CAPTURE_VARIANTS:
            r = res[a, g, name]
            rec[name] = {"k": r.k, "n": r.n, "p": r.p, "ci95": list(r.ci()),
                         "k_align": r.k_align, "p_align": r.p_align,
                         "ci95_align": list(clopper_pearson(r.k_align or 0, r.n))}
            if name != "ideal":
                rec[name]["minus_ideal"] = paired_difference(r.captured, ideal.captured)
                rec[name]["minus_ideal_align"] = paired_difference(r.aligned, ideal.aligned)
        out.append(rec)
    return out


def shape_study(*, base: Scenario | None = None, gammas: Sequence[float] = tuple(FIG6_OPTIMA),
                track_trials: int = TRACK_TRIALS, cells: Sequence[tuple[float, float]] =
                CAPTURE_CELLS, trials: int = FIG6_TRIALS, seed: int = FIG6_SEED,
                fig6: Mapping[str, Any] | None = None, workers: int | None = None,
                dask: str | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Both measurements as one JSON-safe dict with its full configuration."""
    bad = [g for g in gammas if g not in FIG6_OPTIMA]
    if bad:
        raise ConfigError(f"--gammas {bad}: the Gammas with a Fig. 6 optimum are "
                          f"{', '.join(map(str, FIG6_OPTIMA))}")
    if track_trials < 1 or trials < 1 or seed < 0:
        raise ConfigError("--track-trials and --trials must be >= 1, --seed >= 0")
    started = time.perf_counter()
    base = base or load_scenario("fig5")
    if fig6 is None:
        fig6 = json.loads((Path(__file__).resolve().parent.parent / "docs" / "data"
                           / "fig6.json").read_text())
    for a, g in cells:
        if a not in fig6["alpha"] or g not in fig6["gamma"]:
            raise ConfigError(f"(alpha, Gamma) = ({a}, {g}) is not a cell of fig6.json")
    tr = tracking(base, gammas=gammas, trials=track_trials, seed=seed)
    cap = capture(base, fig6, cells=cells, trials=trials, seed=seed, workers=workers,
                  dask=dask, progress=progress)
    elapsed = time.perf_counter() - started
    return {"figure": "shape", "n_guardians": base.swarm.n, "gammas": [float(g) for g in gammas],
            "tracking": tr, "capture": cap, "settle_s": SETTLE_S,
            "window_periods": WINDOW_PERIODS, "avoid": AVOID, "track_trials": track_trials,
            "law_defaults": {f.name: f.default for f in dataclasses.fields(ShapeParams)
                             if f.default is not dataclasses.MISSING},
            "tracking_note": "no intruder; rest: at rest, uniform in the disk of radius "
            "swarm.ring_radius; fig5: the preset's orbit formation (start_orbit); achieved: "
            "R_min = closest approach over window_s after settle_s, v_max the speed there, "
            "mapped by theory.eps_omega_from_orbit (saturated U, u_center)",
            "capture_note": "ideal: the Fig. 6 sweep's cell, paper law, on the ideal orbits "
            "(must equal committed); shape_orbit: the shape law from those orbits; shape_rest: "
            "from rest, intruder settle_s later, its arrival uniform over one period of the "
            "orbit; shape_rest_avoid: plus eq. (14) with avoid; "
            "minus_ideal: paired difference on the same seeds (stats.paired_difference)",
            "scenario": base.to_dict(), "seed": seed, "trials": trials, "seed_rule": SEED_RULE,
            "version": __version__, "elapsed_s": round(elapsed, 3)}


def summary(r: Mapping[str, Any]) -> str:
    lines = [f"shape ({r['elapsed_s']:.1f} s): commanded -> achieved eps, omega (mean)"]
    for c in r["tracking"]:
        lines.append(f"  Gamma {c['gamma']:g} {c['start']:<4} avoid {int(c['avoid'])}: "
                     f"({c['eps']:.3f}, {c['omega']:.2f}) -> "
                     f"({c['eps_achieved']['mean']:.3f}, {c['omega_achieved']['mean']:.3f})")
    for c in r["capture"]:
        lines.append(f"  alpha {c['alpha']:g} Gamma {c['gamma']:g}: P_capture " + ", ".join(
            f"{n} {c[n]['p']:.3f}" for n in CAPTURE_VARIANTS)
            + f" (committed {c['committed']['p']:.3f})")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """The handler of `mosquito sweep shape`."""
    from simulator.sweep_report import parse_overrides

    base = load_scenario(args.scenario, parse_overrides(args.overrides))
    pick = {"gammas": args.gammas} if args.gammas else {}
    result = shape_study(base=base, track_trials=args.track_trials, trials=args.trials,
                         seed=args.seed, workers=args.workers, dask=args.dask,
                         progress=args.progress, **pick)
    result["options"] = {k: (str(v) if isinstance(v, Path) else v)
                         for k, v in vars(args).items() if k != "handler"}
    text = json.dumps(result, indent=1, allow_nan=False)
    if args.json_out is not None and str(args.json_out) != "-":
        out = Path(args.json_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    print(text if str(args.json_out) == "-" else summary(result))
    return 0

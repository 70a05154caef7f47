"""The handler of `mosquito sweep fig5 | fig6 | testbed`: the paper's Monte Carlo results.

    mosquito sweep fig5 --gamma 0.9 [--grid 20] [--trials 1000] [--seed 0] [--workers W]
                        [--dask ADDRESS] [--json OUT] [--plot PNG]
    mosquito sweep fig6 [--alphas 0.2,0.5,0.8] [--gammas 0.3,0.6,0.9] [--trials 200] ...
    mosquito sweep testbed [--latency 0.17] [--trials 2000] ...
    mosquito sweep sensitivity [--what n|miss|both] [--search] [--trials 1000] ...
      (what to sweep: `simulator.sensitivity`)

The work is `simulator.reproduce` (what to sweep) and `simulator.sweep` (how: all local cores by
default, one process with --workers 1, a Dask cluster with --dask); `run` checks the arguments,
prints a summary, and writes the JSON and PNG. Bad arguments raise `ConfigError` (one line,
exit 2). The options are registered in `simulator.commands`.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from agent.errors import ConfigError, RunError


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """KEY=VALUE strings to dotted-key overrides; VALUE is TOML (5, 0.2, "x", [1, 2]) or none."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: write KEY=VALUE, e.g. --set gains.b=5")
        text = text.strip()
        if text.lower() in ("none", "null"):
            out[key.strip()] = None
            continue
        try:
            out[key.strip()] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = text
    return out


def _check(args: argparse.Namespace) -> None:
    if args.trials < 1:
        raise ConfigError(f"--trials = {args.trials} must be at least 1")
    if args.seed < 0:
        raise ConfigError(f"--seed = {args.seed} must be >= 0")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers = {args.workers} must be at least 1")
    if args.figure in ("fig5", "fig6"):
        if not (math.isfinite(args.hold) and args.hold > 0):
            raise ConfigError(f"--hold = {args.hold} must be a positive number of seconds")
        if args.refine < 0:
            raise ConfigError(f"--refine = {args.refine} must be >= 0 (0: the grid only)")
        if args.fresh_trials < 2:
            raise ConfigError(f"--fresh-trials = {args.fresh_trials} must be at least 2 (a "
                              "paired interval needs a spread)")
    if args.figure == "fig5":
        if not (math.isfinite(args.gamma) and args.gamma > 0):
            raise ConfigError(f"--gamma = {args.gamma} must be a positive number")
        if args.grid < 2:
            raise ConfigError(f"--grid = {args.grid} must be at least 2")
        for name in ("v_hi", "r_hi"):
            value = getattr(args, name)
            if value is not None and not value > 0:
                raise ConfigError(f"--{name.replace('_', '-')} = {value} must be positive")
    if args.figure == "fig6":
        for name in ("alphas", "gammas", "eps", "omegas"):
            if getattr(args, name) == []:
                raise ConfigError(f"--{name} is empty: give at least one value")
        if args.alphas and not all(0 < a < 1 for a in args.alphas):
            raise ConfigError(f"--alphas {args.alphas}: every alpha must be in (0, 1)")
        if args.omegas and not all(0 <= o <= 1 for o in args.omegas):
            raise ConfigError(f"--omegas {args.omegas}: every omega must be in [0, 1] (eq. 12)")
        if args.eps and not all(e > 0 for e in args.eps):
            raise ConfigError(f"--eps {args.eps}: every eps must be > 0 (eq. 11)")
    if args.figure == "testbed":
        if not args.latency >= 0:
            raise ConfigError(f"--latency = {args.latency} must be >= 0 [s]")
        if args.curve_trials < 1:
            raise ConfigError(f"--curve-trials = {args.curve_trials} must be at least 1")


def run(args: argparse.Namespace) -> int:
    """The handler: check, sweep, write `--json` and `--plot`, print the summary."""
    _check(args)
    from agent.config import load_scenario
    from simulator import reproduce, sweep_plot, testbed

    base = load_scenario(args.scenario, parse_overrides(args.overrides))
    kw = {"trials": args.trials, "seed": args.seed, "base": base, "workers": args.workers,
          "dask": args.dask, "progress": args.progress}
    try:
        if args.figure == "fig5":
            result = reproduce.fig5(args.gamma, grid=args.grid, v_hi=args.v_hi, r_hi=args.r_hi,
                                    hold_s=args.hold, refine=args.refine,
                                    fresh_trials=args.fresh_trials, **kw)
        elif args.figure == "fig6":
            extra = {k: getattr(args, n) for k, n in (("alphas", "alphas"), ("gammas", "gammas"),
                                                      ("eps", "eps"), ("omegas", "omegas"))
                     if getattr(args, n)}
            result = reproduce.fig6(hold_s=args.hold, vary=args.vary, refine=args.refine,
                                    fresh_trials=args.fresh_trials, **extra, **kw)
        elif args.figure == "sensitivity":
            from simulator import sensitivity

            extra = {k: getattr(args, n) for k, n in (("ns", "ns"), ("fractions", "miss"),
                                                      ("gammas", "gammas")) if getattr(args, n)}
            result = sensitivity.sensitivity(args.what, search=args.search, **extra, **kw)
        else:
            extra = {"latencies": args.latencies} if args.latencies else {}
            if args.b is not None:
                extra["b"] = args.b
            result = testbed.testbed(latency=args.latency, swarm_gamma=args.swarm_gamma,
                                       h_des=args.h_des, curve_trials=args.curve_trials,
                                       **extra, **kw)
    except (OSError, TimeoutError) as exc:
        where = f"the Dask scheduler at {args.dask}" if args.dask else "the worker processes"
        raise RunError(f"sweep {args.figure}: could not reach {where} ({exc})") from exc
    result["options"] = {k: (str(v) if isinstance(v, Path) else v)
                         for k, v in vars(args).items() if k != "handler"}
    result = _clean(result)
    if args.json_out is not None:
        text = json.dumps(result, indent=1, allow_nan=False)
        if str(args.json_out) == "-":
            print(text)
        else:
            args.json_out.parent.mkdir(parents=True, exist_ok=True)
            args.json_out.write_text(text + "\n")
    if args.plot is not None:
        getattr(sweep_plot, args.figure)(result, args.plot)
    if str(args.json_out) != "-":
        print(summary(result))
    return 0


def _paired_lines(best: dict[str, Any]) -> list[str]:
    out = []
    for shape, d in best["paired"].items():
        if d is None:
            if shape != best["shape"]:
                out.append(f"    minus the best {shape}: no {shape} orbit in the sweep")
            continue
        c = d["cell"]
        out.append(f"    minus the best {shape} (R_min = {c['r_min']:.3f}, v_max = "
                   f"{c['v_max']:.3f}): {d['difference']:+.4f} [{d['ci95'][0]:+.4f}, "
                   f"{d['ci95'][1]:+.4f}], paired on the confirmation seeds: {d['verdict']}")
    return out


def _clean(x: Any) -> Any:
    """JSON-safe: NaN and infinities become null, tuples lists, numpy scalars Python numbers."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def summary(result: dict[str, Any]) -> str:
    """A few lines for the terminal."""
    f = result["figure"]
    tail = f"({result['trials']} trials/cell, seed {result['seed']}, {result['elapsed_s']:.1f} s)"
    if f == "fig5":
        lines = [f"fig5 Gamma={result['gamma']:.3g} {tail}"]
        for name, key in (("P_capture", "best"), ("P_align", "best_align")):
            b, sc, fr = result[key], result[key]["screen"], result[key]["fresh"]
            lines.append(
                f"  {name} optimum R_min = {b['r_min']:.3f} m, v_max = {b['v_max']:.3f} m/s "
                f"(eps = {b['eps']:.3f}, omega = {b['omega']:.3f}: {b['shape']}): "
                f"{b['p']:.3f} on the sweep's seeds, {sc['p']:.3f} on screening seeds, "
                f"{fr['p']:.3f} [{fr['ci95'][0]:.3f}, {fr['ci95'][1]:.3f}] on {fr['n']} "
                "confirmation seeds")
            lines.extend(_paired_lines(b))
        return "\n".join(lines)
    if f == "fig6":
        lines = [f"fig6 {tail}",
                 "alpha  Gamma  P_capture (confirmed)  eps  omega  |  P_align (confirmed)  eps  "
                 "omega"]
        for i, a in enumerate(result["alpha"]):
            for j, g in enumerate(result["gamma"]):
                c, al = result["optima"][i][j]["capture"], result["optima"][i][j]["align"]
                lines.append(f"{a:5.2f}  {g:5.2f}  {c['p']:.3f} ({c['fresh']['p']:.3f})    "
                             f"{c['eps']:5.2f}  {c['omega']:4.2f}  |  {al['p']:.3f} "
                             f"({al['fresh']['p']:.3f})    {al['eps']:5.2f}  {al['omega']:4.2f}")
        return "\n".join(lines)
    if f == "sensitivity":
        from simulator import sensitivity

        return sensitivity.summary(result)
    s = result["swarm"]
    pe = "n/a" if s["p_given_encounter"] is None else f"{s['p_given_encounter']:.3f}"
    lines = [f"testbed latency {result['latency_s']} s: static threshold Gamma = "
             f"{result['static_threshold_gamma']} (closed form "
             f"{result['static_threshold_ideal_gamma']:.3f}; paper 1.78); swarming guardian at "
             f"Gamma {result['swarm_gamma']}: P_capture = {s['p']:.3f} [{s['ci95'][0]:.3f}, "
             f"{s['ci95'][1]:.3f}], given an encounter {pe} (paper 6/21 = 0.29) {tail}"]
    if "latency_models" in result:
        lm = result["latency_models"]
        lines.append(f"static threshold by latency model (dt {lm['dt']} / {lm['fine_dt']} s / "
                     "closed form): " + "; ".join(
                         f"{m['name']} {m['delay_s']}+{m['lag_s']} s: "
                         f"{m['static_threshold_gamma']} / {m['static_threshold_fine_dt_gamma']}"
                         f" / {m['closed_form_gamma']:.3f}" for m in lm["models"]))
        lines.append("pure delay by dt (ticks, effective delay: simulated / closed form): "
                     + "; ".join(f"{r['dt']} s ({r['delay_ticks']}, {r['effective_delay_s']:.3g}"
                                 f" s): {r['static_threshold_gamma']} / "
                                 f"{r['closed_form_gamma']:.3f}" for r in result["dt_table"]))
        for law in result["swarm_definitions"]["laws"]:
            cells = [f"{name} {c['k']}/{c['n']}" + ("" if c["p"] is None else
                                                   f" = {c['p']:.3f}") +
                     (" (consistent)" if c["consistent"] else "")
                     for name in ("all", "encounter", "aware", "aligned")
                     if (c := law[name]) is not None]
            lines.append(f"h_des {law['h_des']}: " + ", ".join(cells))
    return "\n".join(lines)

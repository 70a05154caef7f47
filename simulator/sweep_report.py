"""The handler of `mosquito sweep fig5 | fig6 | testbed`: the paper's Monte Carlo results.

    mosquito sweep fig5 --gamma 0.9 [--grid 20] [--trials 1000] [--seed 0] [--workers W]
                        [--dask ADDRESS] [--json OUT] [--plot PNG]
    mosquito sweep fig6 [--alphas 0.2,0.5,0.8] [--gammas 0.3,0.6,0.9] [--trials 200] ...
    mosquito sweep testbed [--latency 0.17] [--trials 2000] ...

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
    if args.figure in ("fig5", "fig6") and not (math.isfinite(args.hold) and args.hold > 0):
        raise ConfigError(f"--hold = {args.hold} must be a positive number of seconds")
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
                                    hold_s=args.hold, **kw)
        elif args.figure == "fig6":
            extra = {k: getattr(args, n) for k, n in (("alphas", "alphas"), ("gammas", "gammas"),
                                                      ("eps", "eps"), ("omegas", "omegas"))
                     if getattr(args, n)}
            result = reproduce.fig6(hold_s=args.hold, vary=args.vary, **extra, **kw)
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
        b = result["best"]
        return (f"fig5 Gamma={result['gamma']:.3g}: max P_capture = {b['p']:.3f} "
                f"[{b['ci95'][0]:.3f}, {b['ci95'][1]:.3f}] at R_min = {b['r_min']:.3f} m, "
                f"v_max = {b['v_max']:.3f} m/s (eps = {b['eps']:.3f}, omega = "
                f"{b['omega']:.3f}: {b['shape']}) {tail}")
    if f == "fig6":
        lines = [f"fig6 {tail}", "alpha  Gamma  P_opt  eps_opt  omega_opt"]
        for i, a in enumerate(result["alpha"]):
            for j, g in enumerate(result["gamma"]):
                lines.append(f"{a:5.2f}  {g:5.2f}  {result['p_capture'][i][j]:.3f}  "
                             f"{result['eps_opt'][i][j]:7.2f}  {result['omega_opt'][i][j]:9.2f}")
        return "\n".join(lines)
    s = result["swarm"]
    pe = "n/a" if s["p_given_encounter"] is None else f"{s['p_given_encounter']:.3f}"
    return (f"testbed latency {result['latency_s']} s: static threshold Gamma = "
            f"{result['static_threshold_gamma']} (closed form "
            f"{result['static_threshold_ideal_gamma']:.3f}; paper 1.78); swarming guardian at "
            f"Gamma {result['swarm_gamma']}: P_capture = {s['p']:.3f} [{s['ci95'][0]:.3f}, "
            f"{s['ci95'][1]:.3f}], given an encounter {pe} (paper 6/21 = 0.29) {tail}")

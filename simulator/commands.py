"""The simulator's subcommands: `run`, `world`, `param` and `sweep` (registration only).

Imports stay light (argparse) so `mosquito --help` is fast; each handler lives with its domain
code and is imported when the command runs: `simulator.launcher.run_command`,
`simulator.world.main`, `simulator.param.send_param`, `simulator.sweep_report.run`
(`sweep intruders`: `simulator.intruder_study.run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from agent.intruders import add_intruder_args
    from agent.progress import add_progress_args
    from agent.transport import add_transport_args
    from simulator.viewer import add_foxglove_arg

    p = sub.add_parser("run", help="run a simulated swarm: world + N agent processes",
                       description="Host a Zenoh router, start the world, the recorder (with "
                       "--record) and N guardian processes, run the scenario, print a summary "
                       "and tear everything down.")
    p.add_argument("--scenario", required=True, metavar="NAME_OR_FILE",
                   help="preset (fig5, static, testbed) or a scenario TOML file")
    p.add_argument("--agents", type=int, default=None, metavar="N",
                   help="number of guardians (sets swarm.n)")
    p.add_argument("--seed", type=int, default=None, metavar="K",
                   help="seed of the initial state and noise (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, metavar="T",
                   help="simulated seconds (sets timing.duration_s)")
    p.add_argument("--realtime", action="store_true",
                   help="wall-clock pace (default: lockstep, as fast as the agents answer)")
    add_intruder_args(p)
    p.add_argument("--record", type=Path, default=None, metavar="PATH",
                   help="record every sample to this MCAP file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_progress_args(p)
    p.add_argument("--swarm", default=None, help="swarm name (default: a fresh unique one)")
    p.add_argument("--port", type=int, default=None,
                   help="loopback port of the hosted router (default: a free one)")
    p.add_argument("--logs", type=Path, default=None, metavar="DIR",
                   help="keep the children's stdout/stderr in DIR")
    p.add_argument("--secure", action="store_true",
                   help="authenticated sessions and access-control rules (agent.security): "
                   "fresh credentials per process, generated from the scenario")
    p.add_argument("--credentials", type=Path, default=None, metavar="DIR",
                   help="an existing secure profile (mosquito credentials; implies --secure; "
                   "needed with --connect)")
    p.add_argument("--faults", type=Path, default=None, metavar="FILE",
                   help="faults TOML (agent.faults): drop, delay, partition, stall, kill, freeze")
    add_foxglove_arg(p)
    add_transport_args(p)
    p.set_defaults(handler=_run)

    p = sub.add_parser("param", help="change a live parameter of a running swarm (h_des, ...)",
                       description="Publish a live parameter and wait until every live agent "
                       "reports it applied. Value 'none' disables h_des (eq. 16).")
    p.add_argument("--swarm", required=True)
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the agents")
    p.add_argument("name", help="h_des, c, b, k_center, u_center, u_center_per_h, k_damp, "
                   "r_max, k_avoid or k_align")
    p.add_argument("value", help="a number, or none (h_des only)")
    add_transport_args(p)
    p.set_defaults(handler=_param)

    from simulator.__main__ import add_world_args

    p = sub.add_parser("world", help="the world process alone (python -m simulator)")
    add_world_args(p)
    p.set_defaults(handler=_world)
    _register_sweep(sub)


def _run(args: argparse.Namespace) -> int:
    from simulator.launcher import run_command

    return run_command(args)


def _param(args: argparse.Namespace) -> int:
    from simulator.param import send_param

    return send_param(args)


def _world(args: argparse.Namespace) -> int:
    from simulator.world import main

    return main(args)


def _sweep(args: argparse.Namespace) -> int:
    from simulator.sweep_report import run

    return run(args)


def _register_sweep(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep", help="Monte Carlo sweeps of the paper: Fig. 5, Fig. 6, the testbed (IV-C)",
        description="Reproduce the paper's numerical results with the batch engine "
        "(simulator/batch.py). Trial k of every cell uses seed + k, exactly as "
        "`mosquito run --seed` would; the same seed gives the same numbers on any number of "
        "workers.")
    sub = p.add_subparsers(dest="figure", metavar="FIGURE")
    sub.required = True
    f5 = sub.add_parser("fig5", help="P_capture over the orbit (R_min, v_max), Fig. 5 c/d")
    f5.add_argument("--gamma", type=float, required=True, help="Gamma of eq. (2), e.g. 0.5, 0.9")
    f5.add_argument("--grid", type=int, default=20, help="K x K orbits (default 20)")
    f5.add_argument("--v-hi", type=float, default=None,
                    help="largest v_max [m/s] (default 2.5 sqrt(u_max rho_a))")
    f5.add_argument("--r-hi", type=float, default=None,
                    help="largest R_min [m] (default 1.25 rho_a)")
    f5.add_argument("--hold", type=float, default=2.0,
                    help="capture_hold_s of Definition 1 in every cell [s] (default 2)")
    _optimum(f5, fresh=20000)
    _common(f5, trials=1000, scenario="fig5")
    f6 = sub.add_parser("fig6", help="optimal eps, omega and P_capture over (alpha, Gamma)")
    f6.add_argument("--alphas", type=_floats, default=None, help="comma list (0.2,...,0.8)")
    f6.add_argument("--gammas", type=_floats, default=None, help="comma list (0.3,...,1.1)")
    f6.add_argument("--eps", type=_floats, default=None, help="comma list of energies eps")
    f6.add_argument("--omegas", type=_floats, default=None, help="comma list of omega in [0,1]")
    f6.add_argument("--hold", type=float, default=2.0,
                    help="capture_hold_s of Definition 1 in every cell [s] (default 2)")
    f6.add_argument("--vary", choices=("rho_p", "rho_a"), default="rho_p",
                    help="what alpha changes: rho_p = alpha rho_a (default), or rho_a = rho_p / "
                    "alpha with c rho_a / u_max kept")
    _optimum(f6, fresh=1000)
    _common(f6, trials=200, scenario="fig5")
    tb = sub.add_parser("testbed", help="Section IV-C: static threshold vs latency, swarming P")
    tb.add_argument("--latency", type=float, default=0.17, help="actuation latency [s]")
    tb.add_argument("--latencies", type=_floats, default=None,
                    help="latencies of the curves [s] (default 0, 0.02, ..., 0.30)")
    tb.add_argument("--swarm-gamma", type=float, default=1.43, help="Gamma of the swarming case")
    tb.add_argument("--h-des", type=_opt_float, default=None,
                    help="h_des of eq. (16) for the swarming guardian; 'none' (default): no "
                    "F_angular, a radial oscillation")
    tb.add_argument("--b", type=float, default=None, help="pursuit damping b (default 5)")
    tb.add_argument("--curve-trials", type=int, default=400, help="trials per curve point")
    _common(tb, trials=2000, scenario="testbed")
    se = sub.add_parser("sensitivity", help="P_capture and P_align over N and over the miss "
                        "distance, against Gamma, at Fig. 6's optimal orbits")
    se.add_argument("--what", choices=("n", "miss", "both"), default="both",
                    help="the N map, the miss-distance map, or both (default)")
    se.add_argument("--ns", type=_floats, default=None,
                    help="comma list of guardian counts N (4,6,8,12,18,24,36,48)")
    se.add_argument("--miss", type=_floats, default=None,
                    help="comma list of d / (R_reach + rho_p) (0,0.2,...,1)")
    se.add_argument("--gammas", type=_floats, default=None,
                    help="comma subset of 0.3,0.5,0.7,0.9,1.1 (the Gammas with a Fig. 6 optimum)")
    se.add_argument("--search", action="store_true",
                    help="also the best orbit of a small eps x omega set (with each Gamma's "
                    "Fig. 6 optimum) per (N, Gamma)")
    _common(se, trials=1000, scenario="fig5")
    _register_intruders(sub)
    _register_alignment(sub)
    sh = sub.add_parser("shape", help="the shape law (beyond the paper): commanded vs achieved "
                        "orbit shape (eps, omega), P_capture against the ideal Fig. 6 orbits",
                        description="simulator/shape_control.py")
    sh.add_argument("--gammas", type=_floats, default=None,
                    help="comma subset of 0.3,0.5,0.7,0.9,1.1 (the tracked shapes)")
    sh.add_argument("--track-trials", type=int, default=20, help="trials per tracking case")
    _common(sh, trials=200, scenario="fig5")
    sh.set_defaults(handler=_shape)
    p.set_defaults(handler=_sweep)


def _shape(args: argparse.Namespace) -> int:
    from simulator.shape_control import run

    return run(args)


def _intruders(args: argparse.Namespace) -> int:
    from simulator.intruder_study import run

    return run(args)


def _register_intruders(sub: argparse._SubParsersAction) -> None:
    it = sub.add_parser("intruders", help="several intruders (beyond the paper): P(all), P(any) "
                        "and the fraction captured over K, strategy, Gamma and the rule",
                        description="The Fig. 5 swarm at the committed Fig. 5 optima against K "
                        "intruders of each strategy (simulator/intruder_study.py).")
    it.add_argument("--ks", type=_floats, default=None, help="comma list of K (1,2,3,4); a "
                    "decoy's K counts pairs")
    it.add_argument("--strategies", type=_names, default=None,
                    help="comma list of installed strategies (straight,offset,weave,evasive,"
                    "decoy)")
    it.add_argument("--gammas", type=_floats, default=None, help="comma list (0.3,0.5,0.9,1.2)")
    it.add_argument("--assignments", type=_names, default=None,
                    help="comma list of rules (none,nearer)")
    _common(it, trials=400, scenario="fig5")
    it.add_argument("--out", type=Path, default=None, metavar="JSON",
                    help="write the result (with its full configuration and seed) here")
    it.set_defaults(handler=_intruders)


def _alignment(args: argparse.Namespace) -> int:
    from simulator.alignment import run

    return run(args)


def _register_alignment(sub: argparse._SubParsersAction) -> None:
    al = sub.add_parser("alignment", help="velocity alignment before detection: P_capture and "
                        "P_align over (k_align, Gamma) at the Fig. 5 optima (beyond the paper)",
                        description="The Fig. 5 swarm with F_align = k_align (mean perceived "
                        "teammate velocity - v) while swarming (simulator/alignment.py).")
    al.add_argument("--gains", type=_floats, default=None,
                    help="comma list of k_align [1/s], with 0 (0,0.25,0.5,1,2)")
    al.add_argument("--gammas", type=_floats, default=None, help="comma list (0.3,0.5,0.9,1.2)")
    al.add_argument("--rho-align", type=float, default=None,
                    help="alignment range rho_align [m], 0 < rho_align <= rho_a (default rho_a)")
    _common(al, trials=500, scenario="fig5")
    al.set_defaults(handler=_alignment)


def _optimum(p: argparse.ArgumentParser, *, fresh: int) -> None:
    p.add_argument("--refine", type=int, default=1,
                   help="refinement levels around each optimum, half the spacing each (default 1;"
                   " 0: the grid only)")
    p.add_argument("--fresh-trials", type=int, default=fresh,
                   help=f"trials of the fresh re-estimates and paired comparisons ({fresh})")


def _common(p: argparse.ArgumentParser, *, trials: int, scenario: str) -> None:
    p.add_argument("--trials", type=int, default=trials, help=f"trials per cell ({trials})")
    p.add_argument("--seed", type=int, default=0, help="trial k uses seed + k (default 0)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run on this Dask scheduler (tcp://host:8786) instead of local cores")
    p.add_argument("--scenario", default=scenario, help=f"base preset or TOML file ({scenario})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. gains.b=5 (repeatable)")
    p.add_argument("--json", dest="json_out", type=Path, nargs="?", const=Path("-"),
                   default=None, metavar="OUT", help="write the result (with its full "
                   "configuration and seed) here; '-' or no OUT: print it")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG", help="draw the figure")
    from agent.progress import add_progress_args

    add_progress_args(p)


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        msg = f"{text!r} is not a comma-separated list of numbers"
        raise argparse.ArgumentTypeError(msg) from None


def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _opt_float(text: str) -> float | None:
    if text.lower() in ("none", "null", "off"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'none'") from None

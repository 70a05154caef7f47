"""The agent package's subcommands: `theory`, `agent`, `router`, `credentials` and `strategies`
(registration only).

Imports stay light (argparse) so `mosquito --help` is fast; each handler lives with its domain
code and is imported when the command runs: `agent.theory_report.run`, `agent.node.main`,
`agent.transport.serve_router`, `agent.security.credentials_command`, `agent.strategies_cmd.run`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    _register_theory(sub)
    from agent.__main__ import add_agent_args
    from agent.transport import add_transport_args

    p = sub.add_parser("agent", help="one guardian process alone (python -m agent)")
    add_agent_args(p)
    p.set_defaults(handler=_agent)

    p = sub.add_parser("router", help="host a Zenoh router for several machines",
                       description="A router-mode Zenoh session; every process of a swarm "
                       "connects to it with --connect tcp/HOST:PORT.")
    p.add_argument("--port", type=int, default=None,
                   help="loopback port to listen on when no --listen is given (default 7447)")
    add_transport_args(p)
    p.set_defaults(handler=_router)

    p = sub.add_parser("credentials", help="make a secure profile for several machines",
                       description="Per-process Zenoh credentials, the password dictionary and "
                       "the router's access-control rules of one swarm (agent.security), and "
                       "with --tls-host a test CA and router certificate (openssl). Start the "
                       "router with --zenoh-config DIR/router.json5, every other process with "
                       "--zenoh-config DIR/<user>.json5.")
    p.add_argument("--swarm", required=True)
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                   help="the number of agents is the scenario's swarm.n")
    p.add_argument("--agents", type=int, default=None, metavar="N",
                   help="number of guardians (overrides the scenario)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--tls-host", action="append", default=[], metavar="HOST",
                   help="the router's address or DNS name as clients dial it (repeatable): "
                   "makes a CA and a router certificate for tls/ endpoints")
    p.set_defaults(handler=_credentials)

    p = sub.add_parser("strategies", help="list the installed intruder strategies and swarming "
                       "laws", description="Every intruder strategy (group mosquito.intruders) "
                       "and swarming law (group mosquito.laws) installed: name, distribution, "
                       "entry point, summary and parameters (docs/strategies.md).")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(handler=_strategies)


def _theory(args: argparse.Namespace) -> int:
    from agent.theory_report import run

    return run(args)


def _agent(args: argparse.Namespace) -> int:
    from agent.node import main

    return main(args)


def _router(args: argparse.Namespace) -> int:
    from agent.transport import serve_router

    return serve_router(args)


def _credentials(args: argparse.Namespace) -> int:
    from agent.security import credentials_command

    return credentials_command(args)


def _strategies(args: argparse.Namespace) -> int:
    from agent.strategies_cmd import run

    return run(args)


def _register_theory(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "theory",
        help="capture conditions (Prop. 1, Cor. 1, Cor. 2) and region of Fig. 3",
        description=(
            "Classify a point of the (alpha, Gamma) plane of Fig. 3 and print the Gamma "
            "boundaries at its alpha: Prop. 1 (eq. 1, Gamma = 1), Cor. 2 (eq. 8) and Cor. 1 "
            "(eq. 7), and v0 / v_T of Prop. 2 (eq. 6). Give either --alpha and --gamma, or the "
            "physical parameters --u-max --rho-a --rho-p --v-t (alpha and Gamma by eq. 2). "
            "--plot draws Fig. 3."
        ),
    )
    nd = p.add_argument_group("nondimensional form (eq. 2)")
    nd.add_argument("--alpha", type=float, help="alpha = rho_p / rho_a, in (0, 1)")
    nd.add_argument("--gamma", type=float, help="Gamma = 2 u_max (rho_a + rho_p) / v_T^2, > 0")
    ph = p.add_argument_group("physical form")
    ph.add_argument("--u-max", dest="u_max", type=float, help="acceleration bound (A3) [m/s^2]")
    ph.add_argument("--rho-a", dest="rho_a", type=float, help="awareness range (A1) [m]")
    ph.add_argument("--rho-p", dest="rho_p", type=float, help="identity range (A2) [m]")
    ph.add_argument("--v-t", dest="v_t", type=float, help="intruder speed [m/s]")
    ph.add_argument("--c", type=float, default=None,
                    help="pursuit spring gain of eq. (5) [1/s^2]: also print the capture speed "
                    "bound sqrt(c (rho_a^2 - rho_p^2)) that holds for this gain (docs/theory.md)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--plot", metavar="PNG", type=Path,
                   help="draw Fig. 3 (regions R1, R2, R3 over alpha, Gamma) to this file; "
                   "marks the point if one is given")
    p.set_defaults(handler=_theory)

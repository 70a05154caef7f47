"""`mosquito run`, `router`, `param`, `world`, `agent` and `credentials`: the runtime's commands.

Imports here stay light (argparse only) so `mosquito --help` is fast; handlers import the rest.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from agent.transport import add_transport_args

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
    p.add_argument("--record", type=Path, default=None, metavar="PATH",
                   help="record every sample to this MCAP file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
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
    from logs.foxglove_live import add_foxglove_arg

    add_foxglove_arg(p)
    add_transport_args(p)
    p.set_defaults(handler=_run)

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

    p = sub.add_parser("router", help="host a Zenoh router for several machines",
                       description="A router-mode Zenoh session; every process of a swarm "
                       "connects to it with --connect tcp/HOST:PORT.")
    p.add_argument("--port", type=int, default=None,
                   help="loopback port to listen on when no --listen is given (default 7447)")
    add_transport_args(p)
    p.set_defaults(handler=_router)

    p = sub.add_parser("param", help="change a live parameter of a running swarm (h_des, ...)",
                       description="Publish a live parameter and wait until every live agent "
                       "reports it applied. Value 'none' disables h_des (eq. 16).")
    p.add_argument("--swarm", required=True)
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the agents")
    p.add_argument("name", help="h_des, c, b, k_center, u_center, u_center_per_h, k_damp, "
                   "r_max or k_avoid")
    p.add_argument("value", help="a number, or none (h_des only)")
    add_transport_args(p)
    p.set_defaults(handler=_param)

    from agent.__main__ import add_agent_args
    from simulator.__main__ import add_world_args

    p = sub.add_parser("world", help="the world process alone (python -m simulator)")
    add_world_args(p)
    p.set_defaults(handler=_world)
    p = sub.add_parser("agent", help="one guardian process alone (python -m agent)")
    add_agent_args(p)
    p.set_defaults(handler=_agent)


def _interrupt(*_args) -> None:
    raise KeyboardInterrupt  # SIGTERM tears down like Ctrl-C


def _run(args: argparse.Namespace) -> int:
    import signal

    from simulator.launcher import RunOptions, format_summary, run

    signal.signal(signal.SIGTERM, _interrupt)
    opts = RunOptions(scenario=args.scenario, agents=args.agents, seed=args.seed,
                      duration=args.duration, realtime=args.realtime, record=args.record,
                      swarm=args.swarm, port=args.port, connect=args.connect,
                      listen=args.listen, zenoh_config=args.zenoh_config, logs=args.logs,
                      foxglove=args.foxglove, secure=args.secure, credentials=args.credentials,
                      faults=args.faults)
    summary = run(opts)
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print(format_summary(summary), flush=True)
    return 130 if summary.get("interrupted") else 0


def _router(args: argparse.Namespace) -> int:
    import signal
    import threading

    from agent.transport import DEFAULT_ROUTER_PORT, make_config, open_session

    listen = args.listen or [f"tcp/127.0.0.1:{args.port or DEFAULT_ROUTER_PORT}"]
    session = open_session(make_config("router", args.connect, listen, args.zenoh_config))
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(f"mosquito router: listening on {', '.join(listen)}; Ctrl-C to stop", flush=True)
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0


def _credentials(args: argparse.Namespace) -> int:
    from agent import security
    from agent.config import load_scenario
    from agent.errors import ConfigError

    if args.agents is None and args.scenario is None:
        raise ConfigError("give --scenario (its swarm.n agents) or --agents N")
    n = args.agents
    if n is None:
        n = load_scenario(args.scenario).swarm.n
    tls = security.make_tls(args.out / "tls", args.tls_host) if args.tls_host else None
    prof = security.write_profile(args.out, args.swarm, n, tls)
    print(f"mosquito credentials: swarm {args.swarm}, {n} agents, in {args.out}\n"
          f"  router:  mosquito router --zenoh-config {prof.router} --listen "
          f"{'tls' if tls else 'tcp'}/0.0.0.0:7447\n"
          f"  agent i: python -m agent --id i --zenoh-config {args.out}/agent-i.json5 "
          "--connect ...\n"
          f"  others:  --zenoh-config {args.out}/<world|gs|recorder|viewer|operator|"
          "launcher>.json5", flush=True)
    return 0


def _param(args: argparse.Namespace) -> int:
    from simulator.param_cmd import send_param

    return send_param(args)


def _world(args: argparse.Namespace) -> int:
    from simulator.world import main

    return main(args)


def _agent(args: argparse.Namespace) -> int:
    from agent.node import main

    return main(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use the mosquito command")

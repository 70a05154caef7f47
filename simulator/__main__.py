"""`python -m simulator --swarm NAME --config S [--seed K] [--realtime] [--agents N]`: the world.

The same `main` backs `mosquito world`. It waits for the liveliness tokens of guardians
0..N-1, runs the scenario (lockstep unless `--realtime`), publishes `run_end` and prints the
summary as one JSON line. Transport flags: `--connect`, `--listen`, `--zenoh-config`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agent.cli import module_main


def add_world_args(parser: argparse.ArgumentParser) -> None:
    from agent.transport import add_transport_args

    parser.add_argument("--swarm", required=True, help="swarm name (isolates runs on a network)")
    parser.add_argument("--config", required=True, metavar="SCENARIO",
                        help="scenario TOML file or preset name (fig5, static, testbed)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the initial state and noise (default: the scenario's)")
    parser.add_argument("--agents", type=int, default=None, metavar="N",
                        help="number of guardians (overrides swarm.n)")
    parser.add_argument("--duration", type=float, default=None, metavar="T",
                        help="simulated seconds (overrides timing.duration_s)")
    parser.add_argument("--realtime", action="store_true",
                        help="wall-clock pace; use each agent's latest command (default: lockstep)")
    parser.add_argument("--start-timeout", type=float, default=None, metavar="S",
                        help="give up if the agents are not all up after S seconds")
    parser.add_argument("--faults", default=None, metavar="FILE",
                        help="faults TOML (agent.faults): partitions, frozen bodies, events")
    add_transport_args(parser)


def _run(args: argparse.Namespace) -> int:
    from simulator.world import main as world_main

    return world_main(args)


def main(argv: Sequence[str] | None = None) -> int:
    return module_main("python -m simulator", __doc__.split("\n")[0], add_world_args, _run,
                       "world", argv)


if __name__ == "__main__":
    sys.exit(main())

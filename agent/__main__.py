"""`python -m agent --id I --swarm NAME --config SCENARIO [--seed K]`: one guardian process.

The same `main` backs `mosquito agent`. Transport flags: `--connect` (the router), `--listen`,
`--zenoh-config` (see agent/transport.py).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agent.cli import module_main


def add_agent_args(parser: argparse.ArgumentParser) -> None:
    from agent.transport import add_transport_args

    parser.add_argument("--id", type=int, required=True, help="guardian id, 0..N-1")
    parser.add_argument("--swarm", required=True, help="swarm name (isolates runs on a network)")
    parser.add_argument("--config", required=True, metavar="SCENARIO",
                        help="scenario TOML file or preset name (fig5, static, testbed)")
    parser.add_argument("--seed", type=int, default=None,
                        help="accepted for symmetry with the world; an agent draws no numbers")
    parser.add_argument("--faults", default=None, metavar="FILE",
                        help="faults TOML (agent.faults): apply this agent's part of it")
    add_transport_args(parser)


def _run(args: argparse.Namespace) -> int:
    from agent.node import main as node_main

    return node_main(args)


def main(argv: Sequence[str] | None = None) -> int:
    return module_main("python -m agent", __doc__.split("\n")[0], add_agent_args, _run,
                       lambda args: f"agent {args.id}", argv)


if __name__ == "__main__":
    sys.exit(main())

"""The `mosquito` command line: one entry point, subcommands registered by each package.

Each package keeps its own subcommands in modules (`*_cmd.py`, `commands.py`) with a
`register(subparsers)` function, so the CLI is assembled here without this module knowing their
options. A subcommand's handler
takes the parsed `argparse.Namespace` and returns an exit code. Errors derived from
`MosquitoError` become one line on stderr and exit code 2; nothing else prints a traceback for a
user mistake.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from agent import __version__
from agent.errors import MosquitoError

#: packages whose `commands.register(subparsers)` adds subcommands, in help order
COMMAND_MODULES = (
    "agent.theory_cmd",  # theory
    "simulator.run_cmd",  # run, world, agent, router, param
    "simulator.sweep_cmd",  # sweep fig5 | fig6 | testbed
    "logs.commands",  # record, replay, verify, analyze, plot, info
    "logs.foxglove_cmd",  # export, animate
    "ground_station.commands",  # ground-station, fake-motive, fake-arduino, hil
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mosquito",
        description=(
            "Mosquito-inspired swarming for decentralized pursuit (Shishika & Paley): theory, "
            "simulated and flown swarms over Zenoh, MCAP logs, and the paper's figures."
        ),
    )
    parser.add_argument("--version", action="version", version=f"mosquito-swarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that package has no commands yet
                continue
            raise
        module.register(sub)
    return parser


def module_main(
    prog: str,
    description: str,
    add_args: Callable[[argparse.ArgumentParser], None],
    handler: Callable[[argparse.Namespace], int | None],
    label: str | Callable[[argparse.Namespace], str],
    argv: Sequence[str] | None = None,
) -> int:
    """A `python -m PACKAGE.MODULE` entry point under the same rule as `mosquito`: parse with
    `add_args`, run `handler(args)`; a MosquitoError becomes one line `LABEL: error: ...` on
    stderr and exit code 2."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_args(parser)
    args = parser.parse_args(argv)
    try:
        return int(handler(args) or 0)
    except MosquitoError as exc:
        name = label(args) if callable(label) else label
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except MosquitoError as exc:
        print(f"mosquito {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mosquito {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

# PYTHON_ARGCOMPLETE_OK (argcomplete's marker: `mosquito` completes its own arguments)
"""The `mosquito` command line: one entry point; each package registers its own subcommands.

Every package of the distribution has one `commands.py` whose `register(subparsers)` adds its
subcommands and points each at a handler in a domain module. They are found through the
`mosquito.commands` entry-point group (pyproject.toml), so this module imports no other package
of the project: a package whose code is not installed, or a plug-in distribution that adds
commands, is simply there or not. A handler takes the parsed `argparse.Namespace` and returns an
exit code; errors derived from `MosquitoError` become one line on stderr and exit code 2.

Shell completion (the `[shell]` extra; README, "Tab completion and progress bars"): when the
shell's completion function runs `mosquito` with $_ARGCOMPLETE set, argcomplete answers from the
parser and exits; it is imported only then, so a normal start (`mosquito --help`) does not pay
for it.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import EntryPoint, entry_points

from agent import __version__, lifeline
from agent.errors import MosquitoError

#: the entry-point group whose members are `register(subparsers)` functions
GROUP = "mosquito.commands"
#: help order of the built-in packages; other registrations follow by name
ORDER = ("agent", "simulator", "logs", "ground_station")


def _registrations() -> list[EntryPoint]:
    found = {ep.name: ep for ep in entry_points(group=GROUP)}
    if not found:
        raise MosquitoError(
            f"no '{GROUP}' entry points: mosquito-swarm is not installed in this Python "
            f"({sys.executable}); run `pip install -e .` in the source tree")
    rank = {name: i for i, name in enumerate(ORDER)}
    return sorted(found.values(), key=lambda ep: (rank.get(ep.name, len(ORDER)), ep.name))


def _load(ep: EntryPoint) -> Callable | None:
    """The register function, or None when the package it lives in is not installed."""
    try:
        return ep.load()
    except ModuleNotFoundError as exc:
        package = ep.module.split(".")[0]
        if exc.name is not None and exc.name.split(".")[0] == package:
            return None  # that package is absent: leave its commands out
        raise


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
    for ep in _registrations():
        register = _load(ep)
        if register is not None:
            register(sub)
    return parser


def _complete(parser: argparse.ArgumentParser) -> None:
    """Answer the shell's completion request and exit, if this is one and argcomplete is
    installed; otherwise return at once."""
    if "_ARGCOMPLETE" not in os.environ:
        return
    try:
        import argcomplete
    except ModuleNotFoundError:  # no [shell] extra: the shell just gets no candidates
        return
    argcomplete.autocomplete(parser)  # prints the candidates and exits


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
    lifeline.install()  # started by a supervisor: end with it (a no-op when started by hand)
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
    lifeline.install()
    try:
        parser = build_parser()
    except MosquitoError as exc:
        print(f"mosquito: error: {exc}", file=sys.stderr)
        return 2
    if argv is None:  # the real command line (a test's argv list is never a completion)
        _complete(parser)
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

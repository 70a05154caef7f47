"""Progress bars on stderr for long work (tqdm, an optional dependency of the `[plot]` extra).

One rule for every command: a bar shows only where a person is watching, i.e. when stderr is a
terminal, and never with `--json` (the output is for a program) or `--quiet`; `--progress`
forces it on (for a log file), `--no-progress` off. Without tqdm installed a bar that would have
shown is silently skipped (the work does not need it), unless it was forced with `--progress`,
where the user is told which extra to install.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def add_progress_args(p: argparse.ArgumentParser) -> None:
    """`--progress` / `--no-progress` into `args.progress` (True, False, or None: the rule of
    `wanted`, a bar only on a terminal and never with --json)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="progress bar on stderr even when it is not a terminal")
    g.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")


class _Null:
    """A bar that shows nothing (the subset of tqdm's interface the commands use)."""

    n = 0

    def update(self, n: int | float = 1) -> None:
        self.n += n

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def refresh(self) -> None:
        pass

    @staticmethod
    def write(s: str, file: Any = None) -> None:
        print(s, file=file or sys.stderr, flush=True)

    def close(self) -> None:
        pass

    def __enter__(self) -> _Null:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def wanted(enabled: bool | None = None, *, json: bool = False, quiet: bool = False) -> bool:
    """Whether a bar shows: `enabled` if given (--progress / --no-progress), else only on a
    terminal and never for JSON output or --quiet."""
    if enabled is not None:
        return bool(enabled)
    return not (json or quiet) and sys.stderr.isatty()


def bar(total: int | float | None, desc: str, unit: str = "it", *,
        enabled: bool | None = None, json: bool = False, quiet: bool = False,
        **kw: Any) -> Any:
    """A tqdm bar on stderr, or a silent stand-in (see `wanted`). Use as a context manager."""
    if not wanted(enabled, json=json, quiet=quiet):
        return _Null()
    try:
        import tqdm
    except ModuleNotFoundError:
        if enabled:
            from agent.extras import require

            require("tqdm", "plot")  # raises MissingExtraError naming the extra
        return _Null()
    return tqdm.tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
                     smoothing=0.1, **kw)

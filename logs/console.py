"""What the log commands print: results on stdout (a closed pipe ends quietly), warnings on
stderr."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable


def emit(text: str) -> None:
    """Print to stdout; a closed pipe (`mosquito info x | head`) ends quietly."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def warn(lines: Iterable[str]) -> None:
    """Print each line on stderr."""
    for line in lines:
        print(line, file=sys.stderr)

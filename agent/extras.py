"""Optional dependencies: a vehicle installs the agent alone, the rest comes with extras.

`pip install mosquito-swarm` brings what the agent, the world, the recorder and the ground
station need. Plots, progress bars, Foxglove, Dask and the test tools come with the extras
`[plot]`, `[foxglove]`, `[dask]`, `[test]` (or all of them, `[all]`); a command that needs one
imports it through `require`, which names the extra to install when it is missing.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from agent.errors import MissingExtraError


def require(module: str, extra: str) -> ModuleType:
    """Import `module`; if it is not installed, raise MissingExtraError naming `extra`."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        top = module.split(".")[0]
        if exc.name is None or exc.name.split(".")[0] != top:
            raise  # the module is there but something it imports is broken: show that
        raise MissingExtraError(
            f"this command needs {top}, which is not installed: "
            f"pip install 'mosquito-swarm[{extra}]'") from None

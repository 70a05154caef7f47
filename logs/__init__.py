"""MCAP logs of a swarm: record (`recorder`), read (`reader`, `run`), replay, verify, analyze,
plot, info, and the Foxglove views (`frames`, `foxglove`, `foxglove_export`, `foxglove_live`,
`animate`). `commands` registers their `mosquito` subcommands; docs/logs.md tells the story.

For notebooks and scripts (docs/api.md): `from logs import open_run, load_sweep`. The names
load on first use (PEP 562), so `import logs.recorder` and the pure modules load nothing more.
"""

#: the names `from logs import ...` gives
__all__ = ["RunData", "Sweep", "load_sweep", "open_run"]


def __getattr__(name: str):
    if name in ("open_run", "RunData"):
        from logs.api import RunData, open_run

        return {"open_run": open_run, "RunData": RunData}[name]
    if name in ("load_sweep", "Sweep"):
        from simulator.results import Sweep, load_sweep

        return {"load_sweep": load_sweep, "Sweep": Sweep}[name]
    raise AttributeError(f"module 'logs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])

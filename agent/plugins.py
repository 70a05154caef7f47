"""Plug-in points: entry-point groups whose objects the scenario names. Pure (the standard
library's importlib.metadata).

Two groups (docs/strategies.md): ``mosquito.intruders`` (`agent.intruders.IntruderStrategy`)
and ``mosquito.laws`` (`agent.laws.SwarmLaw`). The built-ins are registered under the same
groups in the project's pyproject.toml, and are also found without the project installed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from agent.errors import ConfigError
from agent.typed import build_dataclass


@dataclass(frozen=True)
class NoParams:
    """A strategy or law without parameters."""


@dataclass(frozen=True)
class Registered:
    """What an entry point of a plug-in group provided."""

    name: str
    obj: Any
    origin: str
    """the distribution that registered it ("mosquito-swarm" for the built-ins)"""
    value: str
    """the entry point's target, module:attribute"""


def load_group(group: str, kind: type, builtin: Mapping[str, Any]) -> dict[str, Registered]:
    """Everything installed under an entry-point group, plus the built-ins (also found when
    the project is not installed). An entry point that does not load, that is not a `kind`, or
    whose name differs from the object's, is refused with a ConfigError saying which and why."""
    from importlib.metadata import entry_points

    out = {name: Registered(name, obj, "mosquito-swarm", f"built-in {name}")
           for name, obj in builtin.items()}
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        dist = ep.dist.name if ep.dist is not None else "?"
        try:
            obj = ep.load()
        except Exception as exc:  # a broken plug-in: say which one, not a traceback
            raise ConfigError(f"the {group} plug-in {ep.name!r} ({ep.value}, from {dist}) "
                              f"does not load: {type(exc).__name__}: {exc}") from exc
        if not isinstance(obj, kind):
            raise ConfigError(f"the {group} plug-in {ep.name!r} ({ep.value}, from {dist}) is "
                              f"a {type(obj).__name__}, not an {kind.__name__}")
        if obj.name != ep.name:
            raise ConfigError(f"the {group} plug-in {ep.name!r} ({ep.value}, from {dist}) "
                              f"names itself {obj.name!r}: the two must agree")
        known = out.get(ep.name)
        if known is not None and known.obj is not obj:
            raise ConfigError(f"the {group} plug-in {ep.name!r} from {dist} ({ep.value}) "
                              f"clashes with {known.value} from {known.origin}: rename one")
        out[ep.name] = Registered(ep.name, obj, dist, ep.value)
    return out


def find(group: str, installed: Mapping[str, Registered], name: str, what: str) -> Any:
    """The object registered as `name`, or a ConfigError that lists those installed."""
    found = installed.get(name)
    if found is None:
        raise ConfigError(f"unknown {what} {name!r}: installed are "
                          f"{', '.join(sorted(installed))} (`mosquito strategies` lists them; "
                          f"a plug-in registers under the entry-point group {group!r})")
    return found.obj


def build_params(cls: type, raw: Mapping[str, Any], where: str) -> Any:
    """A strategy's (or law's) parameter dataclass from a TOML table, each value checked."""
    if not dataclasses.is_dataclass(cls):
        raise ConfigError(f"{where}: the parameters class {cls!r} is not a dataclass")
    return build_dataclass(cls, dict(raw), where)



def parameter_fields(cls: type) -> list[tuple[str, str, Any]]:
    """(name, type, default) of a parameter dataclass, for `mosquito strategies`."""
    out = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        out.append((f.name, f.type if isinstance(f.type, str) else f.type.__name__, default))
    return out

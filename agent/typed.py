"""The one typed loader: frozen dataclasses from TOML tables, every value checked. Pure.

Scenarios (`agent.config`), the ground station's vehicles file and the plug-ins' parameter
tables (`agent.plugins`) are all built by `build_dataclass`; a bad value is refused with a
`ConfigError` that names `where.field`, the value and what it must be.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, get_args, get_origin, get_type_hints

from agent.errors import ConfigError


def build_dataclass(cls: type, raw: Any, where: str) -> Any:
    """A frozen dataclass from a TOML table, every value type-checked (nested dataclasses,
    enums, optionals and tuples included). The one typed loader of the project: scenarios here,
    the ground station's vehicles file too. Raises ConfigError naming `where.field`."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"[{where}] must be a table, got {raw!r}")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - names)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(f'{where}.{k}' for k in unknown)}: "
            f"[{where}] allows {', '.join(sorted(names))}"
        )
    kwargs = {}
    for f in fields(cls):
        if f.name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"missing {where}.{f.name}")
            continue
        kwargs[f.name] = _coerce(f"{where}.{f.name}", hints[f.name], raw[f.name])
    return cls(**kwargs)


def _coerce(name: str, hint: Any, value: Any) -> Any:
    origin, args = get_origin(hint), get_args(hint)
    if args and type(None) in args:  # Optional[X]
        if value is None:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(name, inner[0], value)
    if dataclasses.is_dataclass(hint):
        return build_dataclass(hint, value, name)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        try:
            return hint(value)
        except ValueError:
            allowed = ", ".join(repr(m.value) for m in hint)
            raise ConfigError(f"{name} = {value!r} must be one of {allowed}") from None
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r} must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} = {value!r} must be an integer")
        return value
    if hint is float:
        if isinstance(value, str) and value.lower() in ("inf", "+inf", "infinity"):
            return math.inf
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name} = {value!r} must be a number")
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f"{name} = nan must be a number, not NaN")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r} must be a string")
        return value
    if origin is dict:  # a free table (strategy parameters): checked by its owner
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            raise ConfigError(f"{name} = {value!r} must be a table")
        return dict(value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name} = {value!r} must be a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{name}[{k}]", args[0], v) for k, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{name} = {value!r} must be a list of {len(args)} values")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_coerce(f"{name}[{k}]", a, v) for k, (a, v) in pairs)
    raise ConfigError(f"{name}: unsupported type {hint!r}")  # pragma: no cover

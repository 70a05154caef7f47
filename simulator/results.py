"""Sweep results as arrays: `load_sweep(path)` reads the JSON of `mosquito sweep fig5 | fig6 |
testbed | sensitivity | intruders` (docs/data holds the committed ones).

A `Sweep` holds the file's tables, each a set of numpy arrays over named axes, e.g. Fig. 5's
`map`: `p_capture[i, j]` at `r_min[i]`, `v_max[j]`. A null in the JSON (an infeasible orbit, the
grey region of Fig. 5; an h_des of "the scenario's own") is NaN; a confidence interval is a
trailing axis of 2 (low, high). Everything else in the file (the optima, scenario, seed, trial
count, version) is in `meta`, the file itself in `raw`. Pure (numpy, json); `to_pandas()` needs
the `[notebook]` extra.

It lives in `simulator`, beside the code that writes the format (`simulator.reproduce`,
`simulator.testbed`, `simulator.sensitivity`, `simulator.sweep_report`), so the format has one
owner and the simulator's own code can read it (`simulator` may not import `logs`); `logs`
re-exports it for notebooks.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from agent.errors import ConfigError
from agent.extras import require


class _Spec(NamedTuple):
    src: str
    """where the table is: "" for the top level, else a dotted path of dict keys"""
    axes: tuple[str, ...]
    rows: bool = False
    """src is a list of records, and the axis is one field of each"""
    rename: dict[str, str] = {}
    """names of the file -> names in the table"""


#: the tables of each figure, in order (the first is the default of `to_pandas`)
TABLES: dict[str, dict[str, _Spec]] = {
    "fig5": {"map": _Spec("", ("r_min", "v_max"))},
    "fig6": {"optima": _Spec("", ("alpha", "gamma")),
             "maps": _Spec("", ("alpha", "gamma", "eps", "omega"),
                           rename={"maps": "p_capture", "maps_align": "p_align"}),
             "regions": _Spec("regions", ("alpha",))},
    "intruders": {"cells": _Spec("cells", ("gamma", "strategy", "k", "assignment"), rows=True),
                  "effect": _Spec("assignment_effect", ("gamma", "strategy", "k"), rows=True)},
    "sensitivity": {"n": _Spec("n_map", ("n_guardians", "gamma")),
                    "miss": _Spec("miss_map", ("miss_fraction", "gamma"))},
    "testbed": {"curve": _Spec("curve", ("latency_s",)),
                "h_des": _Spec("h_des_sensitivity", ("h_des",)),
                "dt": _Spec("dt_table", ("dt",), rows=True),
                "latency_models": _Spec("latency_models.models", ("model",), rows=True,
                                        rename={"name": "model"}),
                "swarm_definitions": _Spec("swarm_definitions.laws", ("h_des",), rows=True)},
}


@dataclass
class Table:
    """Arrays over named axes: `values[name].shape` is the axes' lengths, plus (2,) for an
    interval. `table.name` reads an axis or a value."""

    name: str
    axes: dict[str, np.ndarray]
    values: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    """what else the table's part of the file holds (lists of records, scalars)"""

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_") or name in ("name", "axes", "values", "meta"):
            raise AttributeError(name)
        return self[name]

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.axes:
            return self.axes[name]
        if name in self.values:
            return self.values[name]
        raise KeyError(f"table {self.name!r} has no {name!r}: axes {list(self.axes)}, values "
                       f"{list(self.values)}")

    def __dir__(self) -> list[str]:
        return sorted({*super().__dir__(), *self.axes, *self.values})

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.size for a in self.axes.values())

    def to_pandas(self):
        """A tidy `pandas.DataFrame`: one row per cell, a column per axis and per value (an
        interval as name_low and name_high)."""
        pd = require("pandas", "notebook")
        cols = {n: g.ravel() for n, g in zip(
            self.axes, np.meshgrid(*self.axes.values(), indexing="ij"), strict=True)}
        for name, v in self.values.items():
            if v.ndim == len(self.axes):
                cols[name] = v.ravel()
            else:
                cols[name + "_low"], cols[name + "_high"] = v[..., 0].ravel(), v[..., 1].ravel()
        return pd.DataFrame(cols)


@dataclass
class Sweep:
    """A sweep result: `figure`, its `tables` (also `sweep.<table>` and `sweep[table]`),
    `meta` (the file's other top-level entries) and `raw` (the file as loaded)."""

    figure: str
    tables: dict[str, Table]
    meta: dict[str, Any]
    raw: dict[str, Any] = field(repr=False)
    path: Path | None = None

    def __getattr__(self, name: str) -> Table:
        if name.startswith("_") or name in ("figure", "tables", "meta", "raw", "path"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(str(exc)) from None

    def __getitem__(self, name: str) -> Table:
        if name not in self.tables:
            raise KeyError(f"{self.figure} has no table {name!r}: {list(self.tables)}")
        return self.tables[name]

    def __dir__(self) -> list[str]:
        return sorted({*super().__dir__(), *self.tables})

    def to_pandas(self, table: str | None = None):
        """The tidy frame of one table (default: the first, e.g. Fig. 5's map)."""
        return self[table or next(iter(self.tables))].to_pandas()


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep's JSON file; ConfigError if it is not one."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not JSON ({exc}); give a file `mosquito sweep ... --json` "
                          "wrote") from None
    sweep = from_dict(raw, where=str(path))
    sweep.path = path
    return sweep


def from_dict(raw: Any, where: str = "the sweep") -> Sweep:
    """A `Sweep` of an already loaded result (what `simulator.reproduce.fig5` and the others
    return)."""
    figure = raw.get("figure") if isinstance(raw, dict) else None
    if figure not in TABLES:
        raise ConfigError(f"{where}: not a sweep result of {', '.join(TABLES)} "
                          f"(its figure is {figure!r})")
    tables, used = {}, set()
    for name, spec in TABLES[figure].items():
        src = _find(raw, spec.src)
        if src is None:
            continue  # e.g. `sweep sensitivity --what n` has no miss map
        if spec.rows:
            tables[name], taken = _rows_table(name, src, spec), set()
            parent, _, last = spec.src.rpartition(".")
            if parent:  # what the records' dict holds besides them
                tables[name].meta = {k: v for k, v in _find(raw, parent).items() if k != last}
        else:
            tables[name], taken = _table(name, src, spec, raw)
        # a table at the top level takes its entries; one below it, its whole entry
        used.update({*spec.axes, *taken} if not spec.src else {spec.src.split(".")[0]})
    return Sweep(figure, tables, {k: v for k, v in raw.items() if k not in used}, raw)


def _find(raw: dict, dotted: str) -> Any:
    node: Any = raw
    for key in dotted.split(".") if dotted else ():
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def _table(name: str, src: dict, spec: _Spec, top: dict) -> tuple[Table, set[str]]:
    """The arrays of `src` shaped like its axes (looked up in src, then at the top level), and
    the keys of src they came from."""
    axes = {a: _axis(src[a] if a in src else top[a]) for a in spec.axes}
    shape = tuple(a.size for a in axes.values())
    values, meta, taken = {}, {}, set()
    for key, value in src.items():
        if key in axes:
            continue
        flat = _flatten(key, value) if len(shape) == 1 else {key: value}
        kept = {k: a for k, v in flat.items() if (a := _array(v, shape)) is not None}
        values.update({spec.rename.get(k, k): a for k, a in kept.items()})
        if kept:
            taken.add(key)
        elif src is not top:
            meta[key] = value
    return Table(name, axes, values, meta), taken


def _rows_table(name: str, rows: list, spec: _Spec) -> Table:
    """A table of records: the axes are fields of each, the other fields its values. With
    several axes the records must cover their grid exactly once (the intruder study's cells:
    Gamma x strategy x K x rule); the values are then arrays over that grid."""
    rows = [r for r in rows if isinstance(r, dict)]
    columns: dict[str, list] = {}
    for key in dict.fromkeys(k for r in rows for k in r):
        columns.update(_flatten(spec.rename.get(key, key), [r.get(key) for r in rows]))
    if len(spec.axes) == 1:
        axes = {spec.axes[0]: _axis(columns.pop(spec.axes[0]))}
        values = {k: a for k, v in columns.items() if (a := _array(v, (len(rows),))) is not None}
        return Table(name, axes, values)
    nested = [k for k, v in columns.items() if _records(v, len(v))]
    while nested:  # records within records (the rule's effect: capture.all.difference)
        for k in nested:
            columns.update(_flatten(k, columns.pop(k)))
        nested = [k for k, v in columns.items() if _records(v, len(v))]
    keys = [columns.pop(a) for a in spec.axes]
    levels = [list(dict.fromkeys(k)) for k in keys]
    shape = tuple(len(lv) for lv in levels)
    index = tuple(np.array([lv.index(x) for x in k]) for lv, k in zip(levels, keys, strict=True))
    flat = np.ravel_multi_index(index, shape)
    if len(rows) != int(np.prod(shape)) or np.unique(flat).size != len(rows):
        raise ConfigError(f"table {name!r}: its {len(rows)} records do not cover the grid of "
                          f"{' x '.join(spec.axes)} ({' x '.join(map(str, shape))}) once each")
    axes = {a: _axis(lv) for a, lv in zip(spec.axes, levels, strict=True)}
    values = {}
    for k, v in columns.items():
        a = _array(v, (len(rows),))
        if a is None:
            continue
        grid = np.full((*shape, *a.shape[1:]), np.nan)
        grid.reshape(-1, *a.shape[1:])[flat] = a
        values[k] = grid
    return Table(name, axes, values)


def _records(value: Any, n: int) -> bool:
    return isinstance(value, list) and len(value) == n and all(
        isinstance(v, dict) or v is None for v in value) and any(isinstance(v, dict)
                                                                 for v in value)


def _flatten(key: str, value: list) -> dict[str, list]:
    """A list of records (dicts) as one list per field, `key_field`; one level only."""
    if not isinstance(value, list) or not _records(value, len(value)):
        return {key: value}
    fields = dict.fromkeys(f for v in value if isinstance(v, dict) for f in v)
    return {f"{key}_{f}": [v.get(f) if isinstance(v, dict) else None for v in value]
            for f in fields}


def _axis(value: Sequence) -> np.ndarray:
    a = np.array(value)
    return np.array(value, dtype=float) if a.dtype == object else a


def _array(value: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """`value` as an array of `shape` (or `shape` + (2,), an interval), null as NaN; None if
    it is not one (text, records, another shape)."""
    if not isinstance(value, list):
        return None
    try:
        a = np.array(value)
        if a.dtype == object:
            a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if a.dtype.kind not in "biuf":
        return None
    n = len(shape)
    return a if a.shape[:n] == shape and a.shape[n:] in ((), (2,)) else None

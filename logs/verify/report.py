"""Mismatch records of `logs.verify` and the report's text.

Values are compared as float64 bits (`_feq`, `_same`); each difference becomes one record
(`_mismatch`: kind, key, tick, field, recorded, recomputed); `format_report` is what
`mosquito verify` prints without `--json`.
"""

from __future__ import annotations

import math
import struct
from typing import Any


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _feq(a: float, b: float) -> bool:
    """The same float64 bits (for finite floats: equal, and 0.0 is not -0.0)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


def _same(a: Any, b: Any) -> bool:
    """Equal, floats by their bits (in lists, tuples and maps too)."""
    if isinstance(a, float) or isinstance(b, float):
        return (isinstance(a, float) and isinstance(b, float) and _bits(a) == _bits(b))
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


def _mismatch(kind: str, key: str, tick: int, fld: str, recorded: Any, recomputed: Any,
              inputs: tuple = (), deps: frozenset = frozenset()) -> dict:
    out = {"kind": kind, "key": key, "tick": tick, "field": fld, "recorded": recorded,
           "recomputed": recomputed}
    if inputs:
        out["inputs"] = [list(i) for i in inputs]
    if deps:
        out["_deps"] = deps  # what it was computed from (attribution; not printed)
    return out


def _json_safe(x: Any) -> Any:
    if isinstance(x, tuple | list | set | frozenset):
        return [_json_safe(v) for v in x]
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    return x


def _compare_event(out: list, key: str, e, tick: int, t: float | None, data: dict,
                   strict: bool = True) -> None:
    """An event against the one recomputed (tick, t, data; `strict`: no other data keys)."""
    if e.tick != tick:
        out.append(_mismatch("event", key, tick, "tick", e.tick, tick))
    if t is not None and not _same(e.t, t):
        out.append(_mismatch("event", key, tick, "t", e.t, t))
    keys = set(data) | (set(e.data) if strict else set())
    for name in sorted(keys):
        if name not in e.data or name not in data or not _same(e.data[name], data[name]):
            out.append(_mismatch("event", key, tick, f"data.{name}",
                                 _json_safe(e.data.get(name)), _json_safe(data.get(name))))


def format_report(r: dict[str, Any]) -> str:
    world = f"checked, {r.get('poses_reintegrated', 0)} re-integrated"
    lines = [f"verify {r['path']} ({r['mode'] or 'unknown mode'}, {r['agents']} agents)",
             f"  commands: {r['commands_checked']} re-executed, {r['command_mismatches']} "
             f"mismatches, {r['commands_unverifiable']} with inputs missing from the log",
             f"  statuses: {r['statuses_checked']} checked, {r['status_mismatches']} mismatches",
             f"  poses:    {r['poses_checked']} {world}, {r['pose_mismatches']} mismatches",
             f"  clocks:   {r['clocks_checked']} checked, {r['clock_mismatches']} mismatches",
             f"  events:   {r['events_checked']} checked, {r['event_mismatches']} mismatches"]
    affected = r.get("commands_affected_by_pose_mismatches", 0) + r.get(
        "statuses_affected_by_pose_mismatches", 0)
    if affected:
        lines.append(f"  ({affected} command and status mismatches follow from those poses or "
                     "clocks: computed from them)")
    for m in r["mismatches"]:
        lines.append(f"  MISMATCH {m['kind']} {m['key']} tick {m['tick']} {m['field']}: "
                     f"recorded {_short(m['recorded'])} recomputed {_short(m['recomputed'])}")
    if len(r["mismatches"]) < sum(r["mismatched_fields"].values()):
        lines.append("  mismatched fields: " + ", ".join(
            f"{k} x{v}" for k, v in r["mismatched_fields"].items()))
    lines.append("OK: bit for bit" if r["ok"] else "FAILED")
    return "\n".join(lines)


def _short(x: Any) -> str:
    if isinstance(x, float):
        return repr(x) if math.isfinite(x) else str(x)
    text = repr(x)
    return text if len(text) <= 120 else text[:117] + "..."

"""Reading recorded runs back for tests that compare them (commands, events, counts per key)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from agent.messages import Event, decode
from logs.reader import open_log


def commands(path: Path) -> dict[tuple[int, int], dict]:
    """(guardian, tick) -> the recorded command's fields without the wall-clock stamp."""
    out = {}
    for _topic, _args, msg in open_log(path).wire_messages(("cmd",)):
        c = decode("cmd", msg.data)
        d = dict(c.__dict__)
        d.pop("stamp")
        out[(c.id, c.tick)] = d
    return out


def events(path: Path, kind: str | None = None) -> list[Event]:
    out = []
    for _topic, _args, msg in open_log(path).wire_messages(("event",)):
        ev = decode("event", msg.data)
        if kind is None or ev.kind == kind:
            out.append(ev)
    return out


def poses(path: Path) -> dict[int, dict[int, tuple[float, float]]]:
    """tick -> body id -> recorded position."""
    out: dict[int, dict[int, tuple[float, float]]] = {}
    for _topic, _args, msg in open_log(path).wire_messages(("pose",)):
        pc = decode("pose", msg.data)
        for i, p in zip(pc.ids, pc.positions.tolist(), strict=True):
            out.setdefault(pc.tick, {})[i] = tuple(p)
    return out


def key_counts(path: Path) -> Counter[str]:
    """Messages per key expression."""
    return Counter(m.topic for m in open_log(path).messages())

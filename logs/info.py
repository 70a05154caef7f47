"""`mosquito info PATH`: what a log holds, whether it was finished or recovered."""

from __future__ import annotations

import argparse
import json
from typing import Any

import logs.layout as layout
from logs.console import emit, warn
from logs.reader import McapLog, open_log, recorder_summary


def describe(log: McapLog) -> dict[str, Any]:
    """Channels, counts, duration, metadata and state of a log, as plain data."""
    dur = log.duration_s
    chans = []
    for cid, ch in sorted(log.channels.items(), key=lambda kv: kv[1].topic):
        n = log.counts.get(cid, 0)
        chans.append({"topic": ch.topic, "count": n, "rate_hz": round(n / dur, 2) if dur else 0,
                      "encoding": ch.message_encoding, "schema": ch.schema_name})
    return {
        "path": str(log.path),
        "bytes": log.size,
        "state": "finished" if log.finished else "recovered",
        "lost_bytes": log.lost_bytes,
        "library": log.library,
        "messages": log.message_count,
        "channels": chans,
        "chunks": len(log.chunks),
        "duration_s": round(dur, 3),
        "start_ns": log.start_ns,
        "end_ns": log.end_ns,
        "metadata": log.metadata,
        "recorder": recorder_summary(log),
        "warnings": list(log.warnings),
    }


def format_info(d: dict[str, Any], width: int = 100) -> str:
    state = d["state"]
    if state == "recovered":
        state += f" (not finished; {d['lost_bytes']} bytes after the last complete chunk lost)"
    lines = [f"file      {d['path']} ({d['bytes'] / 1e6:.2f} MB, {d['chunks']} chunks), {state}",
             f"library   {d['library']}",
             f"messages  {d['messages']} on {len(d['channels'])} channels over "
             f"{d['duration_s']:.3f} s"]
    for name, meta in d["metadata"].items():
        lines.append(f"metadata  {name}")
        for key, value in meta.items():
            text = value if len(value) <= width - 26 else value[: width - 29] + "..."
            lines.append(f"  {key:<22}{text}")
    if d["recorder"] is None and layout.RUN_METADATA in d["metadata"]:
        lines.append(f"metadata  {layout.RECORDER_METADATA} missing: the recorder did not stop "
                     "cleanly")
    lines.append(f"{'count':>9} {'rate/s':>9}  topic  [schema, encoding]")
    for c in d["channels"]:
        lines.append(f"{c['count']:>9} {c['rate_hz']:>9.2f}  {c['topic']}  "
                     f"[{c['schema'] or '-'}, {c['encoding']}]")
    return "\n".join(lines)


def info_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito info`."""
    d = describe(open_log(args.path))
    if args.json:
        emit(json.dumps(d, indent=1))
    else:
        warn(d["warnings"])
        emit(format_info(d))
    return 0

"""Replay: republish a recorded run's samples over Zenoh, keeping order and relative timing.

The payload bytes go out exactly as recorded; only the key changes when the run is replayed
under another swarm name (`--swarm NEW`, rebuilt through `agent.keys.Keys`). Messages go out in file
order, which is the recorder's receive order, so per-key order is the recorded one. At rate R a
message recorded dt after the first of the window goes out dt / R after the replay started: each
waits for its own deadline on the monotonic clock, so a late message (a VM stall) does not delay
the ones after it. `--fast` publishes as fast as Zenoh takes them (congestion control BLOCK, so
nothing is dropped on the way out). `--foxglove [PORT]` also serves the replayed run to Foxglove
through the live viewer (`logs.foxglove_live`), started as a child process.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from agent.errors import LogError, WireError
from agent.keys import Keys
from logs.console import warn
from logs.reader import McapLog, open_log


@dataclass(frozen=True)
class ReplayOptions:
    rate: float | None = 1.0
    """time scale (2.0: twice as fast); None: as fast as possible"""
    start_s: float = 0.0
    """window start [s after the first recorded message]"""
    end_s: float | None = None
    """window end [s after the first recorded message]; None: to the end"""
    loop: bool = False
    swarm: str | None = None
    """republish under this swarm name instead of the recorded one"""
    wait_s: float = 5.0
    """wait up to this long for a matching subscriber before the first message [s]"""
    linger_s: float = 1.0
    """keep the publishers open this long after the last message [s]: closing a Zenoh session
    drops what it still has queued (measured: the tail of a fast burst is lost)"""

    def __post_init__(self) -> None:
        if self.rate is not None and not self.rate > 0:
            raise LogError(f"--rate {self.rate} must be > 0 (or use --fast)")
        if self.start_s < 0 or (self.end_s is not None and self.end_s <= self.start_s):
            raise LogError(f"window --start {self.start_s} --end {self.end_s}: need "
                           "0 <= start < end [s after the first message]")


_BUILDERS = {
    "pose": lambda k, a: k.pose(int(a[0]), int(a[1])),
    "clock": lambda k, a: k.clock(),
    "cmd": lambda k, a: k.cmd(int(a[0])),
    "status": lambda k, a: k.status(int(a[0])),
    "param": lambda k, a: k.param(a[0]),
    "event": lambda k, a: k.event(a[0]),
    "gs": lambda k, a: k.gs(a[0], int(a[1])),
    "alive": lambda k, a: k.alive(a[0], a[1]),
}


def rekey(key: str, old: Keys, new: Keys) -> str:
    """The key of a recorded sample under another swarm name."""
    topic, args = old.parse(key)
    return _BUILDERS[topic](new, args)


def replay(log: McapLog, session, opts: ReplayOptions,
           stop: threading.Event | None = None) -> dict[str, Any]:
    """Republish `log` on `session`; return counts and timing figures."""
    import zenoh

    stop = stop or threading.Event()
    keys_map = _key_map(log, opts.swarm)
    if log.start_ns is None:
        raise LogError(f"{log.path}: no messages to replay")
    t0 = log.start_ns + int(opts.start_s * 1e9)
    t1 = None if opts.end_s is None else log.start_ns + int(opts.end_s * 1e9)
    pubs = {}
    for out in sorted(set(keys_map.values())):
        pubs[out] = session.declare_publisher(
            out, congestion_control=zenoh.CongestionControl.BLOCK)
    matched = _wait_matching(pubs.values(), opts.wait_s, stop)
    sent: Counter[str] = Counter()
    late_max = 0.0
    loops = 0
    began = time.monotonic()
    while not stop.is_set():
        loops += 1
        start_wall = time.monotonic()
        first = None
        for msg in log.messages(start_ns=t0, end_ns=t1):
            if stop.is_set():
                break
            out = keys_map.get(msg.topic)
            if out is None:
                continue
            if first is None:
                first = msg.log_time
            if opts.rate is not None:
                deadline = start_wall + (msg.log_time - first) / 1e9 / opts.rate
                delay = deadline - time.monotonic()
                if delay > 0:
                    if stop.wait(delay):
                        break
                else:
                    late_max = max(late_max, -delay)
            pubs[out].put(msg.data)
            sent[out] += 1
        if not opts.loop or first is None:
            break
    elapsed = time.monotonic() - began
    stop.wait(opts.linger_s)
    for p in pubs.values():
        p.undeclare()
    return {"published": sum(sent.values()), "keys": len(sent), "loops": loops,
            "elapsed_s": round(elapsed, 3), "late_max_ms": round(late_max * 1e3, 2),
            "matched": matched, "swarm": opts.swarm or log.require_run().swarm}


def _key_map(log: McapLog, swarm: str | None) -> dict[str, str]:
    """recorded key -> key to publish on, for the msgpack channels of the run's swarm."""
    run = log.require_run()
    old = Keys(run.swarm)
    new = Keys(swarm) if swarm else old
    out = {}
    for ch in log.channels.values():
        try:
            out[ch.topic] = rekey(ch.topic, old, new)
        except (WireError, KeyError, ValueError):
            continue  # not a key of this swarm's layout: not replayed
    if not out:
        raise LogError(f"{log.path}: no channel of swarm {run.swarm!r} to replay")
    return out


def _wait_matching(pubs, wait_s: float, stop: threading.Event) -> bool:
    """Wait (polling Zenoh's routing state) until some subscriber matches a publisher."""
    pubs = list(pubs)
    deadline = time.monotonic() + wait_s
    while True:
        if any(p.matching_status for p in pubs):
            return True
        if time.monotonic() >= deadline or stop.is_set():
            return False
        time.sleep(0.01)


def replay_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito replay`: replay until the end (or SIGINT), print the counts."""
    import signal

    from agent.transport import session_from_args

    opts = ReplayOptions(rate=None if args.fast else args.rate, start_s=args.start,
                         end_s=args.end, loop=args.loop, swarm=args.swarm, wait_s=args.wait,
                         linger_s=args.linger)
    log = open_log(args.path)
    warn(log.warnings)
    log.require_run()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = session_from_args(args)
    viewer = None
    try:
        if args.foxglove is not None:  # the live view of the replayed run
            from agent.config import scenario_from_dict
            from simulator.viewer import spawn_viewer, wait_viewer

            run = log.run
            scenario = scenario_from_dict(run.scenario) if run.scenario else None
            viewer = spawn_viewer(args.swarm or run.swarm, args.connect, args.foxglove,
                                  scenario=scenario)
            wait_viewer(session, args.swarm or run.swarm, proc=viewer)
            print(f"mosquito replay: Foxglove live view on ws://127.0.0.1:{args.foxglove}",
                  file=sys.stderr, flush=True)
        stats = replay(log, session, opts, stop)
    finally:
        if viewer is not None:
            from simulator.viewer import stop_viewer

            stop_viewer(viewer)
        session.close()
    if not stats["matched"]:
        print(f"mosquito replay: warning: no subscriber matched within {args.wait} s",
              file=sys.stderr)
    print(json.dumps(stats), flush=True)
    return 0

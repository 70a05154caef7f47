"""The live viewer: a swarm's Zenoh traffic, served to Foxglove over its WebSocket protocol.

    python -m logs.foxglove_live --swarm NAME --connect EP [--port 8765] [--host 127.0.0.1]
    mosquito view --swarm NAME --connect EP [--port 8765]

One more Zenoh client in its own process, off the hot path. It publishes nothing on Zenoh; it
never slows the lockstep or the ground station, because:

- its subscriber hands samples to a bounded `RingChannel` (no Python callback on the session's
  receive path): when the viewer falls behind, the oldest samples are dropped, never queued;
- it conflates: each pass drains the ring, decodes only the pose cells and clocks of the newest
  tick (and of the ticks that add a trail point, one per `trail_step_s` of simulated time),
  every status, event and parameter, commands only around a parameter change
  (`frames.CommandGate`), and renders at most `--rate` frames per second;
- it builds no scene for a channel nobody subscribed to, and the SDK's WebSocket server keeps at
  most 256 messages per client, dropping the oldest for a client that does not read;
- it runs at a lower CPU priority (`--nice 10`): when the cores are busy the swarm's processes
  run first and the viewer shows fewer frames.

Channels and their contents are those of the export (`logs.foxglove`), so the live view and a
recorded run look the same. Readiness: once the server listens and the subscriber is declared,
the liveliness token `mosquito/<swarm>/alive/viewer/0` is declared and one line is printed:
``foxglove viewer: ws://HOST:PORT (swarm NAME, zenoh id ZID)``. SIGINT or SIGTERM stop it.

Its Zenoh id is `viewer_zid(swarm, port)` unless `--zid` says otherwise, so that the router can
carry the `viewer_qos` rule: samples to the viewer go with congestion control DROP, and a frozen
viewer process cannot stall publishers that use BLOCK (the world and the agents do).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import msgpack

from agent.errors import ConfigError, TransportError
from agent.extras import require
from agent.keys import Keys, check_name
from agent.messages import DropCounter
from agent.transport import VIEWER_HOST, VIEWER_PORT, viewer_zid
from logs.frames import VIEW_TOPICS
from simulator.viewer import port_arg

# ---- conflation ------------------------------------------------------------------------------


@dataclass
class Conflater:
    """Chooses, from a drained batch of raw samples (in arrival order), the few worth decoding.

    Pose cells and clocks are grouped by (source, tick) with a cheap msgpack peek; kept are the
    newest tick of each source and every tick that starts a new trail step. Of commands and
    statuses only the newest per key is kept (they only set a guardian's phase, target and
    h_des). Events, parameters and ground-station telemetry are all kept.
    """

    trail_step_s: float
    _next_trail: dict[str, float] = field(default_factory=dict)
    _open: set[tuple[str, int]] = field(default_factory=set)
    """ticks kept in an earlier batch: their late cells and clock are kept too"""
    skipped: int = 0

    def select(self, batch: list[tuple[str, str, bytes, int]]
               ) -> list[tuple[str, str, bytes, int]]:
        """batch: (topic, key, payload, receive time [ns]); returns a sub-list, same order."""
        group_of: dict[int, tuple[str, int]] = {}
        times: dict[tuple[str, int], float] = {}
        last_of_key: dict[str, int] = {}
        for n, (topic, key, payload, _) in enumerate(batch):
            if topic in ("cmd", "status"):
                last_of_key[key] = n
            elif topic in ("pose", "clock"):
                try:
                    d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
                    group = (str(d["src"]), int(d["tick"]))
                    times[group] = float(d["t"])
                except Exception:  # not msgpack, or no src/tick/t: decode() counts it
                    continue
                group_of[n] = group
        keep: set[tuple[str, int]] = set()
        newest: dict[str, int] = {}
        for src, tick in sorted(times):
            newest[src] = tick
            t = times[(src, tick)]
            nxt = self._next_trail.get(src, -float("inf"))
            if t < nxt - 10 * self.trail_step_s:  # time went back (a replay restarted)
                nxt = -float("inf")
            if t >= nxt - 1e-9:
                keep.add((src, tick))
                self._next_trail[src] = t + self.trail_step_s
        keep.update(newest.items())
        keep |= self._open & set(times)
        self._open = {g for g in self._open | keep if g[1] > newest.get(g[0], g[1]) - 50}
        keep_n = set(last_of_key.values())
        out = []
        for n, item in enumerate(batch):
            topic = item[0]
            if topic in ("cmd", "status"):
                ok = n in keep_n
            elif topic in ("pose", "clock"):
                ok = n not in group_of or group_of[n] in keep
            else:
                ok = True
            if ok:
                out.append(item)
            else:
                self.skipped += 1
        return out


# ---- the viewer ------------------------------------------------------------------------------


@dataclass
class ViewerStats:
    received: int = 0
    decoded: int = 0
    conflated: int = 0
    frames: int = 0
    rendered: int = 0
    events: int = 0
    dropped: dict[str, int] = field(default_factory=dict)


class Viewer:
    """Serves one swarm to Foxglove; `run(stop)` blocks until `stop` is set."""

    def __init__(self, session, swarm: str, host: str = VIEWER_HOST, port: int = VIEWER_PORT,
                 rate_hz: float = 20.0, backlog: int = 256, ring: int = 8192,
                 scenario=None) -> None:
        import zenoh

        foxglove = require("foxglove", "foxglove")

        from logs.foxglove import FoxgloveChannels, SceneRenderer, ViewStyle
        from logs.frames import CommandGate, FrameAssembler

        self.keys = Keys(swarm)
        self.period = 1.0 / rate_hz
        self.stats = ViewerStats()
        self.drops = DropCounter()
        self.style = ViewStyle.for_scenario(scenario)
        self.renderer = SceneRenderer(self.style)
        self.assembler = FrameAssembler(scenario.gains.h_des if scenario is not None else None)
        self.conflater = Conflater(self.style.trail_step_s)
        self.gate = CommandGate()
        self._latest = None
        self.context = foxglove.Context()
        self.channels = FoxgloveChannels(self.context)
        try:
            self.server = foxglove.start_server(
                name=f"mosquito {swarm}", host=host, port=port, context=self.context,
                message_backlog_size=backlog)
        except Exception as exc:  # FoxgloveError: address in use, ...
            raise TransportError(f"cannot serve Foxglove on {host}:{port} ({exc}); is the "
                                 "port in use? pass another port") from None
        self.port = self.server.port
        # one subscriber, so samples keep their order across keys (cells, then the clock)
        self.sub = session.declare_subscriber(self.keys.all(), zenoh.handlers.RingChannel(ring))
        self.token = session.liveliness().declare_token(self.keys.alive("viewer", 0))

    def _drain(self) -> list[tuple[str, str, bytes, int]]:
        batch = []
        now = time.time_ns()
        prefix = len(self.keys.root) + 1
        while (s := self.sub.try_recv()) is not None:
            key = str(s.key_expr)
            topic = key[prefix:].split("/", 1)[0]
            if topic in VIEW_TOPICS:
                batch.append((topic, key, s.payload.to_bytes(), now))
        return batch

    def step(self) -> bool:
        """One pass: drain, conflate, decode, assemble; True if a new frame is waiting."""
        from logs.frames import Frame

        batch = self._drain()
        if not batch:
            return False
        self.stats.received += len(batch)
        got = False
        for topic, _key, payload, t_ns in self.conflater.select(batch):
            if topic == "cmd" and not self.gate.open:
                self.conflater.skipped += 1
                continue
            msg = self.drops.decode_or_count(topic, payload)
            if msg is None:
                continue
            self.gate.see(topic, msg)
            self.stats.decoded += 1
            for item in self.assembler.feed(t_ns, msg):
                if isinstance(item, Frame):
                    self.renderer.observe(item)
                    # show complete frames; an incomplete one (cells lost in the ring) only
                    # when nothing better came since the last render
                    if item.complete or self._latest is None or not self._latest.complete:
                        self._latest = item
                    self.stats.frames += 1
                    got = True
                else:
                    self.channels.publish_note(item)
                    self.stats.events += 1
        self.stats.conflated = self.conflater.skipped
        return got

    def render(self) -> None:
        if self._latest is None:
            return
        self.channels.publish_frame(self.renderer, self._latest, only_subscribed=True)
        self._latest = None
        self.stats.rendered += 1

    def run(self, stop: threading.Event) -> None:
        """Wake once per render period: drain, decode what is worth it, render the newest."""
        while not stop.wait(self.period):
            self.step()
            self.render()
        self.stats.dropped = dict(self.drops.counts)

    def close(self) -> None:
        try:
            self.token.undeclare()
            self.sub.undeclare()
        finally:
            self.server.stop()


def main(argv: Sequence[str] | None = None) -> int:
    from agent.cli import module_main
    from agent.transport import add_transport_args

    def add_args(parser: argparse.ArgumentParser) -> None:
        add_view_args(parser)
        add_transport_args(parser)

    return module_main("python -m logs.foxglove_live", __doc__.split("\n\n")[0], add_args,
                       serve, "foxglove viewer", argv)


def add_view_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True, help="the swarm to watch (mosquito/NAME/**)")
    parser.add_argument("--port", type=port_arg, default=VIEWER_PORT,
                        help=f"WebSocket port (default {VIEWER_PORT}; 0: any free port)")
    parser.add_argument("--host", default=VIEWER_HOST,
                        help=f"address to serve on (default {VIEWER_HOST}; 0.0.0.0: all)")
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                   help="draw with this scenario's rho_p, rho_a (default: fig5's ranges)")
    g.add_argument("--scenario-json", default=None, metavar="JSON",
                   help="the same, as Scenario.to_dict() JSON (what spawn_viewer passes)")
    parser.add_argument("--rate", type=float, default=20.0, metavar="HZ",
                        help="at most this many scene updates per second (default 20)")
    parser.add_argument("--zid", default="auto", metavar="HEX|auto|none",
                        help="Zenoh id of this session (auto: viewer_zid(swarm, port), which a "
                             "router's viewer_qos rule names; none: a random one)")
    parser.add_argument("--nice", type=int, default=10, metavar="N",
                        help="lower this process's CPU priority by N (default 10; 0: keep): "
                             "the swarm's processes come first, the viewer drops frames")


def serve(args: argparse.Namespace) -> int:
    """Run a viewer until SIGINT/SIGTERM (the handler of `mosquito view`)."""
    from agent.config import load_scenario, scenario_from_dict
    from agent.transport import session_from_args

    check_name("swarm name", args.swarm)
    require("foxglove", "foxglove")
    if not 0 < args.rate <= 1000:
        raise TransportError(f"--rate {args.rate} must be in (0, 1000] Hz")
    if not 0 <= args.nice <= 19:
        raise TransportError(f"--nice {args.nice} must be in 0..19")
    if args.nice:
        os.nice(args.nice)
    scenario = load_scenario(args.scenario) if args.scenario else None
    if args.scenario_json:
        try:
            scenario = scenario_from_dict(json.loads(args.scenario_json))
        except json.JSONDecodeError as exc:
            raise ConfigError(f"--scenario-json is not JSON ({exc.msg})") from None
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    zid = viewer_zid(args.swarm, args.port) if args.zid == "auto" else args.zid
    session = session_from_args(args, extra={"id": zid} if zid != "none" else None)
    try:
        viewer = Viewer(session, args.swarm, args.host, args.port, rate_hz=args.rate,
                        scenario=scenario)
        try:
            print(f"foxglove viewer: ws://{args.host}:{viewer.port} (swarm {args.swarm}, zenoh "
                  f"id {session.info.zid()})", flush=True)
            viewer.run(stop)
        finally:
            viewer.close()
    finally:
        session.close()
    s = viewer.stats
    print(json.dumps({"received": s.received, "decoded": s.decoded, "conflated": s.conflated,
                      "frames": s.frames, "rendered": s.rendered, "events": s.events,
                      "dropped": s.dropped}), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

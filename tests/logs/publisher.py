"""A test publisher: valid wire messages on several keys of one swarm, counted.

    python -m tests.logs.publisher --connect EP --swarm S --id K [--count N | --forever]
        [--rate HZ] [--bad B]

Waits until the recorder's liveliness token is up and every publisher matches a subscriber,
prints ``{"ready": true}``, publishes, then prints ``{"sent": N, "per_key": {...}}`` and, with
`--hold`, keeps its session open until SIGINT (closing a Zenoh session drops what is still
queued in it). Each
message carries a running tick so a reader can check per-key order. `--bad B` also sends B
malformed payloads (not msgpack) on a status key. SIGINT stops a `--forever` run (the count is
printed all the same).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

import numpy as np
import zenoh

from agent.keys import Keys
from agent.messages import Command, PoseCell, Status, encode
from agent.transport import add_transport_args, session_from_args


def messages(gid: int, tick: int, keys: Keys) -> list[tuple[str, bytes]]:
    """One tick's worth of this publisher's traffic: a pose cell, a command, a clock."""
    rng = np.random.default_rng(tick * 1000 + gid)
    pos, vel = rng.normal(size=(2, 2)), rng.normal(size=(2, 2))
    cell = (gid, tick % 2)
    out = [(keys.pose(*cell), encode(PoseCell.build(
        "world", tick, tick * 0.02, cell, [gid, 1000], [0, 1], pos, vel)))]
    out.append((keys.cmd(gid), encode(Command(
        id=gid, tick=tick, t=tick * 0.02, acc=(float(pos[0, 0]), float(pos[0, 1])), phase=0,
        target=None, inputs=((cell[0], cell[1], tick),), known_in=(), target_in=None,
        param_seq=0, h_des=None))))
    if tick % 10 == 0:
        out.append((keys.status(gid), encode(Status(
            id=gid, tick=tick, phase=0, target=None, cells=(cell,), counters={"received": tick}))))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--swarm", required=True)
    ap.add_argument("--id", type=int, default=0)
    ap.add_argument("--count", type=int, default=100, help="ticks to publish")
    ap.add_argument("--forever", action="store_true")
    ap.add_argument("--rate", type=float, default=0.0, help="ticks per second (0: flat out)")
    ap.add_argument("--bad", type=int, default=0)
    ap.add_argument("--no-wait-recorder", action="store_true")
    ap.add_argument("--hold", action="store_true",
                    help="after publishing, keep the session open until SIGINT")
    add_transport_args(ap)
    args = ap.parse_args(argv)
    stop = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    keys = Keys(args.swarm)
    session = session_from_args(args)
    sent: dict[str, int] = {}
    try:
        pubs: dict[str, zenoh.Publisher] = {}

        def pub(key: str) -> zenoh.Publisher:
            if key not in pubs:
                pubs[key] = session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK)
            return pubs[key]

        for t in range(2):  # declare every key this publisher will use, then wait for routes
            for key, _ in messages(args.id, t, keys):
                pub(key)
        deadline = time.monotonic() + 20
        while not args.no_wait_recorder:
            alive = list(session.liveliness().get(keys.alive("recorder", 0), timeout=1.0))
            if any(r.ok is not None for r in alive) and all(p.matching_status.matching
                                                             for p in pubs.values()):
                break
            if time.monotonic() > deadline:
                print(json.dumps({"error": "no recorder"}), flush=True)
                return 1
            time.sleep(0.05)
        print(json.dumps({"ready": True}), flush=True)
        start = time.monotonic()
        tick = 0
        while (args.forever or tick < args.count) and not stop["now"]:
            for key, data in messages(args.id, tick, keys):
                pub(key).put(data)
                sent[key] = sent.get(key, 0) + 1
            tick += 1
            if args.rate > 0:
                delay = start + tick / args.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        bad_key = keys.status(args.id)
        for _ in range(args.bad):
            pub(bad_key).put(b"\xc1 not msgpack")
            sent[bad_key] = sent.get(bad_key, 0) + 1
        print(json.dumps({"sent": sum(sent.values()), "per_key": sent, "ticks": tick}),
              flush=True)
        # Closing a session discards what it still has queued (measured: the tail of a fast
        # burst is lost): hold the session open until told to stop.
        while args.hold and not stop["now"]:
            time.sleep(0.05)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

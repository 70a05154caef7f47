"""The baseline of bench_lockstep.py: a bare-Zenoh lockstep barrier of the naive shape.

One message per body per tick (N + 1 bodies), then a tick message; each trivial agent
subscribes to every body and to the tick, and replies once per tick message; the world waits for
N replies and starts the next tick. No control law, no perception, no cells: what a lockstep
barrier costs on this machine before any work is done. Same topology as the real runtime (one
router, every process a client).

    python bench/naive_barrier.py world --connect EP --agents N --ticks T   (prints ticks/s)
    python bench/naive_barrier.py agent --connect EP --id I
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from agent.transport import make_config, open_session  # noqa: E402

PREFIX = "naive-bench"


def world(ep: str, n: int, ticks: int, swarm: str) -> dict:
    s = open_session(make_config("client", [ep]))
    cond = threading.Condition()
    replies: set[int] = set()
    alive: set[int] = set()
    current = [-1]

    def on_reply(sample: zenoh.Sample) -> None:
        tick, gid = sample.payload.to_bytes().split(b":")
        with cond:
            if int(tick) == current[0]:
                replies.add(int(gid))
                if len(replies) == n:
                    cond.notify()

    def on_alive(sample: zenoh.Sample) -> None:
        with cond:
            alive.add(int(str(sample.key_expr).rsplit("/", 1)[1]))
            cond.notify()

    subs = [s.declare_subscriber(f"{PREFIX}/{swarm}/reply/*",
                                 zenoh.handlers.Callback(on_reply, indirect=False)),
            s.liveliness().declare_subscriber(f"{PREFIX}/{swarm}/alive/*",
                                              zenoh.handlers.Callback(on_alive, indirect=False),
                                              history=True)]
    bodies = [s.declare_publisher(f"{PREFIX}/{swarm}/body/{i}") for i in range(n + 1)]
    tick_pub = s.declare_publisher(f"{PREFIX}/{swarm}/tick")
    with cond:
        while len(alive) < n:
            cond.wait(1.0)
    payload = bytes(64)  # an id, a position and a velocity, roughly
    t0 = time.perf_counter()
    for k in range(ticks):
        with cond:
            current[0] = k
            replies.clear()
        for pub in bodies:
            pub.put(payload)
        tick_pub.put(str(k).encode())
        with cond:
            while len(replies) < n:
                if not cond.wait(10.0):
                    raise SystemExit(f"naive barrier stalled at tick {k}")
    wall = time.perf_counter() - t0
    s.put(f"{PREFIX}/{swarm}/stop", b"")
    del subs
    s.close()
    return {"agents": n, "ticks": ticks, "wall_s": wall, "ticks_per_s": ticks / wall}


def agent(ep: str, gid: int, swarm: str) -> None:
    s = open_session(make_config("client", [ep]))
    done = threading.Event()
    pub = s.declare_publisher(f"{PREFIX}/{swarm}/reply/{gid}")
    seen = [0]

    def on_body(_sample: zenoh.Sample) -> None:
        seen[0] += 1

    def on_tick(sample: zenoh.Sample) -> None:
        pub.put(sample.payload.to_bytes() + b":" + str(gid).encode())

    subs = [s.declare_subscriber(f"{PREFIX}/{swarm}/body/*",
                                 zenoh.handlers.Callback(on_body, indirect=False)),
            s.declare_subscriber(f"{PREFIX}/{swarm}/tick",
                                 zenoh.handlers.Callback(on_tick, indirect=False)),
            s.declare_subscriber(f"{PREFIX}/{swarm}/stop",
                                 zenoh.handlers.Callback(lambda _s: done.set(), indirect=False))]
    token = s.liveliness().declare_token(f"{PREFIX}/{swarm}/alive/{gid}")
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        token.undeclare()
        del subs
        s.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("role", choices=["world", "agent"])
    ap.add_argument("--connect", required=True)
    ap.add_argument("--swarm", default="naive")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--id", type=int, default=0)
    a = ap.parse_args()
    if a.role == "world":
        print(json.dumps(world(a.connect, a.agents, a.ticks, a.swarm)), flush=True)
    else:
        agent(a.connect, a.id, a.swarm)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The floor under every guardian process: CPU per sample a zenoh-python subscriber spends doing
nothing with it.

A publisher process puts a burst of `--keys` samples (400 bytes, about a pose cell) every 20 ms
(one tick at 50 Hz, like the world); a subscriber process, connected through a router as in the
runtime (router in this process, both others clients), receives them on one subscription per key
and only counts them. Its process CPU time over the measured window, divided by the samples
received, is what Zenoh and the Python binding cost per sample before any work is done: the
socket read, Zenoh's routing and threads, the call into Python (taking the GIL from Zenoh's
thread, building the Sample object). Handlers compared:

- callback: `zenoh.handlers.Callback(fn, indirect=False)` on Zenoh's thread (what the agent uses);
- fifo: one wildcard subscription drained by a Python thread through `FifoChannel` (`recv`);
  not usable by the agent as is (one subscription per cell is how perception is enforced), but it
  separates the cost of calling into Python from Zenoh's own.

    .venv/bin/python bench/bench_transport_floor.py [--keys 5] [--seconds 8] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.report import Row, report  # noqa: E402

PERIOD_S = 0.02


def publisher(ep: str, prefix: str, keys: int, seconds: float) -> None:
    from agent.transport import make_config, open_session

    s = open_session(make_config("client", [ep]))
    pubs = [s.declare_publisher(f"{prefix}/k/{i}") for i in range(keys)]
    ready = s.declare_subscriber(f"{prefix}/ready", lambda _s: go.set())
    go = threading.Event()
    go.wait(30)
    payload = bytes(400)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        for p in pubs:
            p.put(payload)
        k += 1
        time.sleep(max(0.0, t0 + k * PERIOD_S - time.monotonic()))
    s.put(f"{prefix}/done", b"")
    del ready
    s.close()


def subscriber(ep: str, prefix: str, keys: int, handler: str) -> None:
    import zenoh

    from agent.transport import make_config, open_session

    s = open_session(make_config("client", [ep]))
    n = [0]
    done = threading.Event()
    if handler == "fifo":
        sub = s.declare_subscriber(f"{prefix}/k/*", zenoh.handlers.FifoChannel(4096))

        def drain() -> None:
            try:
                while True:
                    sub.recv()
                    n[0] += 1
            except zenoh.ZError:  # closed with the session
                pass
        threading.Thread(target=drain, daemon=True).start()
        subs = [sub]
    else:
        def count(_sample) -> None:
            n[0] += 1
        subs = [s.declare_subscriber(f"{prefix}/k/{i}",
                                     zenoh.handlers.Callback(count, indirect=False))
                for i in range(keys)]
    stop = s.declare_subscriber(f"{prefix}/done", lambda _s: done.set())
    s.put(f"{prefix}/ready", b"")
    while n[0] < 5 * keys and not done.is_set():  # the first bursts: connections warm
        time.sleep(0.05)
    c0, n0 = time.process_time(), n[0]
    done.wait(120)
    cpu, got = time.process_time() - c0, n[0] - n0
    print(json.dumps({"handler": handler, "samples": got, "cpu_s": cpu}), flush=True)
    del subs, stop
    s.close()


def measure(handler: str, keys: int, seconds: float) -> dict:
    from agent.transport import free_tcp_port, make_config, open_session

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(make_config("router", listen=[ep]))
    prefix = f"floor-{os.getpid()}-{handler}"
    me = [sys.executable, __file__]
    try:
        sub = subprocess.Popen([*me, "subscriber", ep, prefix, str(keys), handler],
                               stdout=subprocess.PIPE, text=True)
        pub = subprocess.Popen([*me, "publisher", ep, prefix, str(keys), str(seconds)])
        out, _ = sub.communicate(timeout=seconds + 120)
        pub.wait(timeout=60)
        return json.loads(out.strip().splitlines()[-1])
    finally:
        for p in (locals().get("sub"), locals().get("pub")):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        router.close()


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] in ("publisher", "subscriber"):
        role, ep, prefix, keys, extra = sys.argv[1:6]
        if role == "publisher":
            publisher(ep, prefix, int(keys), float(extra))
        else:
            subscriber(ep, prefix, int(keys), extra)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--keys", type=int, default=5, help="samples per 20 ms burst")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--repeat", type=int, default=2, help="interleaved passes (best kept)")
    a = ap.parse_args()
    best: dict[str, float] = {}
    for _ in range(a.repeat):
        for handler in ("callback", "fifo"):
            r = measure(handler, a.keys, a.seconds)
            us = 1e6 * r["cpu_s"] / max(1, r["samples"])
            best[handler] = min(best.get(handler, float("inf")), us)
            print(f"{handler}: {r['samples']} samples, {us:.1f} us CPU per sample", flush=True)
    per_tick = best["callback"] * a.keys / 1e3
    print(f"{a.keys} samples per tick through callbacks: {per_tick:.3f} ms CPU per tick before "
          f"any work")
    report("transport floor", [
        Row("subscriber CPU per sample, callback on Zenoh's thread", best["callback"], "us"),
        Row("subscriber CPU per sample, FIFO drained by a thread, vs callback", best["fifo"],
            "us", best["callback"]),
        Row(f"callback floor per tick, {a.keys} samples", per_tick, "ms CPU"),
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())

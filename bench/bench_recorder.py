"""Recorder throughput with zero loss: 100-byte samples from several publisher processes.

Topology as in a run: a router (in this process, Rust threads only), P publisher processes
(clients) putting M samples each as fast as Zenoh takes them (congestion control BLOCK), and one
consumer process (client):

- baseline: a bare subscriber that only counts (`--role counter`): what Zenoh and a Python
  callback deliver on this machine;
- recorder: `python -m logs.recorder` (the real one), writing every sample to an MCAP.

Figures: samples received per second (first to last receive time), loss (sent - received, must
be 0), the recorder's queue high-water mark (a writer that keeps up keeps it small) and the
ratio recorder / baseline. Goal: >= 50,000 msg/s written with zero loss.

`--index-memory MIN` measures instead what grows by design: the mcap writer keeps one chunk
index (with a message-index offset per channel of the chunk) per chunk until the file is
finished. A `Recorder` in this process is fed MIN minutes of 12 guardians' traffic at 50 Hz
(the key layout of a fig5 run: 24 pose cells, 12 commands, 12 statuses, the clock), with log
times on the simulated clock and chunks of 0.5 s (what the 0.5 s flush makes in a live run);
tracemalloc gives the Python heap growth per simulated minute, without and with
`--split-minutes` (whose parts each start a new writer).

    .venv/bin/python bench/bench_recorder.py [--publishers 4] [--messages 100000] [--repeat 1]
    .venv/bin/python bench/bench_recorder.py --index-memory 10 [--split-minutes 2]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.report import Row, report  # noqa: E402

SIZE = 100


def payload(i: int, pid: int) -> bytes:
    """A 100-byte msgpack map ending with its stamp, like every wire message."""
    import msgpack

    head = {"v": 1, "id": pid, "seq": i}
    pad = SIZE - len(msgpack.packb({**head, "pad": b"", "stamp": 2**62}))
    data = msgpack.packb({**head, "pad": b"x" * max(0, pad - 1), "stamp": time.time_ns()})
    return data


def publisher(args) -> int:
    import zenoh

    from agent.keys import Keys
    from agent.transport import make_config, open_session

    keys = Keys(args.swarm)
    s = open_session(make_config("client", connect=[args.connect]))
    try:
        pubs = [s.declare_publisher(keys.status(args.id * 8 + k),
                                    congestion_control=zenoh.CongestionControl.BLOCK)
                for k in range(8)]
        deadline = time.monotonic() + 30
        while not all(p.matching_status for p in pubs):
            if time.monotonic() > deadline:
                print(json.dumps({"error": "no subscriber"}), flush=True)
                return 1
            time.sleep(0.01)
        print(json.dumps({"ready": True}), flush=True)
        sys.stdin.readline()  # go
        data = [payload(i, args.id) for i in range(256)]
        t0 = time.perf_counter()
        for i in range(args.messages):
            pubs[i & 7].put(data[i & 255])
        dt = time.perf_counter() - t0
        print(json.dumps({"sent": args.messages, "put_s": dt}), flush=True)
        sys.stdin.readline()  # the consumer has everything: close (closing drops the queue)
    finally:
        s.close()
    return 0


def counter(args) -> int:
    import zenoh

    from agent.keys import Keys
    from agent.transport import make_config, open_session

    stats = {"n": 0, "first": None, "last": None}

    def on(sample) -> None:
        t = time.time_ns()
        sample.payload.to_bytes()
        if stats["first"] is None:
            stats["first"] = t
        stats["last"] = t
        stats["n"] += 1

    stop = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    s = open_session(make_config("client", connect=[args.connect]))
    keys = Keys(args.swarm)
    sub = s.declare_subscriber(keys.all(), zenoh.handlers.Callback(on))
    token = s.liveliness().declare_token(keys.alive("recorder", 0))
    while not stop["now"]:
        time.sleep(0.05)
    last, since = stats["n"], time.monotonic()  # the recorder's linger: take what is in flight
    while time.monotonic() - since < 0.3:
        time.sleep(0.06)
        if stats["n"] != last:
            last, since = stats["n"], time.monotonic()
    token.undeclare()
    sub.undeclare()
    s.close()
    print(json.dumps({"received": stats["n"], "span_ns": (stats["last"] or 0) -
                      (stats["first"] or 0)}), flush=True)
    return 0


def _line(p: subprocess.Popen, key: str) -> dict:
    while True:
        line = p.stdout.readline()
        if not line:
            raise SystemExit(f"{p.args} ended: {p.stderr.read()[-2000:]}")
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue
        if key in d:
            return d
        if "error" in d:
            raise SystemExit(f"{p.args}: {d}")


def trial(kind: str, publishers: int, messages: int, out: Path) -> dict:
    from collections import Counter

    from agent.keys import Keys
    from agent.transport import free_tcp_port, make_config, open_session
    from tests.support import unique_swarm

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    swarm = unique_swarm("bench")
    router = open_session(make_config("router", listen=[ep]))
    seen: Counter = Counter()
    router_sub = router.declare_subscriber(Keys(swarm).all(), lambda s: seen.update("n"))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    kw = dict(stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env,
              start_new_session=True)
    if kind == "recorder":
        cmd = [sys.executable, "-m", "logs.recorder", "--swarm", swarm, "--out", str(out),
               "--connect", ep]
    else:
        cmd = [sys.executable, __file__, "--role", "counter", "--swarm", swarm, "--connect", ep]
    consumer = subprocess.Popen(cmd, **kw)
    pubs = []
    try:
        key = Keys(swarm).alive("recorder", 0)
        deadline = time.monotonic() + 30
        while not any(r.ok is not None for r in router.liveliness().get(key, timeout=1.0)):
            if time.monotonic() > deadline:
                raise SystemExit(f"{kind} did not come up: {consumer.stderr.read()[-2000:]}")
        pubs = [subprocess.Popen([sys.executable, __file__, "--role", "publisher", "--swarm",
                                  swarm, "--connect", ep, "--id", str(i), "--messages",
                                  str(messages)], stdin=subprocess.PIPE, **kw)
                for i in range(publishers)]
        for p in pubs:
            _line(p, "ready")
        t0 = time.perf_counter()
        for p in pubs:
            p.stdin.write("go\n")
            p.stdin.flush()
        sent = sum(_line(p, "sent")["sent"] for p in pubs)
        while seen["n"] < sent:  # the router has routed every sample
            time.sleep(0.01)
        routed_s = time.perf_counter() - t0
        consumer.send_signal(signal.SIGINT)
        res = _line(consumer, "received")
        consumer.wait(timeout=120)
        for p in pubs:
            p.stdin.write("bye\n")
            p.stdin.flush()
    finally:
        for p in [*pubs, consumer]:
            if p.poll() is None:
                p.kill()
            p.wait()
        router_sub.undeclare()
        router.close()
    got = res["received"]
    if kind == "recorder":
        from logs.reader import open_log, recorder_summary

        log = open_log(out)
        span = log.end_ns - log.start_ns
        summary = recorder_summary(log)
        extra = {"written": res["written"], "in_file": log.message_count,
                 "queue_high_water": summary["queue_high_water"], "bytes": log.size}
        out.unlink()
    else:
        span, extra = res["span_ns"], {}
    return {"kind": kind, "sent": sent, "received": got, "lost": sent - got,
            "msg_per_s": round(got / (span / 1e9)) if span else None,
            "routed_s": round(routed_s, 3), **extra}


def fig5_like_traffic(agents: int = 12) -> list[list[tuple[str, bytes]]]:
    """Two ticks of the key layout of a 12-guardian run (tests.logs.publisher's messages:
    a pose cell per guardian and tick parity, a command each, a status every 10th tick)."""
    from agent.keys import Keys
    from tests.logs.publisher import messages

    keys = Keys("bench")
    return [[kv for g in range(agents) for kv in messages(g, tick, keys)] for tick in (10, 11)]


def index_memory(minutes: float, split_minutes: float | None, rate_hz: float = 50.0) -> dict:
    """Python heap growth of a Recorder over `minutes` of simulated traffic (see the module
    docstring); per minute, and the peak."""
    import tracemalloc

    from logs.recorder import Recorder

    ticks = fig5_like_traffic()
    per_chunk = int(rate_hz * 0.5)
    chunk_bytes = sum(len(k) + len(d) + 31 for k, d in ticks[0] + ticks[1]) * per_chunk // 2
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(Path(tmp) / "mem.mcap", "bench", {"mode": "realtime"}, flush_s=1.0,
                       chunk_size=chunk_bytes,
                       split_s=None if split_minutes is None else split_minutes * 60)
        t0 = int(rec.run_meta["start_time_ns"])
        n_ticks = int(minutes * 60 * rate_hz)
        tracemalloc.start()
        samples = []
        for k in range(n_ticks):
            t = t0 + int(k * 1e9 / rate_hz)
            for key, data in ticks[k % 2]:
                rec.push(key, data, t)
            if k % int(rate_hz * 30) == 0:  # every 30 s: let the writer catch up, then measure
                while rec._queue:
                    time.sleep(0.001)
                samples.append((k / rate_hz / 60, tracemalloc.get_traced_memory()[0]))
        summary = rec.close("bench")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        files = len(summary["parts"] or [1])
    import numpy as np

    tail = [(m, b) for m, b in samples if m >= 1.0] or samples
    slope = float(np.polyfit([m for m, _ in tail], [b for _, b in tail], 1)[0]) / 1e3
    return {"minutes": minutes, "split_minutes": split_minutes, "files": files,
            "messages": summary["written"], "heap_kb_per_min": round(slope, 1),
            "heap_last_kb": round(samples[-1][1] / 1e3), "heap_peak_kb": round(peak / 1e3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", choices=("bench", "publisher", "counter"), default="bench")
    ap.add_argument("--publishers", type=int, default=4)
    ap.add_argument("--messages", type=int, default=100_000, help="per publisher")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--swarm")
    ap.add_argument("--connect")
    ap.add_argument("--id", type=int, default=0)
    ap.add_argument("--index-memory", type=float, default=None, metavar="MIN",
                    help="measure the writer's index growth over MIN simulated minutes")
    ap.add_argument("--split-minutes", type=float, default=None, metavar="M",
                    help="with --index-memory: also measure parts of M minutes")
    args = ap.parse_args()
    if args.role == "publisher":
        return publisher(args)
    if args.role == "counter":
        return counter(args)
    if args.index_memory is not None:
        return index_memory_report(args.index_memory, args.split_minutes)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for kind in ("counter", "recorder"):
                row = trial(kind, args.publishers, args.messages, Path(tmp) / f"b{r}.mcap")
                rows.append(row)
                print(json.dumps(row), flush=True)
    base = [r["msg_per_s"] for r in rows if r["kind"] == "counter"]
    rec = [r for r in rows if r["kind"] == "recorder"]
    best = max(r["msg_per_s"] for r in rec)
    print(f"{args.publishers} publishers x {args.messages} samples of {SIZE} B, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(f"baseline (bare counting subscriber): {max(base):,} msg/s")
    print(f"recorder (MCAP, zstd, 0.5 s chunks): {best:,} msg/s written, lost "
          f"{sum(r['lost'] for r in rec)}, queue high water "
          f"{max(r['queue_high_water'] for r in rec):,}")
    print(f"ratio recorder/baseline {best / max(base):.2f}; goal >= 50,000 msg/s with zero loss: "
          f"{'met' if best >= 50_000 and all(r['lost'] == 0 for r in rec) else 'NOT met'}")
    lost = sum(r["lost"] for r in rec)
    report("recorder", [
        Row(f"recorder vs bare subscriber, {args.publishers} x {args.messages:,}", best,
            "msg/s", max(base), goal=">= 50,000 msg/s, zero loss",
            met=best >= 50_000 and lost == 0),
        Row("samples lost by the recorder", lost, "samples", goal="0", met=lost == 0),
        Row("recorder queue high water", max(r["queue_high_water"] for r in rec), "samples"),
    ])
    return 0


def index_memory_report(minutes: float, split_minutes: float | None) -> int:
    runs = [index_memory(minutes, None)]
    if split_minutes is not None:
        runs.append(index_memory(minutes, split_minutes))
    for r in runs:
        print(json.dumps(r), flush=True)
    whole = runs[0]
    rows = [Row(f"recorder heap growth, one file, {minutes:g} min at 50 Hz x 12",
                whole["heap_kb_per_min"], "kB/min"),
            Row("  as MB per hour", whole["heap_kb_per_min"] * 60 / 1e3, "MB/h")]
    if split_minutes is not None:
        part = runs[1]
        rows.append(Row(f"recorder heap at the end, parts of {split_minutes:g} min",
                        part["heap_last_kb"], "kB", whole["heap_last_kb"]))
    report("recorder index memory", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

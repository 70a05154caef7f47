"""Soak: a long real-time run of 12 agents with the recorder. Memory, loss and tick time.

`mosquito run --realtime --record` of fig5 (12 guardians by default) through the launcher's
Python API, while a sampler thread reads the resident set size (VmRSS) of every process of the
run every few seconds: the launcher (which hosts the router), the world, the recorder and each
agent. Figures:

- RSS slope per process [kB/min], least squares over the samples after the first 10 % of the
  run (start-up allocations are not a leak) and over the second half (a leak keeps its slope,
  warm-up flattens), with the first and last RSS;
- samples lost between publishers and the MCAP: the world's own counts of the pose cells,
  clocks and events it published, and each agent's count of the commands it published, against
  the messages of those keys in the MCAP (must be 0);
- tick time: per tick, from the world's clock stamp to the last guardian's command stamp for
  that tick (how long the swarm takes to answer a frame), p50 / p99 / max; the world's tick
  period p99 against dt; the world's stale commands (ticks stepped with an older command).

    .venv/bin/python bench/soak.py [--duration 600] [--agents 12] [--every 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.report import Row, report  # noqa: E402


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class Sampler(threading.Thread):
    """RSS of the launcher and of every child of a Launcher, every `every` seconds."""

    def __init__(self, launcher, every: float):
        super().__init__(daemon=True)
        import os

        self.launcher, self.every = launcher, every
        self.me = os.getpid()
        self.samples: dict[str, list[tuple[float, int]]] = defaultdict(list)
        self.stop = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        while not self.stop.wait(self.every):
            t = time.monotonic() - self.t0
            procs = {"launcher+router": self.me}
            procs.update({name: c.pid for name, c in list(self.launcher.children.items())
                          if c.alive()})
            for name, pid in procs.items():
                kb = rss_kb(pid)
                if kb is not None:
                    self.samples[name].append((t, kb))


def slope_kb_per_min(series: list[tuple[float, int]], skip: float) -> float | None:
    pts = [(t, kb) for t, kb in series if t >= skip]
    if len(pts) < 3:
        return None
    t = np.array([p[0] for p in pts]) / 60.0
    kb = np.array([p[1] for p in pts], dtype=float)
    return float(np.polyfit(t, kb, 1)[0])


def losses(rec: Path, summary: dict) -> dict:
    """Published (by the senders' own counts) minus recorded, per key class and agent."""
    from agent.messages import decode
    from logs.reader import open_log

    log = open_log(rec)
    counts: Counter[str] = Counter()
    stamps_clock: dict[int, int] = {}
    last_cmd: dict[int, int] = {}
    for topic, args, msg in log.wire_messages():
        if topic == "cmd":
            counts[f"cmd/{args[0]}"] += 1
            c = decode("cmd", msg.data)
            last_cmd[c.tick] = max(last_cmd.get(c.tick, 0), c.stamp)
        elif topic == "clock":
            counts["clock"] += 1
            stamps_clock[decode("clock", msg.data).tick] = msg.publish_time
        elif topic in ("pose", "event"):
            counts[topic] += 1
    out = {}
    for cls in ("pose", "clock", "event"):
        out[cls] = summary["published"].get(cls, 0) - counts[cls]
    for g, per in summary["per_agent"].items():
        out[f"cmd/{g}"] = per["published"] - counts[f"cmd/{g}"]
    answer = np.array([(last_cmd[k] - stamps_clock[k]) / 1e6 for k in stamps_clock
                       if k in last_cmd])
    clock_t = np.array([stamps_clock[k] for k in sorted(stamps_clock)], dtype=float)
    period = np.diff(clock_t) / 1e6
    return {"lost": out, "tick_answer_ms": answer, "period_ms": period,
            "messages": int(log.message_count)}


def key_figures(result: dict) -> list[Row]:
    """The soak's rows for the benchmark table: loss, tick times, the steepest late RSS slope."""
    a, p = result["tick_answer_ms"], result["tick_period_ms"]
    slopes = {name: r["late_slope_kb_per_min"] for name, r in result["rss"].items()
              if r["late_slope_kb_per_min"] is not None}
    worst = max(slopes, key=slopes.get) if slopes else None
    return [
        Row(f"lost between publishers and the MCAP, {result['wall_s']:.0f} s", result["total_lost"],
            "samples", goal="0", met=result["total_lost"] == 0),
        Row("agents lost", len(result["agents_lost"]), "agents", goal="0",
            met=not result["agents_lost"]),
        Row("tick answer p99 (clock -> last command)", a["p99"], "ms"),
        Row("tick period p99 vs dt", p["p99"], "ms", p["dt"]),
        Row(f"steepest RSS slope, 2nd half ({worst or 'n/a'})",
            slopes[worst] if worst else None, "kB/min"),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated = wall seconds")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--scenario", default="fig5")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every", type=float, default=5.0, help="RSS sampling period [s]")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--series", type=Path, default=None, metavar="FILE",
                    help="write every RSS sample (name -> [[t_s, kB], ...]) as JSON")
    args = ap.parse_args()

    from simulator.launcher import Launcher, RunOptions

    with tempfile.TemporaryDirectory(prefix="mosquito-soak-") as tmp:
        rec = Path(tmp) / "soak.mcap"
        opts = RunOptions(scenario=args.scenario, agents=args.agents, seed=args.seed,
                          duration=args.duration, realtime=True, record=rec)
        launcher = Launcher(opts)
        sampler = Sampler(launcher, args.every)
        sampler.start()
        t0 = time.monotonic()
        try:
            summary = launcher.run()
        finally:
            sampler.stop.set()
            launcher.close()
        wall = time.monotonic() - t0
        loss = losses(rec, summary)
        mcap_mb = rec.stat().st_size / 1e6
    skip = 0.1 * wall
    procs = {}
    for name, series in sorted(sampler.samples.items()):
        procs[name] = {"first_kb": series[0][1], "last_kb": series[-1][1],
                       "slope_kb_per_min": slope_kb_per_min(series, skip),
                       "late_slope_kb_per_min": slope_kb_per_min(series, 0.5 * wall),
                       "samples": len(series)}
    if args.series:
        args.series.write_text(json.dumps(dict(sampler.samples)))
    ans, per = loss["tick_answer_ms"], loss["period_ms"]
    dt_ms = summary["sim_time_s"] / max(1, summary["ticks"]) * 1000
    result = {
        "duration_s": args.duration, "wall_s": wall, "agents": args.agents,
        "ticks": summary["ticks"], "agents_lost": summary["agents_lost"],
        "stale_commands": summary["stale_commands"], "samples_dropped":
        summary["samples_dropped"], "recorded_messages": loss["messages"],
        "mcap_mb": mcap_mb, "lost": loss["lost"], "total_lost": sum(loss["lost"].values()),
        "tick_answer_ms": {"p50": float(np.percentile(ans, 50)),
                           "p99": float(np.percentile(ans, 99)), "max": float(ans.max())},
        "tick_period_ms": {"dt": dt_ms, "p50": float(np.percentile(per, 50)),
                           "p99": float(np.percentile(per, 99)), "max": float(per.max())},
        "rss": procs,
    }
    if args.json:
        print(json.dumps(result))
        report("soak", key_figures(result), file=sys.stderr)
        return 0
    print(f"soak: {args.agents} agents, {args.scenario}, real time, {wall:.0f} s wall, "
          f"{result['ticks']} ticks, {result['recorded_messages']} messages recorded "
          f"({mcap_mb:.1f} MB)")
    print(f"  agents lost: {result['agents_lost'] or 'none'}; stale commands: "
          f"{result['stale_commands']}; samples dropped: {result['samples_dropped']}")
    print(f"  lost between publishers and the MCAP: {result['total_lost']} "
          f"({', '.join(f'{k} {v}' for k, v in result['lost'].items() if v) or 'none'})")
    a, p = result["tick_answer_ms"], result["tick_period_ms"]
    print(f"  tick answer (clock -> last command): p50 {a['p50']:.2f} ms, p99 {a['p99']:.2f} ms,"
          f" max {a['max']:.1f} ms")
    print(f"  tick period: dt {p['dt']:.1f} ms, p50 {p['p50']:.2f}, p99 {p['p99']:.2f}, "
          f"max {p['max']:.1f} ms")
    print("  RSS [kB]: first -> last; slope [kB/min] after the first 10 % and over the 2nd half")
    for name, r in procs.items():
        sl, late = r["slope_kb_per_min"], r["late_slope_kb_per_min"]
        print(f"    {name:16s} {r['first_kb']:8d} -> {r['last_kb']:8d}  "
              f"{'n/a' if sl is None else f'{sl:+8.1f}'}  "
              f"{'n/a' if late is None else f'{late:+8.1f}'}")
    report("soak", key_figures(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

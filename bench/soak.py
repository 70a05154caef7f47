"""Soak: a long real-time run of 12 agents with the recorder. Memory, loss and tick time.

`mosquito run --realtime --record` of fig5 (12 guardians by default) through the launcher's
Python API, while a sampler thread reads the resident set size (VmRSS) of every process of the
run every few seconds: the launcher (which hosts the router), the world, the recorder and each
agent. Figures:

- RSS per process: first and last sample, and a verdict on its slope after warm-up. The run is
  cut into four equal windows of time (quarters); the first is warm-up (imports, first
  allocations, Zenoh's buffers filling). A least-squares slope [kB/min] is fitted in each of the
  last three quarters and over the three together (`late`). The verdict:
  - "flat": |late| < `FLAT_KB_PER_MIN` (10 kB/min, 14 MB a day);
  - "falling": late <= -10 kB/min (memory handed back);
  - "warm-up": growing, but slowing towards zero: the last quarter's slope is under the flat
    threshold, or at most half of the second quarter's;
  - "leak?": growing and not slowing; reported with late in kB/min and as MB per day
    (late x 1440 / 1000) if it went on.
  A window with fewer than 3 samples has no slope, and no verdict is given without all three,
  nor for a run shorter than 10 minutes;
- samples lost between publishers and the MCAP: the world's own counts of the pose cells,
  clocks and events it published, and each agent's count of the commands it published, against
  the messages of those keys in the MCAP (must be 0); the MCAP's size as MB per hour;
- tick time: per tick, from the world's clock stamp to the last guardian's command stamp for
  that tick (how long the swarm takes to answer a frame), p50 / p99 / max; the world's tick
  period p99 against dt; the world's stale commands (ticks stepped with an older command).

    .venv/bin/python bench/soak.py [--duration 600] [--agents 12] [--every 5] [--json]
                                   [--series FILE] [--progress | --no-progress]
    .venv/bin/python bench/soak.py --from-series FILE [--result SOAK.json] [--json]

`--from-series` re-analyses a saved RSS series (`--series` of an earlier run) without running
anything; `--result` adds the other figures of that run from its `--json` output. The launcher
shows the run's progress on stderr (`agent.progress`: on a terminal without --json, or with
--progress).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

# the code measured: this checkout, or the tree named by $MOSQUITO_TREE (bench/bench_goals.py
# measures a baseline commit with the same script)
ROOT = Path(os.environ.get("MOSQUITO_TREE") or Path(__file__).resolve().parent.parent)
sys.path.insert(0, str(ROOT))

from bench.report import Row, report  # noqa: E402

_TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    """User + system CPU time of process `pid` so far [s] (/proc/<pid>/stat), None if gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
    return (int(fields[11]) + int(fields[12])) / _TICKS_PER_S  # utime, stime


def cpu_per_tick_ms(series: list[tuple[float, float]], wall_s: float, dt_s: float
                    ) -> float | None:
    """CPU per tick [ms] of one process in a real-time run: its CPU rate between the first
    sample after the first quarter of the run (start-up and warm-up left out) and the last,
    times the tick period; None under 2 such samples."""
    pts = [(t, c) for t, c in series if t >= wall_s / WINDOWS]
    if len(pts) < 2 or pts[-1][0] <= pts[0][0]:
        return None
    return (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0]) * dt_s * 1e3


def shared_kb(pid: int) -> dict[str, int] | None:
    """Pss and private (Private_Clean + Private_Dirty) memory of `pid` [kB], from
    /proc/<pid>/smaps_rollup: RSS counts the pages of shared libraries (libzenoh, numpy,
    libpython) in full in every process; Pss divides them among the processes that map them,
    and private memory is what one more process adds."""
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except OSError:
        return None
    kb = {k: int(v.split()[0]) for k, _, v in (line.partition(":") for line in text.splitlines())
          if v.strip().endswith("kB")}
    return {"pss_kb": kb.get("Pss", 0),
            "private_kb": kb.get("Private_Clean", 0) + kb.get("Private_Dirty", 0)}


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class Sampler(threading.Thread):
    """RSS of the launcher and of every child of a Launcher, every `every` seconds, written to
    `series` (if given) after every round, so a run that fails or hangs keeps its samples.

    A stall watch: when `progress()` (the MCAP's size) has not changed for `stall_s`, the run
    is stuck (the soak of issue 12 hung at minute 51); this process then gets SIGINT, so the
    launcher tears the run down and the report says so."""

    def __init__(self, launcher, every: float, series: Path | None = None,
                 progress=None, stall_s: float | None = None):
        super().__init__(daemon=True)
        self.launcher, self.every = launcher, every
        self.series, self.progress, self.stall_s = series, progress, stall_s
        self.me = os.getpid()
        self.samples: dict[str, list[tuple[float, int]]] = defaultdict(list)
        self.cpu: dict[str, list[tuple[float, float]]] = defaultdict(list)
        """CPU seconds of each process at each round (not saved in --series)"""
        self.shared: dict[str, dict[str, int]] = {}
        """each process's last `shared_kb`"""
        self.stop = threading.Event()
        self.t0 = time.monotonic()
        self.stalled_at: float | None = None
        self._last = (None, self.t0)

    def run(self) -> None:
        while not self.stop.wait(self.every):
            t = time.monotonic() - self.t0
            procs = {"launcher+router": self.me}
            procs.update({name: c.pid for name, c in list(self.launcher.children.items())
                          if c.alive()})
            for name, pid in procs.items():
                kb, cpu = rss_kb(pid), cpu_s(pid)
                if kb is not None:
                    self.samples[name].append((t, kb))
                if cpu is not None:
                    self.cpu[name].append((t, cpu))
                mem = shared_kb(pid)
                if mem is not None:
                    self.shared[name] = mem
            if self.series is not None:
                tmp = self.series.with_name(self.series.name + ".tmp")
                tmp.write_text(json.dumps(dict(self.samples)))
                os.replace(tmp, self.series)
            self._watch(t)

    def _watch(self, t: float) -> None:
        if self.progress is None or self.stall_s is None or self.stalled_at is not None:
            return
        size, since = self._last
        now, value = time.monotonic(), self.progress()
        if value != size:
            self._last = (value, now)
        elif value and now - since >= self.stall_s:
            self.stalled_at = t
            os.kill(self.me, signal.SIGINT)  # the launcher's Ctrl-C path tears the run down


FLAT_KB_PER_MIN = 10.0
"""|slope| under this after warm-up is "flat" [kB/min]"""

WINDOWS = 4
"""the run is cut into this many equal windows of time; the first is warm-up"""

MIN_VERDICT_S = 600.0
"""no verdict on a shorter run (the 60 s of `make bench`): its windows are all warm-up [s]"""


def slope_kb_per_min(series: list[tuple[float, int]], skip: float,
                     until: float = math.inf) -> float | None:
    """Least-squares slope [kB/min] of the samples with skip <= t < until; None under 3."""
    pts = [(t, kb) for t, kb in series if skip <= t < until]
    if len(pts) < 3:
        return None
    t = np.array([p[0] for p in pts]) / 60.0
    kb = np.array([p[1] for p in pts], dtype=float)
    return float(np.polyfit(t, kb, 1)[0])


def verdict(windows: list[float | None], late: float | None) -> str | None:
    """The verdict on a process's RSS after warm-up (see the module docstring): slopes of the
    windows after warm-up, in order, and the slope over all of them [kB/min]."""
    if late is None or any(w is None for w in windows):
        return None
    if abs(late) < FLAT_KB_PER_MIN:
        return "flat"
    if late < 0:
        return "falling"
    if windows[-1] < FLAT_KB_PER_MIN or windows[-1] <= windows[0] / 2:
        return "warm-up"
    return "leak?"


def rss_figures(series: list[tuple[float, int]], wall_s: float) -> dict:
    """First/last RSS, slopes (after the first 10 %, per window after warm-up, over those
    windows together) and the verdict of one process's samples over a run of `wall_s`."""
    q = wall_s / WINDOWS
    windows = [slope_kb_per_min(series, k * q, (k + 1) * q) for k in range(1, WINDOWS)]
    late = slope_kb_per_min(series, q)
    v = verdict(windows, late) if wall_s >= MIN_VERDICT_S else None
    return {"first_kb": series[0][1], "last_kb": series[-1][1],
            "slope_kb_per_min": slope_kb_per_min(series, 0.1 * wall_s),
            "window_slopes_kb_per_min": windows, "late_slope_kb_per_min": late,
            "verdict": v, "mb_per_day": late * 1440 / 1000 if v == "leak?" else None,
            "samples": len(series)}


def rss_table(samples: dict[str, list], wall_s: float | None = None) -> dict[str, dict]:
    """`rss_figures` of every process; `wall_s` defaults to the last sample's time."""
    if wall_s is None:
        wall_s = max((s[-1][0] for s in samples.values() if s), default=0.0)
    return {name: rss_figures([(float(t), int(kb)) for t, kb in series], wall_s)
            for name, series in sorted(samples.items()) if series}


def recorded(rec: Path) -> dict:
    """What the MCAP holds: counts per key class and agent, tick answer and period series,
    distinct pose keys, and the samples whose payload is not their key's message (a sample
    filed under another key: see docs/deployment.md, "Soak")."""
    from agent.errors import WireError
    from agent.messages import decode
    from logs.reader import open_log

    log = open_log(rec)
    counts: Counter[str] = Counter()
    stamps_clock: dict[int, int] = {}
    last_cmd: dict[int, int] = {}
    misfiled = 0
    for topic, args, msg in log.wire_messages():
        try:
            if topic == "cmd":
                c = decode("cmd", msg.data)
                counts[f"cmd/{args[0]}"] += 1
                last_cmd[c.tick] = max(last_cmd.get(c.tick, 0), c.stamp)
            elif topic == "clock":
                stamps_clock[decode("clock", msg.data).tick] = msg.publish_time
                counts["clock"] += 1
            elif topic == "pose":
                if decode("pose", msg.data).cell != tuple(int(a) for a in args):
                    raise WireError("pose cell of another key")
                counts["pose"] += 1
            elif topic == "event":
                decode("event", msg.data)
                counts["event"] += 1
        except (WireError, ValueError):
            misfiled += 1
    answer = np.array([(last_cmd[k] - stamps_clock[k]) / 1e6 for k in stamps_clock
                       if k in last_cmd])
    clock_t = np.array([stamps_clock[k] for k in sorted(stamps_clock)], dtype=float)
    return {"counts": counts, "tick_answer_ms": answer, "period_ms": np.diff(clock_t) / 1e6,
            "messages": int(log.message_count), "misfiled": misfiled,
            "channels": len(log.channels),
            "pose_keys": sum(1 for c in log.channels.values() if "/pose/" in c.topic),
            "finished": log.finished, "duration_s": log.duration_s}


def losses(counts: Counter, summary: dict) -> dict[str, int]:
    """Published (by the senders' own counts) minus recorded, per key class and agent."""
    out = {}
    for cls in ("pose", "clock", "event"):
        out[cls] = summary["published"].get(cls, 0) - counts[cls]
    for g, per in summary["per_agent"].items():
        out[f"cmd/{g}"] = per["published"] - counts[f"cmd/{g}"]
    return out


def _percentiles(x: np.ndarray) -> dict[str, float | None]:
    if not x.size:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


def key_figures(result: dict) -> list[Row]:
    """The soak's rows for the benchmark table: loss, tick times, MCAP growth, the steepest RSS
    slope after warm-up and the processes whose verdict is "leak?"."""
    rows = []
    if "error" in result:
        rows.append(Row("run completed", result["error"], goal="yes", met=False))
    if "total_lost" in result:
        rows += [
            Row(f"lost between publishers and the MCAP, {result['wall_s']:.0f} s",
                result["total_lost"], "samples", goal="0", met=result["total_lost"] == 0),
            Row("agents lost", len(result["agents_lost"]), "agents", goal="0",
                met=not result["agents_lost"]),
        ]
    if "tick_answer_ms" in result:
        a, p = result["tick_answer_ms"], result["tick_period_ms"]
        rows += [
            Row("samples under another key (misfiled)", result["misfiled"], "samples",
                goal="0", met=result["misfiled"] == 0),
            Row("tick answer p99 (clock -> last command)", a["p99"], "ms"),
            Row("tick period p99 vs dt", p["p99"], "ms", p.get("dt")),
            Row("MCAP growth", result.get("mcap_mb_per_hour"), "MB/h"),
            Row("distinct pose keys recorded", result["pose_keys"], "keys"),
        ]
    cpu = result.get("cpu_ms_per_tick", {})
    agents = [v for name, v in cpu.items() if name.startswith("agent") and v is not None]
    if agents:
        rows.append(Row("CPU per guardian per tick (mean of agents, after warm-up)",
                        float(np.mean(agents)), "ms"))
    for name in ("world", "recorder", "launcher+router"):
        if cpu.get(name) is not None:
            rows.append(Row(f"CPU per tick: {name}", cpu[name], "ms"))
    rss_agents = [r["last_kb"] for name, r in result["rss"].items() if name.startswith("agent")]
    if rss_agents:
        rows.append(Row("resident memory per guardian (mean of agents, last sample)",
                        float(np.mean(rss_agents)) / 1024, "MiB"))
    mem = [m for name, m in result.get("memory_kb", {}).items() if name.startswith("agent")]
    if mem:
        rows += [Row("memory per guardian: Pss (shared libraries divided among processes)",
                     float(np.mean([m["pss_kb"] for m in mem])) / 1024, "MiB"),
                 Row("memory per guardian: private (what one more guardian adds)",
                     float(np.mean([m["private_kb"] for m in mem])) / 1024, "MiB")]
    slopes = {name: r["late_slope_kb_per_min"] for name, r in result["rss"].items()
              if r["late_slope_kb_per_min"] is not None}
    worst = max(slopes, key=slopes.get) if slopes else None
    leaks = sorted(name for name, r in result["rss"].items() if r["verdict"] == "leak?")
    judged = any(r["verdict"] is not None for r in result["rss"].values())
    rows += [
        Row(f"steepest RSS slope after warm-up ({worst or 'n/a'})",
            slopes[worst] if worst else None, "kB/min"),
        Row("processes with RSS verdict leak?",
            (", ".join(leaks) or "none") if judged else "no verdict (run < 10 min)",
            goal="none", met=not leaks if judged else None),
    ]
    return rows


def run_soak(args: argparse.Namespace) -> tuple[dict, dict[str, list]]:
    """Run the soak; its result (all but the RSS table) and the RSS samples per process. A run
    that fails or stalls still gives what the MCAP and the samples hold, with `error`."""
    from agent.errors import MosquitoError
    from simulator.launcher import Launcher, RunOptions

    with tempfile.TemporaryDirectory(prefix="mosquito-soak-") as tmp:
        rec = Path(tmp) / "soak.mcap"
        opts = RunOptions(scenario=args.scenario, agents=args.agents, seed=args.seed,
                          duration=args.duration, realtime=True, record=rec)
        if hasattr(opts, "progress"):  # a $MOSQUITO_TREE from before the bar has none
            opts.progress = False if args.json and args.progress is None else args.progress
        launcher = Launcher(opts)
        sampler = Sampler(launcher, args.every, args.series,
                          lambda: rec.stat().st_size if rec.exists() else 0, args.stall)
        sampler.start()
        t0 = time.monotonic()
        summary, error = None, None
        try:
            summary = launcher.run()
        except (MosquitoError, KeyboardInterrupt) as exc:
            error = f"{type(exc).__name__}: {exc}"
        finally:
            sampler.stop.set()
            launcher.close()
        wall = time.monotonic() - t0
        if sampler.stalled_at is not None:
            error = (f"stalled: the MCAP stopped growing for {args.stall:g} s at "
                     f"{sampler.stalled_at - args.stall:.0f} s; {error or 'torn down'}")
        got = recorded(rec) if rec.exists() else None
        mcap_mb = rec.stat().st_size / 1e6 if rec.exists() else 0.0
    result = {"duration_s": args.duration, "wall_s": wall, "agents": args.agents,
              "mcap_mb": mcap_mb}
    if error or summary is None or summary.get("interrupted"):
        result["error"] = error or "interrupted"
    if got is not None:
        result.update({"recorded_messages": got["messages"], "misfiled": got["misfiled"],
                       "channels": got["channels"], "pose_keys": got["pose_keys"],
                       "recorded_s": got["duration_s"],
                       "tick_answer_ms": _percentiles(got["tick_answer_ms"]),
                       "tick_period_ms": _percentiles(got["period_ms"])})
    if summary is not None and got is not None:
        lost = losses(got["counts"], summary)
        result.update({"ticks": summary["ticks"], "agents_lost": summary["agents_lost"],
                       "stale_commands": summary["stale_commands"],
                       "samples_dropped": summary["samples_dropped"], "lost": lost,
                       "total_lost": sum(lost.values())})
        dt_s = summary["sim_time_s"] / max(1, summary["ticks"])
        result["tick_period_ms"]["dt"] = dt_s * 1e3
        result["cpu_ms_per_tick"] = {name: cpu_per_tick_ms(series, wall, dt_s)
                                     for name, series in sorted(sampler.cpu.items())}
        result["memory_kb"] = dict(sorted(sampler.shared.items()))
    return result, dict(sampler.samples)


def load_saved(series: Path, result: Path | None) -> tuple[dict, dict[str, list]]:
    """A saved run: the `--series` file and, if given, the `--json` output of the same run."""
    try:
        samples = json.loads(series.read_text())
        saved = json.loads(result.read_text()) if result else {}
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"soak: cannot read the saved run: {exc}") from None
    if not isinstance(samples, dict) or not samples:
        raise SystemExit(f"soak: {series} holds no RSS series (name -> [[t_s, kB], ...])")
    saved.pop("rss", None)  # recomputed from the series, by the rule of this version
    if "recorded_messages" in saved and "wall_s" in saved:  # a result of an older soak.py
        saved.setdefault("recorded_s", saved["wall_s"])
        saved.setdefault("mcap_mb_per_hour", saved.get("mcap_mb", 0.0) / saved["wall_s"] * 3600)
        saved.setdefault("pose_keys", "n/a")
        saved.setdefault("misfiled", "n/a")
    return saved, samples


def print_report(result: dict) -> None:
    """The human-readable report (what --json prints as one object)."""
    if "error" in result:
        print(f"soak: the run did not complete: {result['error']}")
    if "recorded_messages" in result:
        print(f"soak: {result['agents']} agents, real time, {result['wall_s']:.0f} s wall, "
              f"{result['recorded_messages']} messages recorded over "
              f"{result['recorded_s']:.0f} s ({result['mcap_mb']:.1f} MB, "
              f"{result['mcap_mb_per_hour']:.0f} MB/h), {result['pose_keys']} pose keys, "
              f"{result['misfiled']} samples under another key")
    if "total_lost" in result:
        print(f"  ticks {result['ticks']}; agents lost: {result['agents_lost'] or 'none'}; "
              f"stale commands: {result['stale_commands']}; samples dropped: "
              f"{result['samples_dropped']}")
        print(f"  lost between publishers and the MCAP: {result['total_lost']} "
              f"({', '.join(f'{k} {v}' for k, v in result['lost'].items() if v) or 'none'})")
    if result.get("tick_answer_ms", {}).get("p50") is not None:
        a, p = result["tick_answer_ms"], result["tick_period_ms"]
        dt = f"dt {p['dt']:.1f} ms, " if p.get("dt") else ""
        print(f"  tick answer (clock -> last command): p50 {a['p50']:.2f} ms, "
              f"p99 {a['p99']:.2f} ms, max {a['max']:.1f} ms")
        print(f"  tick period: {dt}p50 {p['p50']:.2f}, p99 {p['p99']:.2f}, "
              f"max {p['max']:.1f} ms")
    cpu = {k: v for k, v in result.get("cpu_ms_per_tick", {}).items() if v is not None}
    if cpu:
        print("  CPU per tick after warm-up [ms]: " +
              ", ".join(f"{k} {v:.2f}" for k, v in cpu.items()))
    print(f"  RSS [kB]: first -> last; slope [kB/min] in quarters 2, 3, 4 and over 2-4; "
          f"verdict (flat: |slope| < {FLAT_KB_PER_MIN:g})")

    def f(x):
        return "    n/a" if x is None else f"{x:+7.1f}"

    for name, r in result["rss"].items():
        extra = f" ({r['mb_per_day']:.0f} MB/day)" if r["mb_per_day"] is not None else ""
        print(f"    {name:16s} {r['first_kb']:8d} -> {r['last_kb']:8d}  "
              f"{' '.join(f(w) for w in r['window_slopes_kb_per_min'])}  "
              f"{f(r['late_slope_kb_per_min'])}  {r['verdict'] or 'n/a'}{extra}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated = wall seconds")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--scenario", default="fig5")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every", type=float, default=5.0, help="RSS sampling period [s]")
    ap.add_argument("--json", action="store_true")
    # agent.cli.add_progress_args, written out: a $MOSQUITO_TREE from before it has none
    bar = ap.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="progress bar on stderr even when it is not a terminal")
    bar.add_argument("--no-progress", dest="progress", action="store_false",
                     help="no progress bar")
    ap.add_argument("--series", type=Path, default=None, metavar="FILE",
                    help="write every RSS sample (name -> [[t_s, kB], ...]) as JSON, "
                         "after every sampling round")
    ap.add_argument("--stall", type=float, default=60.0, metavar="S",
                    help="tear the run down when the MCAP has not grown for S s (default 60)")
    ap.add_argument("--from-series", type=Path, default=None, metavar="FILE",
                    help="run nothing: re-analyse the RSS series saved by --series")
    ap.add_argument("--result", type=Path, default=None, metavar="SOAK.json",
                    help="with --from-series: the --json output of the same run (loss, tick "
                         "time, MCAP size)")
    args = ap.parse_args()
    if args.result and not args.from_series:
        ap.error("--result needs --from-series")

    if args.from_series:
        result, samples = load_saved(args.from_series, args.result)
    else:
        result, samples = run_soak(args)
        if args.series:  # the final state (the sampler wrote it after every round too)
            args.series.write_text(json.dumps(samples))
    result["rss"] = rss_table(samples, result.get("wall_s"))
    span = result.get("recorded_s") or result.get("wall_s")
    if "mcap_mb" in result and span:
        result["mcap_mb_per_hour"] = result["mcap_mb"] / span * 3600
    if args.json:
        print(json.dumps(result))
        report("soak", key_figures(result), file=sys.stderr)
        return 0
    print_report(result)
    report("soak", key_figures(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

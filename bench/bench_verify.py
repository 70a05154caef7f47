"""Verify speed: a 60 s, 12-agent lockstep run re-executed from its MCAP, against real time.

Records the run with the real runtime (`mosquito run --scenario fig5 --agents 12 --duration 60
--record`), unless `--log PATH` names one, then times, in this process:

- read: scanning the file and iterating every message (the floor of any log command);
- decode: decoding and indexing the pose cells, clocks, commands and events (`logs.run.Run`);
- agents: `agent.controller.decide` again for every command (36,000 at 50 Hz x 12 x 60 s);
- world: `simulator.model.WorldModel` stepped through the 3,000 ticks, every pose cell compared;
- verify: the whole `mosquito verify`, with 1 worker and with 2 (forked) workers; with
  workers the world is re-integrated in this process while they re-run the agents, so on
  free cores it takes about decode + (agents + world) / 2.

Figures: wall seconds, the speed-up over real time (60 s / wall), microseconds per re-executed
command. Goal: >= 50x faster than real time.

    .venv/bin/python bench/bench_verify.py [--log PATH] [--agents 12] [--duration 60]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.report import Row, report  # noqa: E402


def timed(fn, *args, **kw):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0, time.process_time() - c0


def record(path: Path, agents: int, duration: float) -> dict:
    from simulator.launcher import RunOptions, run

    return run(RunOptions(scenario="fig5", agents=agents, seed=1, duration=duration,
                          record=path), log=io.StringIO())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", type=Path, default=None, help="an existing recording to verify")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()

    from logs.reader import open_log
    from logs.run import Run
    from logs.verify import VERIFIED, _run_facts, check_guardians, check_world, verify

    def load_run(log) -> Run:
        run = Run(log)
        run.load(*VERIFIED)
        _ = run.pose_cells, run.clocks, run.commands_by_guardian  # the indexes verify uses
        return run

    def check_agents(run: Run, scenario) -> dict[int, dict]:
        return check_guardians(sorted(run.commands_by_guardian), run, scenario)

    with tempfile.TemporaryDirectory() as tmp:
        path = args.log
        if path is None:
            path = Path(tmp) / "run.mcap"
            t0 = time.perf_counter()
            s = record(path, args.agents, args.duration)
            print(f"recorded {s['ticks']} ticks x {s['agents']} agents in "
                  f"{time.perf_counter() - t0:.1f} s ({s['ticks_per_s']:.0f} ticks/s)")
        log, t_open, _ = timed(open_log, path)
        sim_s = None
        n, t_read, _ = timed(lambda: sum(1 for _ in log.messages()))
        run, t_dec, c_dec = timed(load_run, log)
        scenario, seed, mode, _ = _run_facts(run)
        ticks = max(run.clocks) + 1 if run.clocks else 0
        sim_s = ticks * scenario.timing.dt
        cmds = sum(len(v) for v in run.commands_by_guardian.values())
        _, t_agents, c_agents = timed(check_agents, run, scenario)
        _, t_world, c_world = timed(check_world, run, scenario, int(seed))
        r1, t_v1, c_v1 = timed(verify, open_log(path), 1)
        r2, t_v2, _ = timed(verify, open_log(path), 2)
        assert r1["ok"] and r2["ok"], (r1["mismatches"], r2["mismatches"])

    def row(name, wall, cpu=None, extra=""):
        c = f"{cpu:7.2f} s cpu" if cpu is not None else " " * 14
        print(f"  {name:<22}{wall:7.2f} s wall {c}  {sim_s / wall:7.1f}x real time  {extra}")

    print(f"{log.size / 1e6:.1f} MB, {n} messages, {cmds} commands, {ticks} ticks = {sim_s:.0f} s "
          f"simulated ({mode}); {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    row("read (baseline)", t_open + t_read)
    row("decode + index", t_dec, c_dec)
    row("agents (decide)", t_agents, c_agents, f"{t_agents / cmds * 1e6:.0f} us/command")
    row("world (WorldModel)", t_world, c_world, f"{t_world / ticks * 1e6:.0f} us/tick")
    row("verify, 1 worker", t_v1, c_v1)
    row("verify, 2 workers", t_v2)
    best = min(t_v1, t_v2)
    print(f"verify is {sim_s / best:.1f}x faster than real time; goal 50x: "
          f"{'met' if sim_s / best >= 50 else 'NOT met'}")
    t_base = t_open + t_read
    report("verify", [
        Row("read every message (baseline)", t_base, "s"),
        Row("verify, 1 worker, vs read", t_v1, "s", t_base),
        Row("verify, 2 workers, vs 1 worker", t_v2, "s", t_v1),
        Row("agents: decide again", t_agents / cmds * 1e6, "us/command"),
        Row("world: WorldModel again", t_world / ticks * 1e6, "us/tick"),
        Row(f"verify speed, best, {sim_s:.0f} s run", sim_s / best, "x real time",
            goal=">= 50x", met=sim_s / best >= 50),
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())

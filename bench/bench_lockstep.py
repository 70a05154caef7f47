"""Lockstep ticks per second of the swarm runtime against a bare-Zenoh barrier, in one run.

For each N in (4, 12, 24, 50) by default:

- runtime: `mosquito run --scenario fig5 --agents N` in lockstep (router in the launcher, the
  world, N agent processes running perception + eq. (13)); ticks/s as the world measures it from
  tick 0 to run_end (start-up excluded);
- naive: `bench/naive_barrier.py`: one message per body per tick, trivial agents that reply to a
  tick message, the world waits for N replies; same topology (router + clients);
- bare: the runtime again, with `bench/null_law_agent.py` (the real agent process deciding with
  the central force of eq. (9) alone instead of perception + eq. (13)): what the transport and
  the runtime cost without the control law.

Goals: N = 12 at least as fast as the naive barrier; N = 50 at >= 50 ticks/s.

    .venv/bin/python bench/bench_lockstep.py [--agents 4 12 24 50] [--ticks 600] [--repeat 1]
"""

from __future__ import annotations

import argparse
import datetime
import io
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

# the code measured: this checkout, or the tree named by $MOSQUITO_TREE (bench/bench_goals.py
# measures a baseline commit with the same script)
ROOT = Path(os.environ.get("MOSQUITO_TREE") or Path(__file__).resolve().parent.parent)
sys.path.insert(0, str(ROOT))

from agent.transport import free_tcp_port, make_config, open_session  # noqa: E402
from bench.report import Row, report  # noqa: E402
from simulator.launcher import RunOptions, run  # noqa: E402

NULL_LAW = (str(ROOT / "bench" / "null_law_agent.py"),)


def runtime(n: int, ticks: int, program: tuple[str, ...] = ("-m", "agent")) -> dict:
    summary = run(RunOptions(scenario="fig5", agents=n, seed=1, duration=ticks * 0.02,
                             agent_program=program), log=io.StringIO())
    return {"ticks_per_s": summary["ticks_per_s"], "ticks": summary["ticks"],
            "lost": summary["agents_lost"], "startup_s": summary["startup_s"]}


def naive(n: int, ticks: int) -> dict:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(make_config("router", listen=[ep]))
    script = str(ROOT / "bench" / "naive_barrier.py")
    swarm = f"b{os.getpid()}-{n}"
    agents = [subprocess.Popen([sys.executable, script, "agent", "--connect", ep, "--id", str(i),
                                "--swarm", swarm], start_new_session=True)
              for i in range(n)]
    try:
        out = subprocess.run([sys.executable, script, "world", "--connect", ep, "--agents",
                              str(n), "--ticks", str(ticks), "--swarm", swarm],
                             capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            raise SystemExit(f"naive barrier failed: {out.stderr[-1000:]}")
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        for a in agents:
            try:
                a.wait(timeout=10)
            except subprocess.TimeoutExpired:
                a.kill()
        router.close()


def machine() -> str:
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.node()}: {os.cpu_count()} cores ({cpu}), Python "
            f"{platform.python_version()}, load average {load:.1f} at start")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[4, 12, 24, 50])
    ap.add_argument("--ticks", type=int, default=600, help="ticks per measurement (N <= 12)")
    ap.add_argument("--repeat", type=int, default=1, help="measurements per point (best kept)")
    a = ap.parse_args()
    print(f"# lockstep benchmark, {datetime.date.today()}, {machine()}")
    print("| N | runtime ticks/s | naive barrier ticks/s | runtime / naive "
          "| runtime, bare eq. (9), ticks/s | bare / naive |")
    print("|---|---|---|---|---|---|")
    rows = {}
    figures = []
    for n in a.agents:
        ticks = a.ticks if n <= 12 else max(150, a.ticks * 12 // n)
        best_rt = best_nv = best_null = 0.0
        for _ in range(a.repeat):  # interleaved, so a change of load hits all three alike
            rt = runtime(n, ticks)
            assert rt["ticks"] == ticks and not rt["lost"], rt
            best_rt = max(best_rt, rt["ticks_per_s"])
            best_nv = max(best_nv, naive(n, ticks)["ticks_per_s"])
            best_null = max(best_null, runtime(n, ticks, NULL_LAW)["ticks_per_s"])
        rows[n] = (best_rt, best_nv)
        goal, met = "", None
        if n == 12:
            goal, met = "ratio >= 1", best_rt >= best_nv
        elif n == 50:
            goal, met = ">= 50 ticks/s", best_rt >= 50
        figures += [Row(f"runtime vs naive barrier, N = {n}", best_rt, "ticks/s", best_nv,
                        goal=goal, met=met),
                    Row(f"bare eq. (9) vs naive barrier, N = {n}", best_null, "ticks/s", best_nv)]
        print(f"| {n} | {best_rt:.0f} | {best_nv:.0f} | {best_rt / best_nv:.2f} | "
              f"{best_null:.0f} | {best_null / best_nv:.2f} |", flush=True)
    if 12 in rows:
        rt, nv = rows[12]
        print(f"goal N = 12: runtime {rt:.0f} vs naive {nv:.0f} ticks/s: "
              f"{'met' if rt >= nv else 'NOT met'} (ratio {rt / nv:.2f})")
    if 50 in rows:
        print(f"goal N = 50: {rows[50][0]:.0f} ticks/s >= 50: "
              f"{'met' if rows[50][0] >= 50 else 'NOT met'}")
    report("lockstep", figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run every benchmark, each in its own process, and print one table of their key figures.

Each `bench/<file>.py` runs as a subprocess with modest sizes (about 6-8 minutes in all on 2 idle
cores; `--quick` about 2-3) and reports its rows through `bench/report.py` into a JSON-lines file
named here. The soak is in the default set, cut to 60 s (20 s with `--quick`). A benchmark that
fails (exit code, timeout) is a FAILED row with its last stderr line, and the exit code is 1.
The benchmarks' own output goes to stderr as they run, the table to stdout.

    .venv/bin/python bench/run_all.py [--quick] [--only lockstep verify ...]
        [--args lockstep "--agents 4 12 --ticks 200"] [--list] [--quiet] [--timeout 1200]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from bench.report import JSONL_ENV, table  # noqa: E402

# name: (script, default arguments, --quick arguments)
BENCHMARKS: dict[str, tuple[str, str, str]] = {
    "lockstep": ("bench_lockstep.py", "--agents 4 12 50 --ticks 300", "--agents 12 --ticks 200"),
    "verify": ("bench_verify.py", "--duration 30", "--duration 10"),
    "batch": ("bench_batch.py", "--grid 20 --trials 1000",
              "--reference 4 --engine 200 --grid 8 --trials 200"),
    "recorder": ("bench_recorder.py", "--publishers 4 --messages 50000",
                 "--publishers 2 --messages 20000"),
    "gs_latency": ("bench_gs_latency.py", "--duration 8 --repeat 2", "--duration 4 --repeat 1"),
    "foxglove": ("bench_foxglove.py", "--duration 10 --repeat 2",
                 "--duration 5 --repeat 1 --export-duration 10"),
    "soak": ("soak.py", "--duration 60 --every 2", "--duration 20 --every 1"),
    "agent_tick": ("bench_agent_tick.py", "--duration 6", "--duration 3 --repeat 1"),
    "transport_floor": ("bench_transport_floor.py", "--seconds 8 --repeat 2",
                        "--seconds 4 --repeat 1"),
}


_TERM = [False]  # set by SIGTERM: stop the running benchmark, run no more


def _on_term(_signum, _frame) -> None:
    _TERM[0] = True


def command(name: str, args: list[str]) -> list[str]:
    return [sys.executable, str(HERE / BENCHMARKS[name][0]), *args]


def _pump(stream, quiet: bool, last: list[str]) -> None:
    """Echo a child's stderr to ours (unless quiet), keeping its last non-blank line."""
    for line in stream:
        if line.strip():
            last[0] = line.strip()
        if not quiet:
            sys.stderr.write(line)
            sys.stderr.flush()


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT to the benchmark's process group, then SIGKILL if it has not ended in 10 s."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


def _wait(proc: subprocess.Popen, t0: float, timeout: float) -> str:
    """Wait for the benchmark: "" when it exits with 0, else what went wrong."""
    while True:
        try:
            code = proc.wait(timeout=0.5)
            return f"exit {code}" if code else ""
        except subprocess.TimeoutExpired:
            if _TERM[0]:
                return "stopped by SIGTERM"
            if time.monotonic() - t0 > timeout:
                return f"timed out after {timeout:g} s"


def run_one(name: str, args: list[str], timeout: float, quiet: bool) -> list[dict]:
    """Run one benchmark; its rows, then a wall-time row or a FAILED row."""
    with tempfile.TemporaryDirectory(prefix=f"bench-{name}-") as tmp:
        jsonl = Path(tmp) / "rows.jsonl"
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{JSONL_ENV: str(jsonl)})
        cmd = command(name, args)
        print(f"\n=== {name}: {shlex.join(cmd)}", file=sys.stderr, flush=True)
        last = [""]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, cwd=HERE.parent, env=env, text=True,
                                stdout=subprocess.DEVNULL if quiet else sys.stderr,
                                stderr=subprocess.PIPE, start_new_session=True)
        pump = threading.Thread(target=_pump, args=(proc.stderr, quiet, last), daemon=True)
        pump.start()
        try:
            failure = _wait(proc, t0, timeout)
        finally:
            _stop(proc)  # also on KeyboardInterrupt: the benchmark never outlives run_all
        pump.join(timeout=5)
        wall = time.monotonic() - t0
        rows = []
        if jsonl.exists():
            rows = [json.loads(line) for line in jsonl.read_text().splitlines() if line.strip()]
    if failure:
        why = f"{failure}: {last[0]}" if last[0] else failure
        rows.append({"benchmark": name, "figure": "FAILED", "goal": why[:160]})
    rows.append({"benchmark": name, "figure": "wall time of the benchmark", "value": wall,
                 "unit": "s"})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=list(BENCHMARKS), metavar="NAME",
                    help=f"run only these ({', '.join(BENCHMARKS)})")
    ap.add_argument("--quick", action="store_true", help="the smaller sizes")
    ap.add_argument("--args", nargs=2, action="append", default=[], metavar=("NAME", "ARGS"),
                    help="the arguments of benchmark NAME instead of its defaults")
    ap.add_argument("--timeout", type=float, default=1200.0, help="per benchmark [s]")
    ap.add_argument("--list", action="store_true", help="print the commands, run nothing")
    ap.add_argument("--quiet", action="store_true", help="do not echo the benchmarks' output")
    a = ap.parse_args()
    given = {}
    for name, args in a.args:
        if name not in BENCHMARKS:
            ap.error(f"--args: unknown benchmark {name!r} (one of {', '.join(BENCHMARKS)})")
        given[name] = shlex.split(args)
    plan = {name: given.get(name, shlex.split(BENCHMARKS[name][2 if a.quick else 1]))
            for name in (a.only or BENCHMARKS)}
    if a.list:
        for name, args in plan.items():
            print(f"{name:12s} {shlex.join(command(name, args))}")
        return 0
    rows: list[dict] = []
    t0 = time.monotonic()
    signal.signal(signal.SIGTERM, _on_term)
    # started in the background of a shell, SIGINT is ignored, and the benchmarks would inherit
    # that: they are stopped by SIGINT, so they get Python's default handling of it
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        for name, args in plan.items():
            if _TERM[0]:
                break
            rows += run_one(name, args, a.timeout, a.quiet)
    except KeyboardInterrupt:
        rows.append({"benchmark": "run_all", "figure": "FAILED", "goal": "interrupted"})
    failed = sorted({r["benchmark"] for r in rows if r["figure"] == "FAILED"})
    print(f"\n# benchmarks, {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f} at the end, {time.monotonic() - t0:.0f} s in all"
          f"{' (--quick)' if a.quick else ''}")
    print("ratio = value / baseline (both measured in the same run)\n")
    print(table(rows))
    if failed:
        print(f"\nFAILED: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

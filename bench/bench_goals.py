"""The runtime's goals table (issue 13): every figure for a baseline commit and for this checkout,
measured in one run, side by side.

The baseline is checked out as a temporary git worktree (`--baseline`, default: the commit
before the runtime work). Each figure comes from the benchmark that owns it, run once for the
baseline and once for this checkout, one after the other, so that both see the same machine:

- lockstep ticks/s at N = 12, 50, 100 and the ratio to the naive bare-Zenoh barrier measured in
  the same invocation (`bench_lockstep.py`);
- real time at 50 Hz, N = 12 (CPU per guardian per tick, resident memory per guardian) and N = 50
  (the world's tick period p99), both with the recorder (`soak.py`);
- `mosquito verify` of one 60 s, 12-guardian lockstep log (recorded once, by this checkout), 2
  workers (`bench_verify.py`, each tree's own);
- ground station latency, 5 vehicles at 120 Hz, with its no-agent baseline (`bench_gs_latency.py`);
- the Monte Carlo engine at dt = 2 ms on the Fig. 5 cell Gamma 0.9, N 12, R_min 1, v_max 2
  (rho_a = u_max = 1), trials/s of process CPU (`bench_batch.py --fine-only`, each tree's own;
  the baseline's engine runs the same cell through the same API).

Scripts that take `$MOSQUITO_TREE` (lockstep, soak, gs_latency) are this checkout's, pointed at
the tree measured; the others are the tree's own. Every child process of a figure runs with its
working directory and PYTHONPATH in the tree measured, so `python -m agent` is that tree's agent.
About 20-30 minutes on 2 idle cores. The table is printed as Markdown, ready for
docs/runtime.md; `--json FILE` also writes every row.

    .venv/bin/python bench/bench_goals.py [--baseline COMMIT] [--only lockstep soak ...]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from bench.report import JSONL_ENV, fmt  # noqa: E402

BASELINE = "293c6e4"
"""the last commit before the runtime work of issue 13"""


@dataclass(frozen=True)
class Job:
    """One benchmark invocation, made once per tree."""

    name: str
    script: str
    args: tuple[str, ...]
    own: bool = False
    """run the tree's own copy of the script (it does not take $MOSQUITO_TREE)"""
    stdout: str | None = None
    """the figure name of a job that prints one number on stdout instead of report rows"""


def jobs(log: Path) -> list[Job]:
    return [
        Job("lockstep", "bench_lockstep.py", ("--agents", "12", "50", "100", "--ticks", "300")),
        Job("soak12", "soak.py", ("--agents", "12", "--duration", "40", "--every", "1")),
        Job("soak50", "soak.py", ("--agents", "50", "--duration", "30", "--every", "2")),
        Job("verify", "bench_verify.py", ("--log", str(log)), own=True),
        Job("gs", "bench_gs_latency.py", ("--duration", "8", "--repeat", "2")),
        Job("batch", "bench_batch.py", ("--fine-only", "{tree}", "0.9", "1000"),
            stdout="engine at dt = 2 ms"),
    ]


@dataclass(frozen=True)
class Figure:
    """A row of the table: which job's row gives it, how it is shown, its goals."""

    label: str
    job: str
    figure: str
    """the start of the benchmark row's figure name"""
    show: str
    """value | value+ratio | value+baseline | realtime (60 s / value)"""
    unit: str
    goal: str
    moonshot: str = ""


FIGURES = [
    Figure("N = 12 lockstep ticks/s (ratio to the naive barrier)", "lockstep",
           "runtime vs naive barrier, N = 12", "value+ratio", "ticks/s", "ratio >= 1.0",
           "ratio >= 2.0"),
    Figure("N = 50 lockstep ticks/s", "lockstep", "runtime vs naive barrier, N = 50", "value",
           "ticks/s", ">= 50", ">= 100"),
    Figure("N = 100 lockstep ticks/s", "lockstep", "runtime vs naive barrier, N = 100",
           "value", "ticks/s", "completes", ">= 50"),
    Figure("CPU per guardian per tick, real time 50 Hz, N = 12", "soak12",
           "CPU per guardian per tick", "value", "ms", "<= 0.3", "<= 0.15"),
    Figure("resident memory per guardian process", "soak12", "resident memory per guardian",
           "value", "MiB", "<= 45"),
    Figure("real time N = 50 at 50 Hz: tick period p99", "soak50", "tick period p99", "value",
           "ms", "< 30"),
    Figure("`mosquito verify`, 60 s 12-guardian log, 2 workers", "verify",
           "verify, 2 workers", "realtime", "x real time", ">= 50", ">= 100"),
    Figure("ground station, 5 vehicles 120 Hz, mocap in to serial out, p50 (no-agent "
           "baseline)", "gs", "NatNet -> serial, 5 vehicles, 120 Hz, p50", "value+baseline",
           "ms", "<= 1.5"),
    Figure("Monte Carlo engine, dt = 2 ms, Fig. 5 cell, trials/s per process", "batch",
           "engine at dt = 2 ms", "value", "trials/s", ">= 2,100", ">= 5,000"),
]


def run_job(job: Job, tree: Path, timeout: float) -> list[dict]:
    """Run `job` against `tree`; its report rows (an error row if it failed)."""
    with tempfile.NamedTemporaryFile(suffix=".jsonl", delete=False) as f:
        jsonl = Path(f.name)
    env = {**os.environ, JSONL_ENV: str(jsonl), "MOSQUITO_TREE": str(tree),
           "PYTHONPATH": str(tree)}
    script = (tree if job.own else ROOT) / "bench" / job.script
    args = [x.replace("{tree}", str(tree)) for x in job.args]
    t0 = time.monotonic()
    out = None
    try:
        out = subprocess.run([sys.executable, str(script), *args], cwd=tree, env=env,
                             capture_output=True, text=True, timeout=timeout)
        err = None if out.returncode == 0 else (out.stderr.strip().splitlines() or ["?"])[-1]
    except subprocess.TimeoutExpired:
        err = f"timed out after {timeout:.0f} s"
    rows = [json.loads(line) for line in jsonl.read_text().splitlines() if line.strip()]
    jsonl.unlink()
    if job.stdout and out is not None and not err:  # "value digest" on stdout
        value, digest = out.stdout.split()[:2]
        rows = [{"figure": job.stdout, "value": float(value), "digest": digest}]
    print(f"  {job.name} on {tree.name}: {len(rows)} rows in {time.monotonic() - t0:.0f} s"
          + (f"; FAILED: {err}" if err else ""), file=sys.stderr, flush=True)
    return rows + ([{"figure": "FAILED", "value": err}] if err else [])


def pick(rows: list[dict], fig: Figure) -> dict | None:
    return next((r for r in rows if str(r.get("figure", "")).startswith(fig.figure)), None)


def shown(row: dict | None, fig: Figure) -> str:
    if row is None or row.get("value") is None:
        return "not measured"
    v = row["value"]
    if fig.show == "value+ratio":
        return f"{fmt(v)} ({fmt(row.get('ratio'), ratio=True)})"
    if fig.show == "value+baseline":
        return f"{fmt(v)} ({fmt(row.get('baseline'))})"
    if fig.show == "realtime":
        return fmt(60.0 / v) if isinstance(v, int | float) and v else "n/a"
    return fmt(v)


def worktree(commit: str, where: Path) -> Path:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(where),
                    commit], check=True, capture_output=True)
    return where


def record_log(path: Path) -> None:
    """A 60 s, 12-guardian lockstep log for verify, recorded by this checkout."""
    subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", "fig5", "--agents",
                    "12", "--seed", "1", "--duration", "60", "--record", str(path)],
                   cwd=ROOT, check=True, capture_output=True, timeout=900)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", default=BASELINE, help="the commit to compare with")
    ap.add_argument("--only", nargs="+", default=None, help="job names (lockstep soak12 ...)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--timeout", type=float, default=1800.0, help="per job [s]")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="mosquito-goals-") as tmp:
        base = worktree(a.baseline, Path(tmp) / f"baseline-{a.baseline}")
        trees = {"baseline": base, "now": ROOT}
        try:
            log = Path(tmp) / "verify60.mcap"
            todo = [j for j in jobs(log) if a.only is None or j.name in a.only]
            if any(j.name == "verify" for j in todo):
                print("recording the 60 s log for verify ...", file=sys.stderr, flush=True)
                record_log(log)
            rows: dict[str, dict[str, list[dict]]] = {k: {} for k in trees}
            for job in todo:
                for key, tree in trees.items():  # one after the other: the same machine
                    rows[key][job.name] = run_job(job, tree, a.timeout)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           capture_output=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    print(f"\n# runtime goals, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, load "
          f"average {os.getloadavg()[0]:.1f} at the end")
    print(f"| figure | {a.baseline} (before) | {head} + work tree (now) | unit | goal | "
          f"moonshot |")
    print("|---|---:|---:|---|---|---|")
    out = []
    for fig in FIGURES:
        if a.only is not None and fig.job not in a.only:
            continue
        b = pick(rows["baseline"].get(fig.job, []), fig)
        n = pick(rows["now"].get(fig.job, []), fig)
        print(f"| {fig.label} | {shown(b, fig)} | {shown(n, fig)} | {fig.unit} | {fig.goal} | "
              f"{fig.moonshot} |")
        out.append({"figure": fig.label, "baseline": b, "now": n, "unit": fig.unit,
                    "goal": fig.goal, "moonshot": fig.moonshot})
    digests = [(pick(rows[k].get("batch", []), FIGURES[-1]) or {}).get("digest") for k in trees]
    if all(digests):
        print(f"\nMonte Carlo outcomes of the two engines on the cell (1000 seeds) identical: "
              f"{'yes' if digests[0] == digests[1] else 'NO'}")
    if a.json:
        a.json.write_text(json.dumps({"baseline": a.baseline, "head": head, "figures": out,
                                      "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

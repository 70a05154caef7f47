"""Ground station software latency: NatNet datagram in -> serial frame bytes out. Same machine,
same run.

What is timed: `time.perf_counter_ns()` right after the ground station's `recvfrom` of mocap frame
k, to right after the `write` of a vehicle's channels frame computed from a command for frame k
(the station records it per command, `summary["latency"]`). The rig is `mosquito hil`: the
plant + fake Motive streaming NatNet 4.1 by UDP on loopback, the ground station, fake Arduinos
on ptys, five vehicles, mocap at 120 Hz (the paper's Fig. 7 chain, minus the radio).

- agents: frame -> poses per cell on Zenoh -> five guardian processes (`python -m agent`) ->
  commands on Zenoh -> sticks -> serial;
- baseline: the same rig with `--bypass-agents`: frame -> poses published -> a zero command per
  vehicle built in the station -> sticks -> serial (the bare UDP -> serial path).

Interleaved repeats (baseline, agents, baseline, ...); p50 and p99 of every command of every
repeat. Goal: p99 < 2 ms through the agents (the paper's hardware chain added about
170 ms). The figures depend on the machine's load: read them against the baseline.

    .venv/bin/python bench/bench_gs_latency.py [--rate 120] [--duration 8] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

# the code measured: this checkout, or the tree named by $MOSQUITO_TREE (bench/bench_goals.py
# measures a baseline commit with the same script)
ROOT = Path(os.environ.get("MOSQUITO_TREE") or Path(__file__).resolve().parent.parent)
sys.path.insert(0, str(ROOT))

from agent.config import (  # noqa: E402
    load_scenario,
    scenario_toml,  # noqa: E402
    with_overrides,
)
from bench.report import Row, report  # noqa: E402
from ground_station.hil.runner import Hil  # noqa: E402

GOAL_P99_MS = 2.0


def one_run(scenario_file: Path, rate: float, duration: float, bypass: bool, seed: int) -> dict:
    args = argparse.Namespace(scenario=str(scenario_file), seed=seed, duration=duration,
                              vehicles="testbed", rate=rate, multicast=False, no_intruder=False,
                              bypass_agents=bypass, logs=None, json=True, record=None)
    hil = Hil(args, log=open("/dev/null", "w"))  # noqa: SIM115
    with tempfile.TemporaryDirectory(prefix="bench-gs-") as tmp:
        hil.log_dir = Path(tmp)
        try:
            return hil.run()
        finally:
            hil.close()


def pooled(hist: np.ndarray, bin_ms: float = 0.1) -> dict:
    """p50 and p99 of pooled 0.1 ms histograms (upper bin edges: conservative to 0.1 ms)."""
    cum = np.cumsum(hist) / hist.sum()
    pct = {q: float((np.searchsorted(cum, q / 100) + 1) * bin_ms) for q in (50, 99)}
    return {"n": int(hist.sum()), "p50_ms": pct[50], "p99_ms": pct[99]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=120.0, help="mocap rate [Hz]")
    ap.add_argument("--duration", type=float, default=8.0, help="mission per run [s]")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--vehicles", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    scenario = with_overrides(load_scenario("testbed"), {"swarm.n": a.vehicles})
    hists: dict[str, np.ndarray] = {"baseline": np.zeros(0), "agents": np.zeros(0)}
    runs: dict[str, list[dict]] = {"baseline": [], "agents": []}
    with tempfile.TemporaryDirectory(prefix="bench-gs-scn-") as tmp:
        path = Path(tmp) / "scenario.toml"
        path.write_text(scenario_toml(scenario))
        for r in range(a.repeat):
            for name in ("baseline", "agents"):
                s = one_run(path, a.rate, a.duration, name == "baseline", seed=r)
                lat = s["latency"]
                runs[name].append({"n": lat["n"], "p50_ms": lat["p50_ms"],
                                   "p99_ms": lat["p99_ms"],
                                   "frames": s["natnet"].get("frames", 0),
                                   "missed": s["natnet"].get("frames_missed", 0)})
                h = np.asarray(lat["hist"], dtype=float)
                hists[name] = h if hists[name].size == 0 else hists[name] + h
                print(f"{name:8s} run {r}: n={lat['n']:5d}  p50 {lat['p50_ms']:.3f} ms  p99 "
                      f"{lat['p99_ms']:.3f} ms  max {lat['max_ms']:.3f} ms", file=sys.stderr,
                      flush=True)
    out = {"rate_hz": a.rate, "vehicles": a.vehicles, "duration_s": a.duration,
           "goal_p99_ms": GOAL_P99_MS, "runs": runs}
    for name in ("baseline", "agents"):
        out[name] = pooled(hists[name]) if hists[name].sum() else None
    if out["baseline"] and out["agents"]:
        out["p50_ratio"] = out["agents"]["p50_ms"] / out["baseline"]["p50_ms"]
        out["p99_ratio"] = out["agents"]["p99_ms"] / out["baseline"]["p99_ms"]
        out["goal_met"] = out["agents"]["p99_ms"] < GOAL_P99_MS
    if a.json:
        print(json.dumps(out))
    else:
        b, g = out["baseline"], out["agents"]
        print(f"NatNet -> serial, {a.vehicles} vehicles at {a.rate:g} Hz, {a.repeat} x "
              f"{a.duration:g} s each:")
        print(f"  baseline (no agents): p50 {b['p50_ms']:.3f} ms  p99 {b['p99_ms']:.3f} ms  "
              f"({b['n']} commands)")
        print(f"  through the agents:   p50 {g['p50_ms']:.3f} ms  p99 {g['p99_ms']:.3f} ms  "
              f"({g['n']} commands)")
        print(f"  ratio agents/baseline: p50 {out['p50_ratio']:.1f}x  p99 {out['p99_ratio']:.1f}x;"
              f" goal p99 < {GOAL_P99_MS} ms: {'met' if out['goal_met'] else 'NOT met'}")
    b, g = out["baseline"], out["agents"]
    rows = [Row("commands timed (none recorded)", 0, "commands")]
    if b and g:
        what = f"NatNet -> serial, {a.vehicles} vehicles, {a.rate:g} Hz"
        rows = [Row(f"{what}, p50 vs no agents", g["p50_ms"], "ms", b["p50_ms"]),
                Row(f"{what}, p99 vs no agents", g["p99_ms"], "ms", b["p99_ms"],
                    goal=f"p99 < {GOAL_P99_MS} ms", met=out["goal_met"]),
                Row("commands timed through the agents", g["n"], "commands")]
    report("gs_latency", rows, file=sys.stderr if a.json else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Monte Carlo engine speed: the batch engine against the plain one-trial loop, and Fig. 5 whole.

Measured in the same run:

- reference: `simulator.batch.run_reference`, one trial at a time, one guardian at a time
  through `agent.controller.decide` (what every agent process computes), the world's vehicle
  model and capture decision: the baseline;
- engine: `simulator.batch.simulate` on 1000 trials of the same Fig. 5 cell (N = 12,
  alpha = 0.5, Gamma = 0.9, R_min = 0.3 m, v_max = 1.2 m/s, the sweep's arrival window and
  hold); the outcomes of the reference's seeds are checked to be identical;
- fine step: 1000 trials of the cell R_min = 1.0 m, v_max = 2.0 m/s at dt = 2 ms (10 000
  ticks), against the same cell run by another checkout of the engine (`--baseline-root`, a
  subprocess; e.g. a git worktree of the previous commit) or, without one, the reference loop;
- map: the whole Fig. 5 map, 20 x 20 orbits x 1000 trials (the infeasible orbits of the grey
  region are skipped), on every core, as `mosquito sweep fig5 --gamma 0.9` runs it. Goal:
  under 60 s on this 2-core machine (for the whole 20 x 20 x 1000 map).

Figures: trials/s, guardian-steps/s (guardian-ticks integrated per second), the engine/reference
ratio, CPU seconds (process time of this process and its workers), and the map's wall time
against the goal. Other processes on the machine slow every figure alike; the ratios hold.

    .venv/bin/python bench/bench_batch.py [--reference 8] [--grid 20] [--trials 1000] [--gamma 0.9]
        [--fine 1000] [--baseline-root /path/to/old/checkout]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.report import Row, report  # noqa: E402


def cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def fine_cell(root: str, gamma: float, trials: int) -> tuple[float, float]:
    """Trials/s (process CPU) of the engine under `root` on the dt = 2 ms cell, and a digest of
    its outcomes (the first 15 hex digits of a SHA-256, as a float, to compare two engines)."""
    import hashlib

    sys.path.insert(0, root)
    import numpy as np

    from agent.config import load_scenario, with_overrides
    from simulator import batch, reproduce

    base = load_scenario("fig5", {"intruder.gamma": gamma})
    sc = with_overrides(base, reproduce.orbit_cell(base, 1.0, 2.0, reproduce.FIG_HOLD_S))
    sc = with_overrides(sc, {"timing.dt": 0.002})
    tr = batch.initial_trials(sc, batch.trial_seeds(0, trials))
    t0 = time.process_time()
    o = batch.simulate(sc, tr)
    rate = trials / (time.process_time() - t0)
    h = hashlib.sha256()
    for f in ("captured", "t_capture", "capturer", "t_encounter", "t_end"):
        h.update(np.ascontiguousarray(getattr(o, f)).tobytes())
    return rate, float(int(h.hexdigest()[:15], 16))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", type=int, default=8, help="trials of the plain loop")
    ap.add_argument("--engine", type=int, default=1000, help="trials of the engine's cell")
    ap.add_argument("--grid", type=int, default=20)
    ap.add_argument("--trials", type=int, default=1000, help="trials per orbit of the map")
    ap.add_argument("--gamma", type=float, default=0.9)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--fine", type=int, default=1000, help="trials of the dt = 2 ms cell")
    ap.add_argument("--baseline-root", default=None,
                    help="a checkout whose engine runs the dt = 2 ms cell as the baseline")
    a = ap.parse_args()

    import numpy as np

    from agent.config import load_scenario, with_overrides
    from simulator import batch, reproduce

    base = load_scenario("fig5", {"intruder.gamma": a.gamma})
    sc = with_overrides(base, reproduce.orbit_cell(base, 0.3, 1.2, reproduce.FIG_HOLD_S))
    n = sc.swarm.n
    print(f"Fig. 5 cell: N = {n}, alpha = {sc.alpha}, Gamma = {a.gamma}, R_min = 0.3 m, "
          f"v_max = 1.2 m/s, dt = {sc.timing.dt} s, hold {sc.timing.capture_hold_s} s; "
          f"{os.cpu_count()} cores")

    seeds = batch.trial_seeds(0, a.reference)
    t0 = time.perf_counter()
    ref = batch.Outcome.concat([batch.run_reference(sc, int(s)) for s in seeds])
    t_ref = time.perf_counter() - t0
    trials = batch.initial_trials(sc, batch.trial_seeds(0, a.engine))
    t0 = time.perf_counter()
    eng = batch.simulate(sc, trials)
    t_eng = time.perf_counter() - t0
    same = all(np.array_equal(getattr(ref, f), getattr(eng, f)[: a.reference], equal_nan=True)
               for f in ("captured", "t_capture", "capturer", "t_encounter", "t_end"))
    rows = [("reference (decide, one trial)", a.reference, ref.guardian_steps, t_ref),
            ("engine (batch of trials)", a.engine, eng.guardian_steps, t_eng)]
    print(f"\n{'':32s} {'trials':>7s} {'trials/s':>10s} {'guardian-steps/s':>17s}")
    for name, k, steps, t in rows:
        print(f"{name:32s} {k:7d} {k / t:10.1f} {steps / t:17.3g}")
    print(f"engine / reference: {(a.engine / t_eng) / (a.reference / t_ref):.0f}x trials/s, "
          f"{(eng.guardian_steps / t_eng) / (ref.guardian_steps / t_ref):.0f}x "
          f"guardian-steps/s; outcomes of the shared seeds identical: {same}")
    print(f"P_capture of the cell: {eng.k / eng.n:.3f} ({eng.k}/{eng.n})")

    fine_rate, fine_digest = fine_cell(str(ROOT), a.gamma, a.fine)
    if a.baseline_root:
        fine_base, base_digest = (float(x) for x in subprocess.run(
            [sys.executable, __file__, "--fine-only", a.baseline_root, str(a.gamma),
             str(a.fine)], capture_output=True, text=True, check=True).stdout.split())
        fine_ref = f"engine at {a.baseline_root}"
    else:
        fine_base, base_digest, fine_ref = a.reference / t_ref, fine_digest, "reference loop"
    print(f"\ndt = 2 ms cell (R_min 1.0, v_max 2.0), {a.fine} trials: {fine_rate:.0f} trials/s "
          f"(CPU), baseline ({fine_ref}) {fine_base:.0f}; outcomes identical: "
          f"{fine_digest == base_digest}")

    c0, t0 = cpu_s(), time.perf_counter()
    # the map alone: no refinement, and the screening and confirmation stages at their minimum
    # (2 trials per cell), so the figure stays the engine's speed over the grid
    r = reproduce.fig5(a.gamma, grid=a.grid, trials=a.trials, workers=a.workers, refine=0,
                       fresh_trials=2)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    cells = sum(x is not None for row in r["p_capture"] for x in row)
    total = cells * a.trials
    b = r["best"]
    print(f"\nFig. 5 map, Gamma = {a.gamma}: {a.grid} x {a.grid} grid, {cells} feasible orbits x "
          f"{a.trials} trials = {total} trials, N = {n}")
    cores = os.cpu_count() or 1
    print(f"wall {wall:.1f} s, CPU {cpu:.1f} s, {total / wall:.0f} trials/s; goal 60 s: "
          f"{wall / 60.0:.2f} of it (the reference loop would need "
          f"{total / (a.reference / t_ref) / 3600:.1f} h)")
    print(f"CPU / cores = {cpu / cores:.1f} s: the wall time on an otherwise idle machine "
          f"(load average now {os.getloadavg()[0]:.1f} on {cores} cores)")
    print(f"optimum P = {b['p']:.3f} at R_min = {b['r_min']:.3f} m, v_max = {b['v_max']:.3f} m/s "
          f"(eps {b['eps']:.3f}, omega {b['omega']:.3f})")
    whole = a.grid == 20 and a.trials == 1000
    report("batch", [
        Row("engine vs reference", a.engine / t_eng, "trials/s", a.reference / t_ref),
        Row("engine vs reference", eng.guardian_steps / t_eng, "guardian-steps/s",
            ref.guardian_steps / t_ref),
        Row("outcomes of the shared seeds identical", same, goal="identical", met=same),
        Row(f"Fig. 5 map, {a.grid} x {a.grid} x {a.trials}", wall, "s wall",
            goal="< 60 s" if whole else "< 60 s at 20 x 20 x 1000",
            met=wall < 60 if whole else None),
        Row("Fig. 5 map vs reference", total / wall, "trials/s", a.reference / t_ref),
        Row("Fig. 5 map, CPU / cores", cpu / cores, "s"),
        Row(f"dt = 2 ms cell vs {fine_ref}", fine_rate, "trials/s", fine_base, goal=">= 2100",
            met=fine_rate >= 2100),
    ])
    return 0 if same else 1


if __name__ == "__main__":
    if sys.argv[1:2] == ["--fine-only"]:  # the baseline engine's run, in its own process
        print(*fine_cell(sys.argv[2], float(sys.argv[3]), int(sys.argv[4])))
        sys.exit(0)
    sys.exit(main())

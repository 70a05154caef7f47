"""How much the Fig. 5 numbers depend on the modelling choices the paper leaves open.

For a few orbits of Fig. 5 (the optimum of each Gamma, a near-circular and a radial one), P_capture
with the project's defaults and with one choice changed at a time: the capture hold of
Definition 1, the tick dt, the pursuit gains b and c, K_center (how saturated eq. (9) is), the
intruder's arrival window and the guardians' sense of rotation. Same seeds everywhere (common
random numbers), 95 % Clopper-Pearson intervals. The table goes into docs/modelling.md.

    .venv/bin/python bench/sensitivity.py [--trials 2000] [--json out/sensitivity.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: (Gamma, R_min, v_max): the Fig. 5 optima, a near-circular orbit (Gamma 0.9), a radial one (0.5)
ORBITS = ((0.9, 0.066, 0.5), (0.9, 0.5, 0.75), (0.5, 0.132, 1.5), (0.5, 0.0, 2.0))

VARIANTS = {
    "defaults": {},
    "hold 1 s": {"timing.capture_hold_s": 1.0},
    "hold 3 s": {"timing.capture_hold_s": 3.0},
    "hold 8 s": {"timing.capture_hold_s": 8.0, "timing.duration_s": 30.0},
    "dt 0.01 s": {"timing.dt": 0.01},
    "dt 0.005 s": {"timing.dt": 0.005},
    "b 1": {"gains.b": 1.0},
    "b 6": {"gains.b": 6.0},
    "c 0.25": {"gains.c": 0.25},
    "c 0.9": {"gains.c": 0.9},
    "K_center 1000": {"gains.k_center": 1000.0},
    "K_center 10": {"gains.k_center": 10.0},
    "arrival +3 s later": "late",
    "arrival window 3 s wide": "wide",
    "all counter-clockwise": {"swarm.spin": "ccw"},
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    from agent.config import load_scenario
    from simulator import reproduce
    from simulator.sweep import run_cells

    started = time.perf_counter()
    base = load_scenario("fig5")
    cells, labels = [], []
    for gamma, r_min, v_max in ORBITS:
        sc = load_scenario("fig5", {"intruder.gamma": gamma})
        for name, change in VARIANTS.items():
            cell = reproduce.orbit_cell(sc, r_min, v_max, reproduce.FIG_HOLD_S)
            cell.update({"intruder.gamma": gamma, "intruder.v_t": None})
            lo, hi = cell["intruder.arrival_window_s"]
            if change == "late":
                cell["intruder.arrival_window_s"] = [lo + 3.0, hi + 3.0]
            elif change == "wide":
                cell["intruder.arrival_window_s"] = [lo, lo + 3.0]
            else:
                cell.update(change)
            cells.append(cell)
            labels.append((gamma, r_min, v_max, name))
    res = run_cells(base, cells, trials=a.trials, seed=a.seed, workers=a.workers,
                    desc="sensitivity")
    rows = []
    print(f"{'Gamma':>5s} {'R_min':>6s} {'v_max':>6s}  {'variant':26s} {'P':>6s}  95 % CI")
    for (gamma, r_min, v_max, name), r in zip(labels, res, strict=True):
        lo, hi = r.ci()
        rows.append({"gamma": gamma, "r_min": r_min, "v_max": v_max, "variant": name,
                     "k": r.k, "n": r.n, "p": r.p, "ci95": [lo, hi]})
        print(f"{gamma:5.2f} {r_min:6.3f} {v_max:6.3f}  {name:26s} {r.p:6.3f}  "
              f"[{lo:.3f}, {hi:.3f}]")
    print(f"{len(cells) * a.trials} trials in {time.perf_counter() - started:.0f} s")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"trials": a.trials, "seed": a.seed, "rows": rows},
                                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

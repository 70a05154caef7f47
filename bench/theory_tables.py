"""The tables of docs/theory.md ("What the tests found"), regenerated: Prop. 1 and Prop. 2.

Each table is printed as a settings line and the markdown the page holds; the work is
`simulator.propositions_report` (what) and `simulator.propositions` (the pursuit phase). The
defaults are the sizes the page quotes; the numbers depend only on --seed and the sizes.

    .venv/bin/python bench/theory_tables.py [--table prop1|delay|escape|critical|presets ...]
        [--seed 0] [--encounters 200] [--preset-encounters 400] [--directions 5] [--rounds 3]
        [--prop1-dt 1]

One process, one core: about 25 s for all five on the 2-core development machine (13 s of CPU;
the critical speeds take two thirds of it). The time of each table goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TABLES = ("prop1", "delay", "escape", "critical", "presets")


def _positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} must be at least 1")
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", action="append", choices=TABLES,
                    help="a table to print (repeatable); default: all")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random draws (default 0)")
    ap.add_argument("--encounters", type=_positive, default=200,
                    help="random encounters per cell of the escape table (default 200)")
    ap.add_argument("--preset-encounters", type=_positive, default=400,
                    help="random encounters per preset (default 400)")
    ap.add_argument("--directions", type=_positive, default=5,
                    help="entry directions of the critical speeds (default 5)")
    ap.add_argument("--rounds", type=_positive, default=3,
                    help="refinements of every threshold and critical speed (default 3)")
    ap.add_argument("--prop1-dt", type=float, default=1.0, metavar="MS",
                    help="the tick of the Prop. 1 thresholds [ms] (default 1)")
    a = ap.parse_args(argv)

    from simulator import propositions_report as report

    build = {
        "prop1": lambda: report.prop1_table(a.seed, rounds=a.rounds, dt=a.prop1_dt * 1e-3),
        "delay": lambda: report.delay_table(a.seed, rounds=a.rounds),
        "escape": lambda: report.escape_table(a.seed, encounters=a.encounters),
        "critical": lambda: report.critical_table(directions=a.directions, rounds=a.rounds),
        "presets": lambda: report.presets_table(a.seed, encounters=a.preset_encounters),
    }
    for name in a.table or TABLES:
        started = time.perf_counter()
        table = build[name]()
        print(f"{name}: {table.settings}\n\n{table.markdown()}\n", flush=True)
        print(f"{name}: {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Regenerate the reproduction figures of docs/reproduction.md (docs/img/*.png) and their JSON.

Runs exactly the documented sweeps, through the same code as the CLI:

    mosquito sweep fig5 --gamma 0.5 --json DATA/fig5_gamma0.5.json --plot IMG/fig5_gamma0.5.png
    mosquito sweep fig5 --gamma 0.9 --json DATA/fig5_gamma0.9.json --plot IMG/fig5_gamma0.9.png
    mosquito sweep fig6 --json DATA/fig6.json --plot IMG/fig6.png
    mosquito sweep testbed --json DATA/testbed.json --plot IMG/testbed.png
    mosquito sweep sensitivity --search --json DATA/sensitivity.json --plot IMG/sensitivity.png
    mosquito sweep fig5 --gamma 0.5 --v-hi 4 --json DATA/fig5_gamma0.5_wide.json
    mosquito sweep intruders --trials 500 --json DATA/intruders.json --plot IMG/intruders.png
    mosquito sweep alignment --json DATA/alignment.json --plot IMG/alignment.png
    mosquito sweep shape --json DATA/shape.json

The JSON files (with their full configuration and seed) go to DATA (default docs/data: they are
committed, so every number the README and docs/reproduction.md quote can be checked without a
rerun); the PNGs to IMG (default docs/img). About 40 minutes on 2 cores.

    .venv/bin/python bench/make_figures.py [--img docs/img] [--data docs/data] [--only fig5 ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

RUNS = {
    "fig5_gamma0.5": ["fig5", "--gamma", "0.5"],
    "fig5_gamma0.9": ["fig5", "--gamma", "0.9"],
    "fig6": ["fig6"],
    "testbed": ["testbed"],
    "sensitivity": ["sensitivity", "--search"],
    "fig5_gamma0.5_wide": ["fig5", "--gamma", "0.5", "--v-hi", "4"],  # JSON only
    "intruders": ["intruders", "--trials", "500"],
    "alignment": ["alignment"],
    "shape": ["shape"],  # JSON only
}
#: runs whose JSON the report quotes but whose picture it does not show
NO_PLOT = {"fig5_gamma0.5_wide", "shape"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--img", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--data", type=Path, default=ROOT / "docs" / "data")
    ap.add_argument("--only", nargs="*", choices=sorted(RUNS), default=None)
    a = ap.parse_args()

    from agent.cli import main as cli

    for name, argv in RUNS.items():
        if a.only and name not in a.only:
            continue
        full = ["sweep", *argv, "--json", str(a.data / f"{name}.json")]
        if name not in NO_PLOT:
            full += ["--plot", str(a.img / f"{name}.png")]
        print("mosquito " + " ".join(full), flush=True)
        code = cli(full)
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())

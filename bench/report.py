"""The key figures of a benchmark as one table, and as JSON lines for `bench/run_all.py`.

A benchmark ends with `report(name, rows)`. A row is a figure, its value and unit, the baseline
measured in the same run (if any), the ratio value / baseline, and the goal. The table is
printed; when the environment variable named by `JSONL_ENV` names a file, every row is also
appended to it as one JSON object. Standard library only: it works while a package
does not import.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import asdict, dataclass
from typing import TextIO

JSONL_ENV = "MOSQUITO_BENCH_JSONL"
COLUMNS = ("benchmark", "figure", "value", "unit", "baseline", "ratio", "goal")


@dataclass(frozen=True)
class Row:
    """One figure of a benchmark."""

    figure: str
    value: float | int | str | None
    unit: str = ""
    baseline: float | int | None = None
    """The same figure measured for the baseline in the same run."""
    ratio: float | None = None
    """value / baseline unless given (e.g. a median of per-repeat ratios)."""
    goal: str = ""
    met: bool | None = None
    """Whether the goal is met; None when there is no goal or it does not apply to this run."""


def _number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def record(bench: str, row: Row) -> dict:
    """The row as a JSON-able dict, its ratio filled in from value and baseline."""
    d = {"benchmark": bench, **asdict(row)}
    if d["ratio"] is None and _number(row.value) and _number(row.baseline) and row.baseline:
        d["ratio"] = row.value / row.baseline
    return d


def fmt(x, ratio: bool = False) -> str:
    """A cell: about three significant digits, thousands separated, blank for None."""
    if x is None:
        return ""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}"
    if not isinstance(x, float) or not math.isfinite(x):
        return str(x)
    a = abs(x)
    if ratio and a < 10:
        return f"{x:.2g}" if a < 0.1 else f"{x:.2f}"
    if a >= 100:
        return f"{x:,.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    return f"{x:#.3g}"


def cells(rec: dict) -> dict[str, str]:
    """The printed cells of one record (a dict as `record` makes)."""
    goal = rec.get("goal") or ""
    if rec.get("met") is not None:
        goal = f"{goal}: {'met' if rec['met'] else 'NOT met'}"
    return {"benchmark": rec.get("benchmark", ""), "figure": rec.get("figure", ""),
            "value": fmt(rec.get("value")), "unit": rec.get("unit") or "",
            "baseline": fmt(rec.get("baseline")), "ratio": fmt(rec.get("ratio"), ratio=True),
            "goal": goal}


def table(records: list[dict], columns: tuple[str, ...] = COLUMNS) -> str:
    """A Markdown table of records, columns padded to line up."""
    body = [cells(r) for r in records]
    width = {c: max([len(c), *(len(b[c]) for b in body)]) for c in columns}
    right = {"value", "baseline", "ratio"}

    def line(values: dict[str, str]) -> str:
        return "| " + " | ".join(values[c].rjust(width[c]) if c in right else
                                 values[c].ljust(width[c]) for c in columns) + " |"

    rule = "|" + "|".join("-" * (width[c] + 1) + (":" if c in right else "-")
                          for c in columns) + "|"
    return "\n".join([line({c: c for c in columns}), rule, *(line(b) for b in body)])


def report(bench: str, rows: list[Row], file: TextIO | None = None) -> list[dict]:
    """Print the rows of benchmark `bench` as a table (to stdout unless `file`) and append
    them to the JSON-lines file named by $MOSQUITO_BENCH_JSONL, if set. Returns the records."""
    records = [record(bench, r) for r in rows]
    out = sys.stdout if file is None else file
    print(f"\n{bench}: key figures", file=out)
    print(table(records, COLUMNS[1:]), file=out, flush=True)
    path = os.environ.get(JSONL_ENV)
    if path:
        with open(path, "a", encoding="utf-8") as f:
            for r in records:
                f.write(json.dumps(r) + "\n")
    return records

"""The tables of docs/theory.md at a tiny size: their layout is the page's, their numbers obey
the propositions (Prop. 1's Gamma = 1, the bound of Prop. 2's proof), the command prints them.

`tests/agent/test_propositions.py` checks the propositions themselves with the same functions.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent import theory
from simulator import propositions as prop
from simulator import propositions_report as report

ROOT = Path(__file__).resolve().parents[2]
PAGE = (ROOT / "docs" / "theory.md").read_text()


def _in_the_page(table: report.Table) -> None:
    """The header and the rule are the page's, every row has one cell per column."""
    lines = table.markdown().splitlines()
    assert "\n".join(lines[:2]) in PAGE, f"{table.name}: not the layout of docs/theory.md"
    assert len(lines) == 2 + len(table.rows)
    for line in lines:
        assert line.startswith("| ") or line.startswith("|---")
        assert line.count("|") == len(table.header) + 1


def test_refine_brackets_the_first_event_on_every_row():
    lo, hi = prop.refine(lambda g: g >= np.array([[0.3], [1.7]]), np.zeros(2), np.full(2, 2.0),
                         rounds=3, points=11)
    assert np.all(lo < [0.3, 1.7]) and np.all(hi >= [0.3, 1.7])
    assert np.allclose(hi - lo, 2.0 / 10**3)
    with pytest.raises(ValueError, match="no event up to 2"):
        prop.refine(lambda g: g > 5, 0.0, 2.0, rounds=1)


def test_prop1_table_nothing_is_captured_below_gamma_one():
    table = report.prop1_table(seed=4, rounds=1)
    _in_the_page(table)
    assert table.rows[0][:2] == ("0.99", "1, 3, 10, 30, 100")  # equal results share a row
    assert len(table.rows) == 4
    assert np.all(table.data["hi"] >= 1.0)  # Prop. 1: the smallest Gamma captured
    assert np.all(table.data["hi"] - table.data["lo"] == pytest.approx(2.1 / 40))


def test_delay_table_no_gains_beat_the_delayed_bound():
    table = report.delay_table(seed=4, rounds=1)
    _in_the_page(table)
    bound = theory.gamma_prop1_delay(6.0, 0.6, 0.4, [0.17, 0.0, 0.17])  # the testbed's
    assert np.all(table.data["hi"] >= bound)
    assert table.data["hi"][2] > table.data["hi"][1]  # the delay costs the testbed's gains


def test_escape_table_prop2_as_stated_fails_only_below_the_limit_of_eq3():
    table = report.escape_table(seed=5, encounters=8)
    again = report.escape_table(seed=5, encounters=8)
    assert table.markdown() == again.markdown()  # deterministic for a seed
    _in_the_page(table)
    frac = table.data["fraction"]
    assert frac.shape == (5, 6)
    assert np.all(frac[-1] == 0)  # c / c_max = 0.99: within v0 nothing escapes
    assert frac[0, 0] > 0.5  # c / c_max = 0.1, b = 0.01: most escape
    assert np.all(frac[:, -1] == 0)  # strong damping keeps every one
    assert table.rows[-1][1].startswith("0 (")


def test_critical_table_is_never_below_the_proofs_bound():
    table = report.critical_table(directions=2, rounds=1, points=13)
    _in_the_page(table)
    bound = np.sqrt(np.array(report.GAIN_FRACS))  # sqrt(c rho_a / u_max) in units of v0
    assert table.data["bound"] == pytest.approx(bound)
    # every grid speed up to the bound was captured in every direction: the first escape is
    # above it (the bracket is 0.25 v0 wide here, so its lower end may be below)
    assert np.all(table.data["hi"] > bound[:, None, None])
    assert np.all(table.data["speed"] <= table.data["lo"].max(-1))
    assert [r[-1] for r in table.rows] == [f"{x:.3f}" for x in bound]


def test_presets_table_no_preset_loses_a_target_within_v0():
    table = report.presets_table(seed=6, encounters=8)
    _in_the_page(table)
    assert [r[0] for r in table.rows] == ["`fig5`", "`static`", "`testbed`"]
    assert np.all(table.data["fraction"] == 0) and np.all(table.data["sup"] < 1.0)


def test_the_command_prints_the_settings_and_the_table():
    out = subprocess.run([sys.executable, "bench/theory_tables.py", "--table", "prop1",
                          "--rounds", "1", "--seed", "4"], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    table = report.prop1_table(seed=4, rounds=1)
    assert out == f"prop1: {table.settings}\n\n{table.markdown()}\n\n"
    assert "seed 4" in table.settings and "dt = 1 ms" in table.settings

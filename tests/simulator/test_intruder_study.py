"""The several-intruders study of `simulator.intruder_study`: one straight intruder under the
paper's rule is the Fig. 5 cell bit for bit, every cell is a plain `simulate_multi` call on its
seeds, the numbers are consistent whatever they are (P(all) <= fraction <= P(any), intervals
hold their estimates, the rule's effect is the paired difference), and the CLI's contract."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.cli import main
from agent.config import load_scenario, with_overrides
from simulator import intruder_study as st
from simulator.batch import align_speeds, initial_trials, simulate, trial_seeds
from simulator.multi import simulate_multi
from simulator.reproduce import FIG_HOLD_S, orbit_cell
from simulator.stats import paired_difference

SHORT = {"timing.duration_s": 6.0}


@pytest.mark.parametrize("gamma", [0.5, 0.9])
def test_one_straight_intruder_under_the_paper_rule_is_the_fig5_cell(gamma):
    """The K = 1 straight/none cell is the scenario `reproduce.fig5` builds at that orbit, and
    gives the single-intruder engine's outcome trial by trial, under both criteria."""
    base = load_scenario("fig5")
    cell = st.study_cell(base, gamma, 1, "straight", "none")
    g = with_overrides(base, {"intruder.gamma": gamma, "intruder.v_t": None})
    fig5 = with_overrides(g, orbit_cell(g, *st.FIG5_OPTIMA[gamma], FIG_HOLD_S))
    assert with_overrides(base, cell) == fig5
    mine = st.run_study_cells(base, [cell], trials=80, seed=0, workers=1)[0]
    ref = simulate(fig5, initial_trials(fig5, trial_seeds(0, 80)), align=min(align_speeds(fig5)))
    assert mine["captured"].shape == (80, 1)
    assert np.array_equal(mine["captured"][:, 0], ref.captured)
    assert np.array_equal(mine["aligned"][:, 0], ref.aligned(align_speeds(fig5)[0]))
    assert ref.k > 0  # not vacuous


def test_the_reference_re_runs_the_fig5_seeds(monkeypatch):
    """`reference` flies K = 1 straight/none at the Gammas with a Fig. 5 optimum only, with the
    Fig. 5 sweeps' seed and trial count (made small here)."""
    monkeypatch.setattr(st, "FIG5_TRIALS", 50)
    base = load_scenario("fig5")
    (ref,) = st.reference(base, (0.3, 0.9), workers=1)
    assert (ref["gamma"], ref["trials"], ref["seed"]) == (0.9, 50, st.FIG5_SEED)
    sc = with_overrides(base, st.study_cell(base, 0.9, 1, "straight", "none"))
    out = simulate(sc, initial_trials(sc, trial_seeds(st.FIG5_SEED, 50)))
    assert ref["k_capture"] == out.k and ref["p_capture"] == out.k / 50


def test_every_gamma_flies_the_nearest_committed_fig5_optimum():
    assert st.study_orbit(0.3)["orbit_of_gamma"] == 0.5
    assert st.study_orbit(0.5)["orbit_of_gamma"] == 0.5
    assert st.study_orbit(0.7)["orbit_of_gamma"] == 0.5  # a tie goes to the lower Gamma
    assert st.study_orbit(1.2)["orbit_of_gamma"] == 0.9
    o = st.study_orbit(1.2)
    assert (o["r_min"], o["v_max"]) == st.FIG5_OPTIMA[0.9]


@pytest.fixture(scope="module")
def small():
    base = load_scenario("fig5", SHORT)
    return base, st.intruder_study(ks=(1, 2), strategies=("straight", "evasive", "decoy"),
                                   gammas=(0.5, 0.9), trials=40, base=base, workers=1,
                                   progress=False, with_reference=False)


def test_outputs_are_consistent(small):
    _, r = small
    assert len(r["cells"]) == 2 * 3 * 2 * 2 and len(r["assignment_effect"]) == 2 * 3 * 2
    for c in r["cells"]:
        assert c["bodies"] == (2 if c["strategy"] == "decoy" else 1) * c["k"]
        for crit in ("capture", "align"):
            x = c[crit]
            assert x["p_all"] <= x["mean_fraction"] <= x["p_any"]
            for m in ("all", "any", "fraction"):
                p = x["mean_fraction"] if m == "fraction" else x[f"p_{m}"]
                lo, hi = x[f"ci95_{m}"]
                assert 0.0 <= lo <= p <= hi <= 1.0
            for m in ("all", "any"):
                assert x[f"k_{m}"] == round(x[f"p_{m}"] * 40)
            if c["bodies"] == 1:
                assert x["p_all"] == x["mean_fraction"] == x["p_any"]
    assert max(c["capture"]["p_any"] for c in r["cells"]) > 0.3  # not vacuous
    assert any(c["capture"]["p_all"] < c["capture"]["p_any"] for c in r["cells"])
    json.dumps(r, allow_nan=False)


def test_a_cell_is_a_direct_simulate_multi_call_and_the_effect_is_paired(small):
    base, r = small
    v0 = align_speeds(base)[0]
    seeds = trial_seeds(r["seed"], r["trials"])
    outs = {}
    for c in r["cells"]:
        if c["gamma"] != 0.9 or c["k"] != 2:
            continue
        out = simulate_multi(with_overrides(base, c["overrides"]), seeds, align=v0)
        outs[c["strategy"], c["assignment"]] = out
        cap, al = c["capture"], c["align"]
        assert cap["k_all"] == int(out.all_captured().sum())
        assert cap["k_any"] == int(out.any_captured().sum())
        assert cap["mean_fraction"] == pytest.approx(float(out.fraction().mean()), abs=1e-12)
        assert al["k_all"] == int(out.aligned(v0).all(1).sum())
        assert al["k_any"] == int(out.aligned(v0).any(1).sum())
    e = next(x for x in r["assignment_effect"]
             if (x["gamma"], x["k"], x["strategy"]) == (0.9, 2, "decoy"))
    a, b = outs["decoy", "nearer"], outs["decoy", "none"]
    assert e["capture"]["all"] == paired_difference(a.all_captured(), b.all_captured())
    assert e["capture"]["any"] == paired_difference(a.any_captured(), b.any_captured())


def test_the_same_numbers_on_two_workers(small):
    base, r = small
    cells = [c["overrides"] for c in r["cells"] if c["gamma"] == 0.9 and c["k"] == 2][:2]
    one = st.run_study_cells(base, cells, trials=40, seed=0, workers=1)
    two = st.run_study_cells(base, cells, trials=40, seed=0, workers=2)
    for x, y in zip(one, two, strict=True):
        assert np.array_equal(x["captured"], y["captured"])
        assert np.array_equal(x["aligned"], y["aligned"])


def test_cli_writes_the_json_contract_and_the_figure(tmp_path, capsys):
    out, png = tmp_path / "i.json", tmp_path / "i.png"
    assert main(["sweep", "intruders", "--ks", "1,3", "--strategies", "straight,decoy",
                 "--gammas", "0.3", "--assignments", "nearer", "--trials", "20", "--workers",
                 "1", "--set", "timing.duration_s=4", "--json", str(out), "--plot",
                 str(png)]) == 0
    assert "P(all)/P(any)" in capsys.readouterr().out
    r = json.loads(out.read_text())
    assert r["figure"] == "intruders" and r["options"]["figure"] == "intruders"
    assert (r["ks"], r["strategies"], r["gammas"], r["assignments"]) == (
        [1, 3], ["straight", "decoy"], [0.3], ["nearer"])
    assert {"scenario", "seed", "trials", "seed_rule", "version"} <= set(r)
    assert r["reference"] == [] and r["assignment_effect"] == []  # no 0.3 optimum, one rule
    assert [c["bodies"] for c in r["cells"]] == [1, 2, 3, 6]
    assert r["strategy_params"]["decoy"]["delay_s"] > 0
    assert 0 < png.stat().st_size < 150_000
    assert main(["sweep", "intruders", "--ks", "1", "--strategies", "offset", "--gammas",
                 "0.9", "--assignments", "none", "--trials", "5", "--workers", "1", "--set",
                 "timing.duration_s=4", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["cells"][0]["strategy"] == "offset" and printed["cells"][0]["n_trials"] == 5


@pytest.mark.parametrize(("argv", "words"), [
    (["--strategies", "straight,bogus"], "unknown intruder strategy 'bogus'"),
    (["--ks", "0"], "every K must be a whole number >= 1"),
    (["--ks", "1.5"], "every K must be a whole number >= 1"),
    (["--assignments", "nearest"], "use none or nearer"),
    (["--gammas", "-1"], "every Gamma must be > 0"),
    (["--workers", "0"], "--workers = 0"),
])
def test_bad_arguments_are_refused_in_one_line(argv, words, capsys):
    assert main(["sweep", "intruders", "--trials", "2", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err


def test_load_sweep_reads_the_committed_study_as_arrays_over_its_grid():
    import json
    from pathlib import Path

    from simulator.results import load_sweep

    path = Path(__file__).resolve().parents[2] / "docs" / "data" / "intruders.json"
    raw = json.loads(path.read_text())
    sweep = load_sweep(path)
    cells, effect = sweep.cells, sweep.effect
    assert cells.shape == (len(raw["gammas"]), len(raw["strategies"]), len(raw["ks"]),
                           len(raw["assignments"]))
    for rec in raw["cells"]:
        ix = (list(cells.gamma).index(rec["gamma"]), list(cells.strategy).index(rec["strategy"]),
              list(cells.k).index(rec["k"]), list(cells.assignment).index(rec["assignment"]))
        assert cells.capture_p_all[ix] == rec["capture"]["p_all"]
        assert list(cells.align_ci95_any[ix]) == rec["align"]["ci95_any"]
    for rec in raw["assignment_effect"]:
        ix = (list(effect.gamma).index(rec["gamma"]),
              list(effect.strategy).index(rec["strategy"]), list(effect.k).index(rec["k"]))
        assert effect.capture_all_difference[ix] == rec["capture"]["all"]["difference"]

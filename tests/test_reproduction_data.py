"""The committed sweep results (docs/data/*.json) are what the report quotes.

Every table `bench/report_tables.py` prints from them must appear verbatim in
docs/reproduction.md, so no number there can drift from its JSON; each JSON carries the
configuration and seed it was made with, and is consistent with itself."""

from __future__ import annotations

import importlib.util
import json

import pytest

from tests.support import ROOT

DATA = ROOT / "docs" / "data"


def _report_tables():
    spec = importlib.util.spec_from_file_location("report_tables",
                                                  ROOT / "bench" / "report_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["fig5_gamma0.5", "fig5_gamma0.9", "fig6", "testbed",
                                  "intruders", "alignment", "shape"])
def test_committed_results_carry_their_configuration(name):
    r = json.loads((DATA / f"{name}.json").read_text())
    assert {"scenario", "seed", "trials", "seed_rule", "version", "options"} <= set(r)
    assert r["options"]["figure"] == r["figure"]


def test_every_quoted_table_is_the_committed_json():
    report = (ROOT / "docs" / "reproduction.md").read_text()
    tables = _report_tables().tables(DATA)
    assert set(tables) == {"fig5", "fig6", "sensitivity", "intruders", "alignment", "shape"}
    for name, rows in tables.items():
        for row in rows:
            assert row in report, f"docs/reproduction.md lacks this {name} row: {row}"


@pytest.mark.parametrize("gamma", ["0.5", "0.9"])
def test_fig5_optima_are_consistent_with_their_maps(gamma):
    r = json.loads((DATA / f"fig5_gamma{gamma}.json").read_text())
    for key, table in (("best", "p_capture"), ("best_align", "p_align")):
        cands = [x for row in r[table] for x in row if x is not None]
        cands += [o[table] for o in r["refined"]["orbits"]]
        b = r[key]
        assert max(f["p_sweep"] for fs in b["finalists"].values() for f in fs) == max(cands)
        assert b["screen"]["p"] == max(f["p_screen"] for fs in b["finalists"].values()
                                       for f in fs)
        assert b["k"] == round(b["p"] * b["n"])
        assert b["fresh"]["n"] == r["fresh_trials"] and b["fresh"]["seed"] == r["seed"] + 10**6
        for d in b["paired"].values():
            if d is not None:
                lo, hi = d["ci95"]
                assert d["verdict"] == ("beats" if lo > 0 else "worse" if hi < 0
                                        else "not distinguishable")


def test_the_sensitivity_maps_fly_the_committed_fig6_optima():
    from simulator.sensitivity import FIG6_OPTIMA

    r = json.loads((DATA / "fig6.json").read_text())
    i = r["alpha"].index(0.5)
    for j, gamma in enumerate(r["gamma"]):
        opt = r["optima"][i][j]["capture"]
        assert FIG6_OPTIMA[gamma] == pytest.approx((opt["eps"], opt["omega"]), abs=1e-9)


def test_the_intruder_study_flies_the_committed_fig5_optima_and_reproduces_them():
    """FIG5_OPTIMA, FIG5_SEED and FIG5_TRIALS are the committed Fig. 5 sweeps'; the study's
    K = 1 straight/none reference on those seeds captured exactly as many as they did."""
    from simulator import intruder_study as st
    from simulator.results import load_sweep

    r = json.loads((DATA / "intruders.json").read_text())
    assert [x["gamma"] for x in r["reference"]] == [g for g in r["gammas"]
                                                    if g in st.FIG5_OPTIMA]
    for gamma, (r_min, v_max) in st.FIG5_OPTIMA.items():
        f5 = load_sweep(DATA / f"fig5_gamma{gamma:g}.json").meta
        b = f5["best"]
        assert (b["r_min"], b["v_max"]) == (r_min, v_max)
        assert (f5["seed"], f5["trials"], b["n"]) == (st.FIG5_SEED, st.FIG5_TRIALS,
                                                      st.FIG5_TRIALS)
        ref = next(x for x in r["reference"] if x["gamma"] == gamma)
        assert (ref["r_min"], ref["v_max"], ref["seed"], ref["trials"]) == (
            r_min, v_max, f5["seed"], f5["trials"])
        assert ref["k_capture"] == b["k"] and ref["p_capture"] == b["p"]


def test_the_alignment_map_flies_the_committed_fig5_optima_paired_on_common_seeds():
    """Each Gamma's orbit is `study_orbit` (FIG5_OPTIMA) and every cell's overrides carry it
    and its gain; every paired difference is the cell's P minus the K_align = 0 cell's."""
    from simulator.intruder_study import study_orbit

    r = json.loads((DATA / "alignment.json").read_text())
    assert r["orbits"] == [study_orbit(g) for g in r["gamma"]]
    assert 0.0 in r["gains"]
    zero = r["gains"].index(0.0)
    for c in r["cells"]:
        i, j, ov = c["row"], c["column"], c["overrides"]
        o = r["orbits"][j]
        assert (ov["swarm.r_min"], ov["swarm.v_max"]) == (o["r_min"], o["v_max"])
        assert (ov["gains.k_align"], ov["intruder.gamma"]) == (r["gains"][i], r["gamma"][j])
        for crit in ("capture", "align"):
            d = r[f"diff_{crit}"][i][j]
            assert d["n"] == r["trials"]
            assert d["difference"] == pytest.approx(r[f"p_{crit}"][i][j]
                                                    - r[f"p_{crit}"][zero][j], abs=1e-12)


def test_the_shape_study_flies_the_committed_fig6_optima_and_reproduces_them():
    from simulator import shape_control as sh

    r = json.loads((DATA / "shape.json").read_text())
    f6 = json.loads((DATA / "fig6.json").read_text())
    assert (r["seed"], r["trials"]) == (f6["seed"], f6["trials"]) == (sh.FIG6_SEED,
                                                                      sh.FIG6_TRIALS)
    for c in r["tracking"]:
        assert (c["eps"], c["omega"]) == sh.FIG6_OPTIMA[c["gamma"]]
        assert c["guardians"] == r["track_trials"] * r["n_guardians"]
    for c in r["capture"]:
        opt = sh.fig6_optimum(f6, c["alpha"], c["gamma"])
        assert (c["eps"], c["omega"], c["r_min"], c["v_max"]) == (
            opt["eps"], opt["omega"], opt["r_min"], opt["v_max"])
        # the paper's law on the ideal orbits is the Fig. 6 sweep's cell: its committed P
        assert c["ideal"]["k"] == opt["k"] == c["committed"]["k"]
        for name in sh.CAPTURE_VARIANTS[1:]:
            d = c[name]["minus_ideal"]
            assert d["n"] == c["ideal"]["n"] == r["trials"]
            assert abs(d["difference"] - (c[name]["p"] - c["ideal"]["p"])) < 1e-12

"""The sensitivity maps (N, miss distance) of `simulator.sensitivity`: the CLI's JSON contract
and figure, every cell re-runnable from its recorded overrides, and the properties that must
hold whatever the numbers: eq. (6) and Definition 1 need an encounter, eq. (6) cannot hold on an
orbit slower than v_T - v0, nobody meets a line beyond R_reach + rho_p, and the search over
orbits never does worse than the fixed orbit it contains."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.cli import main
from agent.config import load_scenario, scenario_from_dict, with_overrides
from simulator import sensitivity
from simulator.sweep import run_cells

SHORT = {"timing.duration_s": 6.0}


def test_cli_writes_the_json_contract_and_the_figure(tmp_path, capsys):
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    assert main(["sweep", "sensitivity", "--ns", "3,8", "--gammas", "0.3,0.9", "--miss",
                 "0,0.5,1.1", "--trials", "40", "--workers", "1", "--set",
                 "timing.duration_s=6", "--json", str(out), "--plot", str(png)]) == 0
    assert "P_capture/P_align" in capsys.readouterr().out
    r = json.loads(out.read_text())
    assert r["figure"] == "sensitivity" and r["what"] == "both" and r["trials"] == 40
    assert r["v0"] == pytest.approx(np.sqrt(0.75)) and r["v0_bound"] < r["v0"]  # eq. (6)
    n, miss = r["n_map"], r["miss_map"]
    assert n["n_guardians"] == [3, 8] and n["gamma"] == [0.3, 0.9]
    assert miss["miss_fraction"] == [0.0, 0.5, 1.1] and miss["n_guardians"] == 12
    for m, rows in ((n, 2), (miss, 3)):
        assert [(o["eps"], o["omega"]) for o in m["orbits"]] == [  # FIG6_OPTIMA at 0.3, 0.9
            pytest.approx((0.935, 0.0)), pytest.approx((0.45, 0.8))]
        for key in ("p_capture", "p_align", "p_align_bound", "p_encounter", "ci95_capture",
                    "ci95_align", "k_capture", "k_align"):
            assert len(m[key]) == rows and all(len(row) == 2 for row in m[key])
        for i in range(rows):
            for j in range(2):
                for crit in ("capture", "align"):
                    lo, hi = m[f"ci95_{crit}"][i][j]
                    assert lo <= m[f"p_{crit}"][i][j] <= hi
                    assert m[f"k_{crit}"][i][j] == round(40 * m[f"p_{crit}"][i][j])
    for i, f in enumerate(miss["miss_fraction"]):  # d = f (R_reach + rho_p)
        for j, o in enumerate(miss["orbits"]):
            assert miss["miss_distance"][i][j] == pytest.approx(f * (o["reach"] + 0.5))
    # every cell re-runs on its own from the JSON: the base scenario, its overrides, seed + k
    base = scenario_from_dict(r["scenario"])
    cell = next(c for c in miss["cells"] if (c["row"], c["column"]) == (1, 0))  # d/R 0.5, 0.3
    assert cell["overrides"]["intruder.miss_distance"] == miss["miss_distance"][1][0] > 0
    again = run_cells(base, [cell["overrides"]], trials=40, seed=0, workers=1, align=True)[0]
    assert (again.k, again.k_align, again.encounters) == (
        miss["k_capture"][1][0], miss["k_align"][1][0], round(miss["p_encounter"][1][0] * 40))
    assert 0 < png.stat().st_size < 120_000


def test_every_criterion_needs_an_encounter_and_eq6_needs_a_fast_enough_orbit():
    """k_align_bound <= k_align <= encounters and k_capture <= encounters in every cell; on an
    orbit whose top speed v_max is below v_T - v0 no guardian can meet eq. (6)."""
    base = load_scenario("fig5", SHORT)
    m = sensitivity.n_map(ns=(4, 12), gammas=(0.3, 0.5, 1.1), trials=60, workers=1,
                          base=base, progress=False)
    assert [o["align_possible"] for o in m["orbits"]] == [True, False, False]
    enc = np.rint(np.array(m["p_encounter"]) * 60)
    assert np.all(np.array(m["k_align_bound"]) <= np.array(m["k_align"]))
    assert np.all(np.array(m["k_align"]) <= enc) and np.all(np.array(m["k_capture"]) <= enc)
    assert np.all(np.array(m["k_align"])[:, 1:] == 0)
    assert np.array(m["k_capture"]).sum() > 0 and enc.sum() > 0  # not vacuous


def test_nobody_meets_a_line_beyond_the_reach_plus_rho_p():
    """Every guardian stays within R_reach = U^-1(E) of O (Remark 1's energy, up to the sampled
    orbit's drift of about u_max^2 dt / 2 per second: the 5 % margin covers it), so a line at
    d > R_reach + rho_p from O is never within rho_p of anybody; through O everybody meets it."""
    base = load_scenario("fig5", SHORT)
    m = sensitivity.miss_map(fractions=(0.0, 1.05), gammas=(0.5, 0.9, 1.1), n=8, trials=60,
                             workers=1, base=base, progress=False)
    assert m["p_encounter"][1] == [0.0, 0.0, 0.0]
    assert m["k_capture"][1] == [0, 0, 0] and m["k_align"][1] == [0, 0, 0]
    assert min(m["p_encounter"][0]) > 0.9


def test_a_round_orbit_turns_back_at_its_apoapsis():
    """The circular optimum at Gamma = 0.7 never leaves R_min, well inside R_reach: a line just
    beyond R_apo + rho_p (0.83 of R_reach + rho_p) is never met, one inside it is."""
    base = load_scenario("fig5", SHORT)
    o = sensitivity.optimal_orbit(base, 0.7)
    assert o["r_apo"] == pytest.approx(o["r_min"], rel=1e-6) and o["r_apo"] < 0.7 * o["reach"]
    edge = (o["r_apo"] + 0.5) / (o["reach"] + 0.5)
    m = sensitivity.miss_map(fractions=(0.95 * edge, 1.05 * edge), gammas=(0.7,), n=8,
                             trials=60, workers=1, base=base, progress=False)
    assert m["p_encounter"][0][0] > 0.2 and m["p_encounter"][1][0] == 0.0
    blended = sensitivity.optimal_orbit(base, 0.9)  # omega = 0.8: between R_min and R_reach
    assert blended["r_min"] < blended["r_apo"] < blended["reach"]
    radial = sensitivity.optimal_orbit(base, 1.1)  # omega = 0: h = 0, out to R_reach
    assert radial["r_apo"] == radial["reach"]


def test_the_search_set_holds_each_fig6_optimum_exactly_and_first():
    """A refined optimum off the grid (Gamma = 0.5: eps 0.69) joins it; one on the grid up to
    rounding (Gamma = 0.9: (0.45, 0.8)) replaces its grid point; a Gamma without an optimum
    searches the grid alone."""
    grid = len(sensitivity.SEARCH_EPS) * len(sensitivity.SEARCH_OMEGAS)
    for gamma, size in ((0.5, grid + 1), (0.9, grid), (0.7, grid)):
        orbits = sensitivity.search_set(gamma)
        assert orbits[0] == sensitivity.FIG6_OPTIMA[gamma] and len(orbits) == size
        assert len(set(orbits)) == size
    assert sensitivity.FIG6_OPTIMA[0.9] != (0.45, 0.8)  # equal only up to rounding
    assert (0.45, 0.8) not in sensitivity.search_set(0.9)
    assert sensitivity.search_set(0.4) == [(e, o) for e in sensitivity.SEARCH_EPS
                                           for o in sensitivity.SEARCH_OMEGAS]


def test_the_search_contains_the_fixed_orbit_so_it_never_does_worse():
    base = load_scenario("fig5", SHORT)
    r = sensitivity.sensitivity("n", ns=(4,), gammas=(0.5,), trials=30, search=True,
                                workers=1, base=base, progress=False)
    fixed, search = r["n_map"], r["n_map"]["search"]
    assert search["orbits"][0][0] == list(sensitivity.FIG6_OPTIMA[0.5])
    assert search["n_cells"] == len(search["orbits"][0])
    for crit, key in (("capture", "p_capture"), ("align", "p_align")):
        best = search[f"best_{crit}"][0][0]
        assert best["p"] >= fixed[key][0][0]
        assert [best["eps"], best["omega"]] in best["plateau"]
    assert fixed["p_capture"][0][0] > 0  # not vacuous
    assert r["miss_map"] is None


@pytest.mark.parametrize(("argv", "words"), [
    (["--gammas", "0.4"], "no Fig. 6 optimum"),
    (["--ns", "0"], "every N must be >= 1"),
    (["--miss", "-0.1", "--what", "miss"], "must be >= 0"),
])
def test_bad_arguments_are_refused_in_one_line(argv, words, capsys):
    assert main(["sweep", "sensitivity", "--trials", "2", "--workers", "1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err


def test_cells_are_the_orbit_cells_of_the_fig6_optima():
    """(eps, omega) -> (R_min, v_max) by Remark 2 at each Gamma, as `reproduce.fig6` does."""
    from agent import theory

    base = load_scenario("fig5")
    o = sensitivity.optimal_orbit(base, 0.7)
    sc = with_overrides(base, {"intruder.gamma": 0.7, "intruder.v_t": None})
    r_min, v_max = theory.orbit_from_eps_omega(0.45, 1.0, v_t=sc.v_t, u_max=1.0, rho_p=0.5,
                                               rho_a=1.0)
    assert (o["r_min"], o["v_max"]) == (pytest.approx(float(r_min)), pytest.approx(float(v_max)))
    assert o["r_min"] == pytest.approx(o["v_max"] ** 2)  # omega = 1: circular, R = v^2 / u_max
    cell = sensitivity.sensitivity_cell(base, o, n=18, miss_distance=0.3)
    sc = with_overrides(base, cell)
    assert (sc.swarm.n, sc.intruder.miss_distance, sc.intruder.gamma) == (18, 0.3, 0.7)

"""Sweeps: same numbers for 1 or 2 worker processes and on a Dask cluster; the CLI's JSON
contract, figures and errors; the testbed's threshold; the binomial intervals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agent.cli import main
from agent.config import load_scenario
from simulator import batch, reproduce, testbed
from simulator.stats import clopper_pearson, hoeffding_halfwidth
from simulator.sweep import run_cells


def tiny_cells():
    base = load_scenario("fig5", {"swarm.n": 6, "timing.duration_s": 8.0})
    cells = [reproduce.orbit_cell(base, r, v) for r, v in ((0.0, 0.8), (0.2, 1.0), (0.5, 1.2))]
    return base, cells


def _pk(results):
    return [(r.k, r.n, r.encounters, r.mean_t_capture) for r in results]


def test_one_and_two_workers_give_identical_results():
    base, cells = tiny_cells()
    one = run_cells(base, cells, trials=50, seed=4, workers=1, task_trials=20)
    two = run_cells(base, cells, trials=50, seed=4, workers=2, task_trials=20)
    assert _pk(one) == _pk(two)
    assert sum(r.k for r in one) > 0
    # a cell's trial k is `mosquito run --seed seed + k` of the cell's scenario: same outcome
    from agent.config import with_overrides

    direct = batch.run_batch(with_overrides(base, cells[1]), batch.trial_seeds(4, 50))
    assert (direct.k, int(direct.encountered.sum())) == (one[1].k, one[1].encounters)


def test_dask_cluster_gives_the_same_results():
    distributed = pytest.importorskip("distributed")
    base, cells = tiny_cells()
    local = run_cells(base, cells, trials=30, seed=2, workers=1, task_trials=25)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, host="127.0.0.1") as cluster:
        remote = run_cells(base, cells, trials=30, seed=2, dask=cluster.scheduler_address,
                           task_trials=25)
    assert _pk(remote) == _pk(local)


def test_fig5_cli_writes_the_json_contract_and_the_figure(tmp_path, capsys):
    out, png = tmp_path / "f5.json", tmp_path / "f5.png"
    code = main(["sweep", "fig5", "--gamma", "0.9", "--grid", "3", "--trials", "12",
                 "--fresh-trials", "30", "--workers", "1", "--set", "swarm.n=6", "--json",
                 str(out), "--plot", str(png), "--progress"])
    assert code == 0
    err = capsys.readouterr().err
    assert "fig5 Gamma=0.9" in err and "trial" in err  # the tqdm bar
    r = json.loads(out.read_text())
    assert len(r["r_min"]) == len(r["v_max"]) == 3
    p = r["p_capture"]
    assert len(p) == 3 and all(len(row) == 3 for row in p)
    for i, rm in enumerate(r["r_min"]):
        for j, vm in enumerate(r["v_max"]):
            assert (p[i][j] is None) == (rm > vm * vm / r["u_max"] + 1e-9)
    fields = {"p", "r_min", "v_max", "eps", "omega", "shape", "ci95", "k", "n", "screen",
              "fresh", "finalists", "paired"}
    assert set(r["best"]) >= fields and set(r["best_align"]) >= fields
    for name, key in (("p_capture", "best"), ("p_align", "best_align")):
        b = r[key]
        # the finalists are each shape's best orbits on the sweep's seeds, grid and refined
        cands = [x for row in r[name] for x in row if x is not None]
        cands += [o[name] for o in r["refined"]["orbits"]]
        tops = [f["p_sweep"] for fs in b["finalists"].values() for f in fs]
        assert max(tops) == max(cands)
        # the optimum is the finalist best on the screening seeds
        assert b["screen"]["p"] == max(f["p_screen"] for fs in b["finalists"].values()
                                       for f in fs)
        assert [b["r_min"], b["v_max"]] in [[f["r_min"], f["v_max"]]
                                            for f in b["finalists"][b["shape"]]]
        assert b["screen"]["n"] == 7 and b["screen"]["seed"] == 2_000_000
        assert b["fresh"]["n"] == 30 and b["fresh"]["seed"] == 1_000_000
        assert set(b["paired"]) == {"circular", "blended", "radial"}
        assert b["paired"][b["shape"]] is None
        for d in b["paired"].values():
            if d is not None:
                assert d["ci95"][0] <= d["difference"] <= d["ci95"][1] and d["n"] == 30
    for i, row in enumerate(r["p_align"]):  # eq. (6) needs an encounter
        for j, x in enumerate(row):
            assert (x is None) == (p[i][j] is None)
            assert x is None or 0 <= r["p_align_bound"][i][j] <= x <= r["p_encounter"][i][j]
    assert r["refined"]["orbits"] and r["refined"]["levels"] == 1
    assert r["seed"] == 0 and r["trials"] == 12 and r["scenario"]["swarm"]["n"] == 6
    assert 0 < png.stat().st_size < 200_000


def test_every_cell_starts_the_intruder_out_of_everybodys_reach():
    base = load_scenario("fig5", {"intruder.gamma": 0.5})
    for r_min, v_max in ((0.0, 2.5), (1.0, 1.2), (0.05, 0.3)):
        from agent.config import with_overrides

        sc = with_overrides(base, reproduce.orbit_cell(base, r_min, v_max))
        tr = batch.initial_trials(sc, batch.trial_seeds(0, 200))
        gap = np.linalg.norm(tr.pos - tr.r0[:, None, :], axis=-1)
        assert gap.min() > sc.perception.rho_a


def test_fig6_and_testbed_cli(tmp_path):
    f6 = tmp_path / "f6.json"
    assert main(["sweep", "fig6", "--alphas", "0.5", "--gammas", "0.5,0.9", "--eps", "0.3,0.9",
                 "--omegas", "0,1", "--trials", "10", "--fresh-trials", "20", "--workers", "1",
                 "--set", "swarm.n=4",
                 "--json", str(f6), "--plot", str(tmp_path / "f6.png")]) == 0
    r = json.loads(f6.read_text())
    assert np.shape(r["p_capture"]) == np.shape(r["eps_opt"]) == np.shape(r["omega_opt"]) == (1, 2)
    assert np.shape(r["p_align"]) == np.shape(r["p_align_fresh"]) == (1, 2)
    for crit, key in (("capture", "p_capture"), ("align", "p_align")):
        for j in range(2):
            opt = r["optima"][0][j][crit]
            assert opt["p"] == r[key][0][j] and opt["fresh"]["n"] == 20
            assert opt["fresh"]["p"] == r[key + "_fresh"][0][j]
            grid = [x for row in (r["maps"] if crit == "capture" else r["maps_align"])[0][j]
                    for x in row]
            tops = [f["p_sweep"] for fs in opt["finalists"].values() for f in fs]
            assert max(tops) >= max(grid)  # refinement only adds candidates
    alt = reproduce.fig6(alphas=(0.25,), gammas=(0.5,), eps=(0.5,), omegas=(0.0,), trials=4,
                         vary="rho_a", refine=0, fresh_trials=4, workers=1)
    assert alt["eps_opt"][0][0] == pytest.approx(0.5) and alt["omega_opt"][0][0] == 0.0
    sc = alt["scenario"]
    assert alt["vary"] == "rho_a" and sc["perception"]["rho_p"] == 0.5
    tb = tmp_path / "tb.json"
    assert main(["sweep", "testbed", "--latencies", "0,0.17", "--trials", "40",
                 "--curve-trials", "10", "--workers", "2", "--json", str(tb), "--plot",
                 str(tmp_path / "tb.png")]) == 0
    r = json.loads(tb.read_text())
    assert r["latency_s"] == 0.17 and 0.0 <= r["swarm_p_capture"] <= 1.0
    ideal = r["static_threshold_ideal_gamma"]  # agent.theory.gamma_prop1_delay
    assert ideal == pytest.approx(1.787, abs=1e-3)
    # eq. (5) saturated at the encounter starts at full acceleration: within a few ticks of
    # the closed form; without latency, Prop. 1's Gamma = 1 up to the discrete encounter
    assert abs(r["static_threshold_gamma"] - ideal) < 0.1, r["curve"]
    assert 1.0 <= r["curve"]["static_threshold_gamma"][0] < 1.1, r["curve"]
    assert r["static_p_capture_at_swarm_gamma"] == 0.0  # "a static guardian achieves 0"


@pytest.mark.parametrize(("argv", "words"), [
    (["fig5", "--gamma", "0.9", "--grid", "1"], "--grid"),
    (["fig5", "--gamma", "-1"], "--gamma"),
    (["fig5", "--gamma", "0.9", "--set", "gains.c=5"], "eq. (3)"),
    (["fig5", "--gamma", "0.9", "--set", "nonsense"], "KEY=VALUE"),
    (["fig6", "--omegas", "0,2"], "omega"),
])
def test_bad_arguments_are_refused_in_one_line(argv, words, capsys):
    assert main(["sweep", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_clopper_pearson_and_hoeffding():
    lo, hi = clopper_pearson(6, 21)
    assert (lo, hi) == (pytest.approx(0.1128, abs=1e-4), pytest.approx(0.5218, abs=1e-4))
    assert clopper_pearson(0, 10) == (0.0, pytest.approx(1 - 0.025 ** 0.1, abs=1e-9))
    assert clopper_pearson(10, 10)[1] == 1.0
    assert hoeffding_halfwidth(1000) == pytest.approx(math.sqrt(math.log(40) / 2000))


def test_fast_overrides_build_the_same_scenarios_as_the_config_module():
    from agent.config import scenario_from_dict, with_overrides

    def as_data(base, ov):  # the loader's way: overrides on the plain data, then load
        data = base.to_dict()
        for key, value in ov.items():
            section, name = key.split(".")
            data.setdefault(section, {})[name] = value
        return scenario_from_dict(data)

    base = load_scenario("fig5")
    for ov in (reproduce.orbit_cell(base, 0.3, 1.2), testbed.static_case(0.17, 1.4),
               testbed.swarm_case(0.1, 1.43, None, [8, 12]),
               {"perception.rho_p": 0.3, "swarm.n": 4, "timing.duration_s": 8}):
        assert with_overrides(base, ov) == as_data(base, ov)

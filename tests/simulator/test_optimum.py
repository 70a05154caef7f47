"""Reporting optima: the paired difference, the selection and tie rule, and the winner's curse
that fresh seeds correct (simulator.optimum, simulator.stats)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.config import load_scenario
from simulator import optimum
from simulator.stats import paired_difference
from simulator.sweep import CellResult


def test_paired_difference_by_hand():
    x = np.array([1, 1, 0, 0, 1, 0, 1, 1, 0, 1], bool)
    y = np.array([1, 0, 0, 1, 1, 0, 0, 1, 0, 1], bool)
    d = paired_difference(x, y)
    diffs = x.astype(int) - y.astype(int)  # [0, 1, 0, -1, 0, 0, 1, 0, 0, 0]
    assert d["difference"] == pytest.approx(0.1) and d["discordant"] == [2, 1] and d["n"] == 10
    half = 1.959964 * diffs.std(ddof=1) / np.sqrt(10)
    assert d["ci95"] == pytest.approx([0.1 - half, 0.1 + half], abs=1e-6)
    same = paired_difference(x, x)
    assert same["ci95"] == [0.0, 0.0] and same["discordant"] == [0, 0]
    with pytest.raises(ValueError, match="equal"):
        paired_difference(x, y[:5])


def test_pairing_sees_a_small_difference_that_overlapping_intervals_hide():
    """Two orbits that capture on the same seeds but for 1 % more of them: their own intervals
    overlap, the paired one excludes 0."""
    rng = np.random.default_rng(1)
    n = 20000
    y = rng.random(n) < 0.45
    x = y.copy()
    x[np.flatnonzero(~y)[:200]] = True  # x also captures 200 trials y missed
    from simulator.stats import clopper_pearson

    lo_x, _ = clopper_pearson(int(x.sum()), n)
    _, hi_y = clopper_pearson(int(y.sum()), n)
    assert lo_x < hi_y  # the overlap test says "the same"
    d = paired_difference(x, y)
    assert d["ci95"][0] > 0 and d["difference"] == pytest.approx(0.01)


def _result(k: int, n: int) -> CellResult:
    cap = np.arange(n) < k
    return CellResult(k, n, n, float("nan"), k, k, cap, cap.copy())


def _problem(results: dict) -> optimum.Problem:
    return optimum.Problem(load_scenario("fig5"), {}, dict(results), lambda pt, level: [])


def test_ties_go_to_the_larger_lower_bound_then_to_the_first_listed():
    pb = _problem({(0.1, 1.0): _result(5, 10), (0.2, 1.0): _result(50, 100),
                   (0.3, 1.0): _result(50, 100)})
    assert optimum.best(pb, "capture") == (0.2, 1.0)  # same P, tighter interval, first listed
    assert optimum.ranked(pb, "capture") == [(0.2, 1.0), (0.3, 1.0), (0.1, 1.0)]
    assert optimum.ranked(pb, "capture", "blended") == optimum.ranked(pb, "capture")
    assert optimum.ranked(pb, "capture", "circular") == []


def test_fresh_seeds_undo_the_winners_curse():
    """Forty orbits that are all truly P = 0.3: the sweep's maximum over them is inflated, the
    optimum's fresh estimate is not, and no paired comparison calls it better."""
    true_p = 0.3

    def run(items, trials, seed):
        out = []
        for _, pt in items:  # each orbit's outcomes: a function of the seeds and the orbit
            rng = np.random.default_rng([seed, round(pt[0] * 1000)])
            cap = rng.random(trials) < true_p
            out.append(CellResult(int(cap.sum()), trials, trials, float("nan"), int(cap.sum()),
                                  int(cap.sum()), cap, cap.copy()))
        return out

    pts = [(0.01 * i, 1.0) for i in range(40)]
    pb = _problem({})
    pb.results.update(zip(pts, run([(pb, q) for q in pts], 200, 0), strict=True))
    rep = optimum.report([pb], run, fresh_trials=4000, seed=0)[0]["capture"]
    assert rep["p"] > true_p + 0.04  # the max of 40 estimates of 0.3 on 200 trials
    lo, hi = rep["fresh"]["ci95"]
    assert lo < true_p < hi and abs(rep["fresh"]["p"] - true_p) < 0.03
    for d in rep["paired"].values():
        if d is not None:
            assert d["verdict"] == "not distinguishable", d

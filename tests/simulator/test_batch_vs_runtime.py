"""The batch engine and the multi-process runtime (launcher, router, world, one process per
guardian over Zenoh, lockstep) decide the same seeded scenarios alike: capture or not, which
guardian, and when."""

from __future__ import annotations

import math

import pytest

from agent.config import load_scenario, scenario_toml, with_overrides
from simulator import batch
from simulator.launcher import RunOptions, run
from tests.support import unique_swarm

#: seeds of the scenario below chosen to cover escapes and captures by different guardians
SEEDS = (0, 4, 10)


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    sc = with_overrides(load_scenario("fig5"), {
        "swarm.n": 3, "swarm.r_min": 0.05, "swarm.v_max": 0.6,
        "intruder.arrival_window_s": [1.2, 1.8], "timing.duration_s": 5.0})
    path = tmp_path_factory.mktemp("batch_vs_runtime") / "small_fig5.toml"
    path.write_text(scenario_toml(sc))
    return sc, path


@pytest.mark.timeout(300)
def test_batch_and_runtime_agree_on_every_seed(scenario_file):
    sc, path = scenario_file
    engine = batch.run_batch(sc, SEEDS)
    assert 0 < engine.k < engine.n and len(set(engine.capturer[engine.captured])) > 1
    for k, seed in enumerate(SEEDS):
        s = run(RunOptions(scenario=str(path), seed=seed, swarm=unique_swarm("bvr")))
        assert s["agents_lost"] == [] and s["samples_dropped"] == 0, s
        assert s["captured"] == bool(engine.captured[k]), (seed, s)
        if s["captured"]:
            assert s["capturer"] == int(engine.capturer[k]), (seed, s)
            assert math.isclose(s["t_capture_s"], float(engine.t_capture[k]), abs_tol=1e-9)

"""Velocity alignment (issue 17) in both Monte Carlo engines, the runtime and the map: with
K_align > 0 the engines are still the plain loops over `agent.controller.decide` bit for bit, a
lockstep run records and verifies, and `mosquito sweep alignment` pairs every cell with
K_align = 0 on the same seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.config import load_scenario, scenario_toml
from simulator import alignment, batch, multi
from tests.support import run_and_verify, unique_swarm

ALIGN = {"gains.k_align": 1.5, "gains.rho_align": 0.8}


def _fig5(**over):
    """Fig. 5's physics with few guardians, an early intruder and a short horizon."""
    base = {"swarm.n": 5, "swarm.r_min": 0.05, "swarm.v_max": 0.9,
            "intruder.arrival_window_s": [1.2, 1.8], "timing.duration_s": 6.0}
    return load_scenario("fig5", {**base, **over})


def test_batch_engine_is_the_plain_loop_with_alignment():
    sc = _fig5(**ALIGN)
    seeds = batch.trial_seeds(40, 10)
    fast = batch.run_batch(sc, seeds)
    slow = batch.Outcome.concat([batch.run_reference(sc, int(s)) for s in seeds])
    for f in ("captured", "t_capture", "capturer", "t_encounter", "t_end"):
        assert np.array_equal(getattr(fast, f), getattr(slow, f), equal_nan=True), f
    assert 0 < fast.k < fast.n, "captures and escapes to compare"
    plain = batch.run_batch(_fig5(), seeds)
    assert not np.array_equal(plain.t_end, fast.t_end), "alignment should change the trials"


def test_multi_engine_is_the_world_model_with_alignment():
    sc = _fig5(**ALIGN, **{"intruder.count": 2, "intruder.strategy": "evasive"})
    seeds = np.arange(8) + 70
    fast = multi.simulate_multi(sc, seeds)
    slow = multi.MultiOutcome.concat([multi.run_reference_multi(sc, int(s)) for s in seeds])
    for f in ("captured", "capturer", "t_capture", "v_encounter", "t_end"):
        assert np.array_equal(getattr(fast, f), getattr(slow, f), equal_nan=True), f
    assert fast.guardian_steps == slow.guardian_steps
    assert np.isfinite(fast.v_encounter).sum() > 5


def test_the_map_pairs_every_cell_with_zero_gain_on_the_same_seeds():
    r = alignment.alignment_map(gains=(0.0, 1.0), gammas=(0.5,), trials=60, seed=3, workers=1,
                                progress=False)
    assert r["gains"] == [0.0, 1.0] and r["rho_align"] == 1.0
    zero, one = r["diff_capture"][0][0], r["diff_capture"][1][0]
    assert zero == {"difference": 0.0, "ci95": [0.0, 0.0], "n": 60, "discordant": [0, 0]}
    assert one["difference"] == pytest.approx(r["p_capture"][1][0] - r["p_capture"][0][0])
    # the K_align = 0 row is the plain Fig. 5 cell at the committed optimum, bit for bit
    from simulator.intruder_study import study_cell
    from simulator.sweep import run_cells

    base = load_scenario("fig5")
    ref = run_cells(base, [study_cell(base, 0.5, 1, "straight", "none")], trials=60, seed=3,
                    workers=1)[0]
    assert r["k_capture"][0][0] == ref.k
    assert r["cells"][1]["overrides"]["gains.k_align"] == 1.0
    assert 0.98 < r["energy_ratio"][0][0] < 1.02  # F_center alone conserves E (Remark 1)
    assert r["energy_ratio"][1][0] < 0.95 * r["energy_ratio"][0][0]  # F_align drains it
    assert "G=0.5" in alignment.summary(r)


def test_the_map_refuses_bad_axes():
    from agent.errors import ConfigError

    with pytest.raises(ConfigError, match="include 0"):
        alignment.alignment_map(gains=(0.5,), gammas=(0.5,), trials=4, workers=1)
    with pytest.raises(ConfigError, match="rho_align"):
        alignment.alignment_map(gains=(0.0,), gammas=(0.5,), trials=4, rho_align=2.0,
                                workers=1)


#: a seed on which alignment changes the capture: guardian 3 at 4.12 s, not guardian 0 at 4.34 s
LOCKSTEP_SEED = 37


@pytest.mark.slow  # real processes
def test_a_lockstep_run_with_alignment_records_and_verifies_bit_for_bit(tmp_path: Path):
    """Agent processes over Zenoh with K_align > 0: `mosquito verify` recomputes every recorded
    command bit for bit, and the run captures as the engine does (which differs from
    K_align = 0 on this seed)."""
    sc = _fig5(**ALIGN, **{"timing.duration_s": 5.0})
    path = tmp_path / "align.toml"
    path.write_text(scenario_toml(sc))
    summary, _ = run_and_verify(path, LOCKSTEP_SEED, tmp_path / "align.mcap",
                                unique_swarm("align"))
    seeds = np.array([LOCKSTEP_SEED])
    mc = batch.run_batch(sc, seeds)
    plain = batch.run_batch(_fig5(**{"timing.duration_s": 5.0}), seeds)
    assert mc.captured[0] and plain.captured[0] and mc.capturer[0] != plain.capturer[0]
    assert summary["captured"] is True and summary["capturer"] == int(mc.capturer[0])
    assert abs(summary["t_capture_s"] - float(mc.t_capture[0])) < 1e-9

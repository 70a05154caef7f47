"""Several intruders through the whole runtime: real agent processes over Zenoh, recorded, verified
bit for bit, in lockstep and in real time; and the Monte Carlo engine agrees with the processes.

The scenario has two waves (`[[intruder]]` tables): an evasive pair, then a decoy pair, with the
"nearer" assignment rule, so every new code path of the runtime is on it at once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.config import load_scenario, scenario_from_dict, scenario_toml
from agent.messages import INTRUDER_ID
from simulator.multi import simulate_multi
from tests.support import run_and_verify, unique_swarm

pytestmark = pytest.mark.slow  # multi-process runs

SEED = 12  # the engine: evasive 1001 caught by guardian 5, decoy lead 1002 by 0, two escape


def _waves(tmp: Path) -> Path:
    data = load_scenario("fig5", {"swarm.n": 8, "timing.duration_s": 9.0,
                                  "perception.assignment": "nearer"}).to_dict()
    first = dict(data["intruder"], strategy="evasive", count=2, arrival_window_s=[3.0, 5.0])
    second = dict(data["intruder"], strategy="decoy", params={"delay_s": 1.0, "angle_deg": 30.0},
                  arrival_window_s=[5.0, 6.0])
    data["intruder"] = [first, second]
    path = tmp / "waves.toml"
    path.write_text(scenario_toml(scenario_from_dict(data)))
    return path


@pytest.fixture(scope="module")
def waves(tmp_path_factory) -> Path:
    return _waves(tmp_path_factory.mktemp("waves"))


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_two_waves_run_record_and_verify_bit_for_bit(waves, tmp_path, mode):
    # real time: the first wave only (6 s of wall clock); lockstep: both
    extra = ["--realtime", "--duration", "6"] if mode == "realtime" else []
    summary, _ = run_and_verify(waves, SEED, tmp_path / f"{mode}.mcap",
                                unique_swarm(f"waves-{mode[:4]}"), *extra)
    per = summary["intruders"]
    assert summary["ticks"] == (300 if mode == "realtime" else 450)
    assert [o["id"] for o in per] == [INTRUDER_ID + j for j in range(4)]
    assert [o["strategy"] for o in per] == ["evasive", "evasive", "decoy", "decoy"]
    assert summary["captured_count"] == sum(o["captured"] for o in per)
    if mode == "lockstep":
        # the processes and the Monte Carlo engine agree, intruder by intruder
        sc = load_scenario(waves, {"seed": SEED})
        mc = simulate_multi(sc, np.array([SEED]))
        assert mc.captured[0].tolist() == [o["captured"] for o in per]
        assert mc.capturer[0].tolist() == [-1 if o["capturer"] is None else o["capturer"]
                                           for o in per]
        t = [o["t_capture_s"] for o in per]
        assert np.array_equal(mc.t_capture[0], np.array([np.nan if x is None else x for x in t]),
                              equal_nan=True)

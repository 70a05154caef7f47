"""logs.series: the Fig. 8b speed split and the pursuit intervals of a scripted run."""

from __future__ import annotations

import numpy as np
import pytest

from agent.messages import INTRUDER_ID
from logs.run import Run
from logs.series import pursuit_intervals, speeds
from tests.logs.foxglove_runs import synthetic_run


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    path = tmp_path_factory.mktemp("series") / "run.mcap"
    return path, synthetic_run(path, "series", n=4, ticks=250)


def test_guardians_on_their_circle_move_only_tangentially(scripted):
    path, truth = scripted
    run = Run.open(path)
    v_r, v_t = speeds(run.tracks)
    assert v_r.shape == v_t.shape == (250, 4)
    swarming = [g for g in range(4) if g != truth.pursuer]
    # r = 1.5 m at omega = 0.8 rad/s, counter-clockwise: v_r = 0, v_t = +1.2 m/s
    assert np.allclose(v_r[:, swarming], 0.0, atol=1e-12)
    assert np.allclose(v_t[:, swarming], 1.2, rtol=1e-12)
    speed = np.linalg.norm(run.tracks.vel[:, run.tracks.guardians], axis=-1)
    assert np.allclose(v_r ** 2 + v_t ** 2, speed ** 2)  # an orthogonal split


def test_one_pursuit_interval_from_the_commanded_phase(scripted):
    path, truth = scripted
    run = Run.open(path)
    (iv,) = pursuit_intervals(run)
    assert iv["guardian"] == truth.pursuer and iv["target"] == INTRUDER_ID
    assert (iv["start"], iv["end"]) == (truth.pursuit_tick, 250)
    assert iv["t_start_s"] == pytest.approx(truth.pursuit_tick * truth.dt, abs=1e-12)
    assert iv["t_end_s"] == pytest.approx(249 * truth.dt, abs=1e-12)

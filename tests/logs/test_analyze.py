"""analyze: the numbers of a recorded run agree with the world's own run_end summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from logs.analyze import analyze
from logs.reader import open_log
from logs.run import Run
from logs.series import speeds


@pytest.fixture(scope="module")
def analysis(recorded_run):
    return analyze(open_log(recorded_run.path))


@pytest.mark.slow
def test_capture_and_closest_approach_agree_with_run_end(recorded_run, analysis):
    end = recorded_run.summary
    o = analysis["outcome"]
    assert o["run_end"]["ticks"] == end["ticks"] == 200
    assert o["captured"] is end["captured"] is True
    assert o["capturer"] == end["capturer"] == 1
    assert o["t_capture_s"] == pytest.approx(end["t_capture_s"]) == 2.04
    c = analysis["closest_approach"]
    # the poses are states 0..199; run_end also saw state 200: its minima can only be lower,
    # by at most what the intruder moves in a tick relative to a guardian
    sc = Run(open_log(recorded_run.path)).scenario
    step = (sc.v_t + 2.0 * sc.vehicle.u_max) * sc.timing.dt
    assert end["closest_approach_m"] - 1e-12 <= c["closest_m"] <= end["closest_approach_m"] + step
    assert end["closest_to_origin_m"] - 1e-12 <= c["to_origin_m"] <= (
        end["closest_to_origin_m"] + sc.v_t * sc.timing.dt + 1e-9)
    assert c["nearest_guardian"] in end["pursuers"]
    assert c["closest_m"] < sc.perception.rho_p  # the capturer came within rho_p


@pytest.mark.slow
def test_pursuit_speeds_rates_latency_and_drops(recorded_run, analysis):
    end = recorded_run.summary
    p = analysis["pursuit"]
    pursued = {int(g) for g, t in p["time_in_pursuit_s"].items() if t > 0}
    assert pursued == set(end["pursuers"])
    # captured at 2.04 s after holding the target for capture_hold_s = 1 s: >= 1 s of pursuit
    assert p["time_in_pursuit_s"]["1"] >= 1.0
    first = min(iv["t_start_s"] for iv in p["intervals"])
    assert first == pytest.approx(2.04 - 1.0, abs=0.021) or first < 2.04 - 1.0

    sp = analysis["speeds"]
    assert set(sp["per_guardian"]) == {"0", "1", "2", "3"}
    s = Run(open_log(recorded_run.path)).tracks
    v_r, v_t = speeds(s)
    speed = np.linalg.norm(s.vel[:, s.guardians], axis=-1)
    assert np.allclose(v_r ** 2 + v_t ** 2, speed ** 2)  # the split is orthogonal
    assert len(sp["series"]["t"]) == 200

    t = analysis["traffic"]
    keys = t["rate_per_key_hz"]
    assert len([k for k in keys if "/cmd/" in k]) == 4
    n_clock = end["published"]["clock"]
    assert t["rate_per_topic_hz"]["clock"] == pytest.approx(n_clock / t["duration_s"], rel=1e-3)
    for topic in ("pose", "clock", "cmd"):
        q = t["latency"][topic]
        assert 0 <= q["p50_ms"] <= q["p90_ms"] <= q["p99_ms"] <= q["max_ms"] < 5000

    d = analysis["drops"]
    assert d["agents_total"] == end["dropped_by"]["agents"] == 0
    assert d["world"]["samples_dropped"] == end["dropped_by"]["world"] == 0
    assert d["recorder"]["lost"] == 0 and d["undecodable_in_log"] == 0


@pytest.mark.slow
def test_cli_text_and_json(recorded_run, capsys):
    from agent.cli import main

    assert main(["analyze", str(recorded_run.path)]) == 0
    out = capsys.readouterr().out
    assert "capture   guardian 1 at t = 2.04 s" in out and "latency pose" in out
    assert main(["analyze", str(recorded_run.path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["outcome"]["capturer"] == 1 and len(data["speeds"]["series"]["t"]) == 200

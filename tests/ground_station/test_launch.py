"""`mosquito ground-station` before anything starts: the flight's scenario (the number of
guardians from the vehicles file, `--set` overrides), the drill's `--faults` file checked for
the ground station, and the summary without an intruder."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest
import tomli_w

from agent.errors import ConfigError
from ground_station.launch import drill_faults, flight_scenario, format_summary
from ground_station.vehicles import load_vehicles
from tests.support import ROOT, endpoint


def one_vehicle(tmp_path, **top):
    path = tmp_path / "one.toml"
    path.write_text(tomli_w.dumps({**top, "vehicle": [
        {"id": 0, "rigid_body": 4, "serial": "/dev/does-not-exist-0"}]}))
    return path


def args(path, **kw):
    base = dict(vehicles=str(path), scenario=None, seed=None, set=[], duration=None,
                faults=None, faults_at_source=False)
    return argparse.Namespace(**{**base, **kw})


def test_one_vehicle_flies_the_vehicles_file_s_count(tmp_path, capsys):
    path = one_vehicle(tmp_path, scenario="testbed")
    vcfg = load_vehicles(path)
    sc = flight_scenario(args(path), vcfg)
    assert sc.swarm.n == 1 and sc.name == "testbed"
    err = capsys.readouterr().err
    assert "scenario 'testbed' has swarm.n = 5; flying the vehicles file's 1 guardian(s)" in err
    sc = flight_scenario(args(path, set=["swarm.n=1", "gains.b=3"], seed=4), vcfg)
    assert (sc.swarm.n, sc.gains.b, sc.seed) == (1, 3.0, 4)
    assert capsys.readouterr().err == ""  # asked for: nothing to say
    with pytest.raises(ConfigError, match=r"--set swarm.n=2 but the vehicles file .* lists 1 "
                                          r"vehicle\(s\)"):
        flight_scenario(args(path, set=["swarm.n=2"]), vcfg)
    with pytest.raises(ConfigError, match="--set 'nokey': write KEY=VALUE"):
        flight_scenario(args(path, set=["nokey"]), vcfg)
    with pytest.raises(ConfigError, match="--duration -1"):
        flight_scenario(args(path, duration=-1.0), vcfg)


def test_the_drill_file_is_checked_for_the_ground_station(tmp_path):
    path = one_vehicle(tmp_path)
    sc = flight_scenario(args(path), load_vehicles(path))
    faults = tmp_path / "drill.toml"
    faults.write_text(tomli_w.dumps({"fault": [
        {"kind": "freeze", "bodies": [0], "at_s": 1.0, "until_s": 2.0},
        {"kind": "motive_restart", "at_s": 3.0, "down_s": 1.0}]}))
    with pytest.raises(ConfigError, match="restart Motive by hand"):
        drill_faults(args(path, faults=str(faults)), sc)
    plan = drill_faults(args(path, faults=str(faults), faults_at_source=True), sc)  # the HIL's
    assert [f.kind for f in plan.ground()] == ["freeze", "motive_restart"]
    with pytest.raises(ConfigError, match="--faults-at-source needs --faults FILE"):
        drill_faults(args(path, faults_at_source=True), sc)
    assert drill_faults(args(path), sc) is None
    with pytest.raises(ConfigError, match=r"at_s = 3.0 must be in \[0, 2\]"):  # the flight's
        drill_faults(args(path, faults=str(faults), faults_at_source=True, duration=2.0), sc)


def test_a_bad_drill_is_refused_before_anything_opens(tmp_path):
    path = one_vehicle(tmp_path)
    faults = tmp_path / "drill.toml"
    faults.write_text(tomli_w.dumps({"fault": [
        {"kind": "serial_unplug", "vehicles": [3], "at_s": 1.0, "until_s": 2.0}]}))
    p = subprocess.run([sys.executable, "-m", "agent.cli", "ground-station", "--vehicles",
                        str(path), "--swarm", "t-drill", "--faults", str(faults), "--listen",
                        endpoint()], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert p.returncode == 2, p.stderr
    assert "fault 0: vehicles [3] are not vehicles of this flight (guardians 0..0)" in p.stderr
    assert "serial port" not in p.stderr  # nothing was opened


def test_the_summary_of_a_flight_without_an_intruder():
    s = {"reason": "done", "phase": "done", "mission_started": True, "mean_speed_mps": 0.3,
         "max_radius_m": 1.2, "latency": {"n": 0}, "natnet": {"frames": 10},
         "station": {"failsafe_events": 2}}
    text = format_summary(s)
    assert "no intruder" in text and "captured" not in text and "mean speed 0.30" in text

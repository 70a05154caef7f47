"""The vehicles file: the example loads, and bad files are refused with a clear message."""

from __future__ import annotations

import tomllib

import pytest

from agent.errors import ConfigError
from ground_station.poses import Axis
from ground_station.sticks import FailsafeMode
from ground_station.vehicles import (
    VEHICLES_DIR,
    FlightConfig,
    MocapTransport,
    load_vehicles,
    vehicles_from_dict,
)


def example() -> dict:
    return tomllib.loads((VEHICLES_DIR / "testbed.toml").read_text())


def test_testbed_example():
    cfg = load_vehicles("testbed")
    assert [v.id for v in cfg.vehicles] == [0, 1, 2, 3, 4]
    assert [v.rigid_body for v in cfg.vehicles] == [1, 2, 3, 4, 5]
    assert cfg.scenario == "testbed"
    assert cfg.mocap.transport is MocapTransport.MULTICAST and cfg.mocap.axis is Axis.Y_UP
    assert cfg.mocap.natnet_version == (4, 1)
    v0, v4 = cfg.vehicles[0], cfg.vehicles[4]
    assert v0.sticks.aux == (1500, 1500) and v0.sticks.thro.max_us == 1850
    assert v0.sticks.altitude.hover_us == 1480 and v4.sticks.altitude.hover_us == 1495
    assert v4.sticks.altitude.kp == 120.0  # the rest of the table still comes from [sticks]
    assert v0.sticks.failsafe.mode is FailsafeMode.LAND
    assert cfg.by_rigid_body()[3].id == 2


def test_serial_override():
    cfg = load_vehicles("testbed").with_serial([f"socket://127.0.0.1:{p}" for p in range(5)])
    assert cfg.vehicles[2].serial == "socket://127.0.0.1:2"
    with pytest.raises(ConfigError, match="one per"):
        load_vehicles("testbed").with_serial(["loop://"])


def refused(data, match):
    with pytest.raises(ConfigError, match=match):
        vehicles_from_dict(data)


def test_refusals():
    d = example()
    d["vehicle"][1]["rigid_body"] = 1
    refused(d, r"vehicle\[1\].rigid_body = 1 is already used by vehicle\[0\]")
    d = example()
    d["vehicle"][2]["id"] = 0
    refused(d, r"vehicle\[2\].id = 0 is already used")
    d = example()
    d["mocap"]["version"] = "2.9"
    refused(d, "mocap.version")
    d = example()
    d["mocap"]["axis"] = "x_up"
    refused(d, "mocap.axis = 'x_up' must be one of 'y_up', 'z_up'")
    d = example()
    d["mocap"]["multicast_group"] = "10.0.0.1"
    refused(d, "not a multicast address")
    d = example()
    d["vehicle"][0]["sticks"] = {"thro": {"max_us": 2500}}
    refused(d, r"vehicle\[0\].sticks.thro.max_us = 2500")
    d = example()
    d["sticks"]["max_tilt_deg"] = 45.0
    refused(d, r"max_tilt_deg = 45.0 must be in \[0.0, 30.0\]")
    d = example()
    d["vehicle"][0]["colour"] = "red"
    refused(d, r"unknown key\(s\) vehicle\[0\].colour")
    d = example()
    d["vehicle"][0]["rigid_body"] = "one"
    refused(d, "must be an integer")
    d = example()
    d["sticks"]["aux"] = [1500] * 5
    refused(d, "at most 4")
    d = example()
    del d["vehicle"]
    refused(d, "no \\[\\[vehicle\\]\\]")
    d = example()
    d["serial"]["keepalive_hz"] = 5.0
    refused(d, "100 ms")


def test_missing_file():
    with pytest.raises(ConfigError, match="unknown vehicles file 'nope'"):
        load_vehicles("nope")


def test_flight_settings_default_to_the_sequencer_s_values():
    d = example()
    del d["flight"]  # a file written before [flight] existed flies as before
    cfg = vehicles_from_dict(d)
    assert cfg.flight == FlightConfig()
    assert load_vehicles("testbed").flight == FlightConfig()  # the example states the defaults
    f = FlightConfig()
    assert (f.hold_kp, f.hold_kd, f.hold_max) == (1.0, 1.5, 1.0)
    assert (f.hover_tol_m, f.hover_vz, f.hover_hold_s) == (0.1, 0.25, 0.5)
    assert (f.land_rate, f.landed_z, f.land_timeout_s) == (0.4, 0.08, 10.0)
    d = example()
    d["flight"] = {"land_rate": 0.25}
    cfg = vehicles_from_dict(d)
    assert cfg.flight.land_rate == 0.25 and cfg.flight.landed_z == 0.08
    d["flight"] = {"land_rate": 0.0}
    refused(d, "flight.land_rate = 0.0 must be > 0")
    d["flight"] = {"descent": 1.0}
    refused(d, r"unknown key\(s\) flight.descent")


def test_a_relative_scenario_resolves_from_the_vehicles_file_s_folder(tmp_path, monkeypatch):
    import tomli_w

    from agent.config import load_scenario, scenario_toml

    lab = tmp_path / "lab"
    (lab / "scenarios").mkdir(parents=True)
    scenario_file = lab / "scenarios" / "x.toml"
    scenario_file.write_text(scenario_toml(load_scenario("testbed", {"name": "x-lab"})))
    d = example()
    for scenario in ("scenarios/x.toml", "./scenarios/x.toml"):
        d["scenario"] = scenario
        (lab / "vehicles.toml").write_text(tomli_w.dumps(d))
        monkeypatch.chdir(tmp_path)  # another folder: the path is not the current one's
        cfg = load_vehicles(lab / "vehicles.toml")
        assert cfg.scenario == str(lab / scenario)
        assert load_scenario(cfg.scenario).name == "x-lab"
    for kept in ("testbed", str(scenario_file)):  # a preset name, an absolute path: as written
        d["scenario"] = kept
        (lab / "vehicles.toml").write_text(tomli_w.dumps(d))
        assert load_vehicles(lab / "vehicles.toml").scenario == kept

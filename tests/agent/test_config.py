"""agent/config.py: presets load; bad files are refused naming the field, the value and the rule."""

from __future__ import annotations

import copy
import json
import math
import tomllib

import pytest

from agent.config import (
    SCENARIO_DIR,
    Formation,
    load_scenario,
    preset_names,
    scenario_from_dict,
    scenario_toml,
    toml_text,
    with_overrides,
)
from agent.errors import ConfigError

BASE = tomllib.loads((SCENARIO_DIR / "fig5.toml").read_text())


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def write_toml(path, data: dict) -> None:
    """A tiny TOML writer for flat sections (all a scenario file has)."""
    top = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    lines = top[:]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")


def variant(tmp_path, edits: dict, drop: tuple[str, ...] = ()):
    """Write fig5 with dotted-key edits (and keys or sections dropped); return its path."""
    data = copy.deepcopy(BASE)
    for key, value in edits.items():
        node = data
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    for key in drop:
        node = data
        *head, last = key.split(".")
        for part in head:
            node = node[part]
        del node[last]
    path = tmp_path / "bad.toml"
    write_toml(path, data)
    return path


def refused(path) -> str:
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg, "one line"
    assert str(path) in msg, "names the file"
    return msg


# (edits, substrings the message must contain: field, value, rule)
BAD = [
    ({"perception.rho_p": 1.0}, ["perception.rho_p = 1.0", "perception.rho_a = 1.0",
                                 "rho_p < rho_a"]),
    ({"perception.rho_p": 1.7}, ["perception.rho_p = 1.7", "rho_p < rho_a"]),
    ({"gains.c": 1.0}, ["gains.c = 1.0", "eq. (3)", "u_max / rho_a", "= 1"]),
    ({"gains.c": 3.5, "vehicle.u_max": 2.0}, ["gains.c = 3.5", "eq. (3)", "2.0 / 1.0"]),
    ({"gains.c": 0.0}, ["gains.c = 0.0", "positive"]),
    ({"gains.c": -0.2}, ["gains.c = -0.2", "positive"]),
    ({"vehicle.u_max": 0}, ["vehicle.u_max = 0", "positive"]),
    ({"vehicle.u_max": -1.0}, ["vehicle.u_max = -1.0", "positive"]),
    ({"vehicle.u_max": math.inf}, ["vehicle.u_max = inf", "finite"]),
    ({"vehicle.delay_s": -0.1}, ["vehicle.delay_s = -0.1", ">= 0"]),
    ({"perception.rho_a": 0.0}, ["perception.rho_a = 0.0", "positive"]),
    ({"gains.b": 0.0}, ["gains.b = 0.0", "positive"]),
    ({"gains.k_center": -5.0}, ["gains.k_center = -5.0", "positive"]),
    ({"gains.k_avoid": -1.0}, ["gains.k_avoid = -1.0", ">= 0"]),
    ({"gains.k_avoid": 1.0}, ["gains.rho_avoid = 0.0", "k_avoid > 0"]),
    ({"timing.dt": 0.0}, ["timing.dt = 0.0", "positive"]),
    ({"swarm.n": 0}, ["swarm.n = 0", "at least 1"]),
    # NaN
    ({"vehicle.u_max": math.nan}, ["vehicle.u_max = nan", "NaN"]),
    ({"gains.c": math.nan}, ["gains.c = nan", "NaN"]),
    ({"gains.h_des": math.nan}, ["gains.h_des = nan", "NaN"]),
    ({"intruder.arrival_window_s": [math.nan, 2.0]}, ["arrival_window_s[0] = nan", "NaN"]),
    # unknown keys
    ({"vehicle.u_mx": 1.0}, ["vehicle.u_mx", "allows", "u_max"]),
    ({"gains.K_avoid": 1.0}, ["gains.K_avoid", "allows", "k_avoid"]),
    ({"extras.x": 1}, ["unknown key", "extras", "top level"]),
    # wrong types
    ({"vehicle.u_max": "fast"}, ["vehicle.u_max = 'fast'", "must be a number"]),
    ({"vehicle.u_max": True}, ["vehicle.u_max = True", "must be a number"]),
    ({"swarm.n": 2.5}, ["swarm.n = 2.5", "integer"]),
    ({"swarm.n": "12"}, ["swarm.n = '12'", "integer"]),
    ({"swarm.formation": "ring"}, ["swarm.formation = 'ring'", "'orbit'", "'static'"]),
    ({"intruder.arrival_window_s": [1.0]}, ["intruder.arrival_window_s = [1.0]", "2 values"]),
    ({"name": 3}, ["name = 3", "string"]),
    ({"seed": -1}, ["seed = -1", "non-negative integer"]),
    # rules between fields
    ({"intruder.v_t": 2.0}, ["exactly one of v_t and gamma", "v_t=2.0", "gamma=0.9"]),
    ({"swarm.eps": 1.0, "swarm.omega": 0.5}, ["either (r_min, v_max) or (eps, omega)"]),
    ({"swarm.r_min": 2.0}, ["swarm.r_min = 2.0", "v_max^2 / u_max"]),
    ({"swarm.r_min": None, "swarm.v_max": None, "swarm.eps": 1.0, "swarm.omega": 1.5},
     ["swarm.omega = 1.5", "[0, 1]"]),
    ({"intruder.arrival_window_s": [3.0, 1.0]}, ["arrival_window_s = [3.0, 1.0]", "lo <= hi"]),
]


def _drop_none(edits):
    return {k: v for k, v in edits.items() if v is not None}, tuple(
        k for k, v in edits.items() if v is None)


@pytest.mark.parametrize("edits,needles", BAD, ids=[" ".join(e) for e, _ in BAD])
def test_bad_files_are_refused_with_field_value_and_rule(tmp_path, edits, needles):
    keep, drop = _drop_none(edits)
    msg = refused(variant(tmp_path, keep, drop))
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


@pytest.mark.parametrize("drop,needle", [
    (("gains",), "missing section [gains]"),
    (("vehicle.u_max",), "missing vehicle.u_max"),
    (("perception.rho_a",), "missing perception.rho_a"),
])
def test_missing_parts_are_named(tmp_path, drop, needle):
    assert needle in refused(variant(tmp_path, {}, drop))


def test_not_toml_and_not_a_table(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[vehicle\nu_max = 1\n")
    assert "not valid TOML" in refused(path)
    assert "[vehicle] must be a table" in refused(variant(tmp_path, {"vehicle": 3}))


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ConfigError) as info:
        load_scenario("fig99")
    for name in preset_names():
        assert name in str(info.value)
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario("/nonexistent/dir/x.toml")


@pytest.mark.parametrize("name", preset_names())
def test_presets_load_and_round_trip(name):
    s = load_scenario(name)
    assert s.name == name
    assert scenario_from_dict(s.to_dict()) == s
    assert json.loads(json.dumps(s.to_dict())) == s.to_dict()
    assert s.gains.c < s.vehicle.u_max / s.perception.rho_a  # eq. (3)
    assert s.perception.rho_p < s.perception.rho_a  # (A2)
    assert s.sense_range >= s.perception.rho_a and s.cell_size >= s.sense_range
    assert s.ticks == round(s.timing.duration_s / s.timing.dt)


def test_preset_numbers_are_the_papers():
    assert set(preset_names()) >= {"fig5", "static", "testbed"}
    fig5 = load_scenario("fig5")
    assert (fig5.alpha, fig5.gamma, fig5.swarm.n) == (0.5, pytest.approx(0.9), 12)
    tb = load_scenario("testbed")
    assert tb.alpha == pytest.approx(2 / 3) and tb.gamma == pytest.approx(1.43, abs=5e-3)
    st = load_scenario("static")
    assert st.swarm.formation is Formation.STATIC and st.gamma > 2 / (1 - st.alpha)  # Cor. 1


def test_overrides_are_validated():
    s = load_scenario("fig5", {"swarm.n": 4, "intruder.gamma": 0.5})
    assert s.swarm.n == 4 and s.gamma == pytest.approx(0.5)
    with pytest.raises(ConfigError, match=r"gains\.c = 2\.0 breaks eq\. \(3\)"):
        load_scenario("fig5", {"gains.c": 2.0})
    with pytest.raises(ConfigError, match=r"perception\.rho_p = 1\.2"):
        with_overrides(s, {"perception.rho_p": 1.2})
    assert with_overrides(s, {"gains.r_max": "inf"}).gains.r_max == math.inf


def test_overrides_check_values_as_the_loader_does():
    s = load_scenario("fig5")
    assert with_overrides(s, {"swarm.n": 4, "seed": 3}) == load_scenario("fig5", {
        "swarm.n": 4, "seed": 3})
    assert with_overrides(s, {"intruder.arrival_window_s": [1, 3]}).intruder.arrival_window_s \
        == (1.0, 3.0)
    for bad, words in (({"swarm.n": 2.0}, "swarm.n = 2.0 must be an integer"),
                       ({"swarm.n": True}, "swarm.n = True must be an integer"),
                       ({"gains.b": "x"}, "gains.b = 'x' must be a number"),
                       ({"swarm.bogus": 1}, "unknown key(s) swarm.bogus")):
        with pytest.raises(ConfigError) as exc:
            with_overrides(s, bad)
        assert words in str(exc.value)


@pytest.mark.parametrize("name", preset_names())
def test_scenario_toml_reads_back_as_the_same_scenario(name, tmp_path):
    s = load_scenario(name)
    path = tmp_path / "s.toml"
    path.write_text(scenario_toml(s))
    assert load_scenario(path) == s  # the text names the scenario, so not after the file


def test_toml_text_writes_tables_and_lists_of_tables():
    data = {"scenario": "a b.toml", "mocap": {"port": 1511, "rate": 2.5, "nested": {"q": [1, 2]}},
            "sticks": {"r_max": math.inf, "reverse": [True, False]},
            "vehicle": [{"id": 0, "name": "hil-0"}, {"id": 1, "name": 'q"\u00e9'}],
            "odd key": {"k.k": 1}}
    assert tomllib.loads(toml_text(data)) == data
    with pytest.raises(ConfigError, match="cannot write"):
        toml_text({"x": object()})


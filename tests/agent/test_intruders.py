"""Intruder strategies (agent.intruders), the intruder tables of a scenario, the assignment rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.config import (
    load_scenario,
    scenario_from_dict,
    scenario_toml,
    with_overrides,
)
from agent.errors import ConfigError
from agent.intruders import (
    Intruders,
    IntruderState,
    intruder_specs,
    registry,
    strategy,
)
from agent.perception import Kind, perceive, yielded
from simulator.initial import initial_guardians, initial_intruders, intruder_line


def _fig5(**over):
    return load_scenario("fig5", over)


def _fly(scenario, seed, ticks, guardians=None):
    """Step the scenario's intruders `ticks` times against fixed guardians (N, 2) or none."""
    rng = np.random.default_rng(seed)
    g_pos, _ = initial_guardians(scenario, rng)
    fleet, st = initial_intruders(scenario, rng, g_pos)
    g = np.zeros((0, 2)) if guardians is None else np.asarray(guardians, dtype=float)
    states = [st]
    dt = scenario.timing.dt
    for k in range(ticks):
        st = fleet.step(st, (k + 1) * dt, g, np.zeros_like(g))
        states.append(st)
    return fleet, states


def test_the_builtins_are_registered():
    assert {"straight", "offset", "weave", "evasive", "decoy"} <= set(registry())
    assert strategy("evasive").reactive and not strategy("straight").reactive
    assert strategy("decoy").bodies == 2


def test_one_straight_intruder_is_the_line_of_intruder_line_bit_for_bit():
    sc = _fig5()
    rng = np.random.default_rng(11)
    g_pos, _ = initial_guardians(sc, rng)
    r0, v = intruder_line(sc, rng, g_pos)
    _, states = _fly(sc, 11, 200)
    for k, st in enumerate(states):
        assert st.pos.shape == (1, 2)
        assert np.array_equal(st.pos[0], r0 + v * (k * sc.timing.dt))
        assert np.array_equal(st.vel[0], v)


def test_count_gives_independent_draws_and_ids_in_order():
    sc = _fig5(**{"intruder.count": 3})
    specs = intruder_specs(sc)
    assert [s.index for s in specs] == [0, 1, 2] and [s.copy for s in specs] == [0, 1, 2]
    _, states = _fly(sc, 5, 0)
    heading = np.arctan2(states[0].vel[:, 1], states[0].vel[:, 0])
    assert len(set(np.round(heading, 9))) == 3
    # the first intruder draws exactly what a one-intruder scenario draws
    _, one = _fly(_fig5(), 5, 0)
    assert np.array_equal(states[0].pos[0], one[0].pos[0])


def test_offset_misses_the_aim_point_by_miss_m():
    sc = _fig5(**{"intruder.strategy": "offset", "intruder.params": {"miss_m": 0.7}})
    _, states = _fly(sc, 2, 0)
    r0, v = states[0].pos[0], states[0].vel[0]
    u = v / np.linalg.norm(v)
    assert abs((r0[0] * u[1] - r0[1] * u[0]) - (-0.7)) < 1e-12  # 0.7 m left of the heading


def test_weave_follows_its_sinusoid_and_an_unflyable_weave_is_refused():
    a, period = 0.2, 3.0
    sc = _fig5(**{"intruder.strategy": "weave",
                  "intruder.params": {"amplitude_m": a, "period_s": period}})
    _, states = _fly(sc, 4, 150)
    c = states[0].course
    unit = c.v[0] / np.linalg.norm(c.v[0])
    normal = np.array([-unit[1], unit[0]])
    for k in (0, 37, 150):
        t = k * sc.timing.dt
        lateral = (states[k].pos[0] - c.at(t)[0]) @ normal
        assert lateral == pytest.approx(a * math.sin(2 * math.pi * t / period), abs=1e-12)
    with pytest.raises(ConfigError, match=r"lateral acceleration of .* more than the intruder's "
                       r"u_max = 1: lower the amplitude"):
        _fig5(**{"intruder.strategy": "weave",
                 "intruder.params": {"amplitude_m": 2.0, "period_s": 1.0}})


def test_decoy_is_a_pair_the_follower_delayed_and_turned():
    sc = _fig5(**{"intruder.strategy": "decoy", "intruder.heading_deg": 0.0,
                  "intruder.arrival_s": 3.0,
                  "intruder.params": {"delay_s": 1.5, "angle_deg": 90.0}})
    specs = intruder_specs(sc)
    assert [(s.role, s.copy) for s in specs] == [(0, 0), (1, 0)]
    _, states = _fly(sc, 0, 0)
    lead, follow = states[0].course.r0, states[0].course.v
    assert np.allclose(lead[0] + follow[0] * 3.0, 0.0, atol=1e-12)  # lead at O at 3 s
    assert np.allclose(lead[1] + follow[1] * 4.5, 0.0, atol=1e-12)  # follower 1.5 s later
    assert np.allclose(follow[1] / np.linalg.norm(follow[1]), [0.0, 1.0], atol=1e-12)


def test_evasive_keeps_its_line_until_a_guardian_is_within_its_sensing_range():
    sc = _fig5(**{"intruder.strategy": "evasive", "intruder.heading_deg": 0.0,
                  "intruder.arrival_s": 4.0, "intruder.sense_range": 0.5})
    speed = sc.v_t
    far = [[0.0, 0.8]]  # 0.8 m from its line: never within 0.5 m
    _, states = _fly(sc, 0, 400, far)
    for k, st in enumerate(states):
        assert np.array_equal(st.pos[0], st.course.at(k * sc.timing.dt)[0])
    near = [[0.0, 0.3]]
    _, states = _fly(sc, 0, 400, near)
    dt, u = sc.timing.dt, sc.vehicle.u_max
    dist = [np.linalg.norm(st.pos[0] - near[0]) for st in states]
    assert min(dist) > 0.3 + 1e-3  # it turned away (its line passes 0.3 m from the guardian)
    for a, b in zip(states, states[1:], strict=False):
        assert np.linalg.norm(b.vel[0]) == pytest.approx(speed, rel=1e-12)
        assert np.linalg.norm(b.vel[0] - a.vel[0]) <= u * dt * (1 + 1e-9) + 1e-12
    assert np.allclose(states[-1].vel[0], states[0].vel[0])  # heading restored when clear
    assert states[-1].mode[0] == 1


def test_evasive_reacts_to_the_nearest_guardians_most():
    sc = _fig5(**{"intruder.strategy": "evasive", "intruder.heading_deg": 0.0,
                  "intruder.arrival_s": 4.0, "intruder.sense_range": 2.0})
    fleet = Intruders.of(sc)
    spec = fleet.specs[0]
    s = IntruderState(np.zeros((1, 2)), np.array([[spec.body.speed, 0.0]]),
                      _course(spec.body.speed), np.zeros(1, np.int8))
    # a guardian 0.2 m to the left and one 1.5 m to the right: it turns right
    out = fleet.step(s, 0.02, np.array([[0.0, 0.2], [0.0, -1.5]]), np.zeros((2, 2)))
    assert out.vel[0, 1] < 0


def _course(speed):
    from agent.intruders import Course

    return Course(np.array([[-5.0, 0.0]]), np.array([[speed, 0.0]]))


def test_intruder_tables_read_write_and_refuse():
    base = load_scenario("fig5").to_dict()
    data = dict(base, intruder=[dict(base["intruder"]),
                                {"gamma": 0.5, "strategy": "evasive", "count": 2,
                                 "arrival_window_s": [8.0, 9.0]}])
    sc = scenario_from_dict(data)
    assert [s.strategy.name for s in intruder_specs(sc)] == ["straight", "evasive", "evasive"]
    assert intruder_specs(sc)[1].body.speed == pytest.approx(sc.speed_of(sc.intruders[1]))
    import tomllib

    again = scenario_from_dict(tomllib.loads(scenario_toml(sc)))
    assert again == sc
    assert isinstance(again.to_dict()["intruder"], list)
    assert isinstance(load_scenario("fig5").to_dict()["intruder"], dict)
    with pytest.raises(ConfigError, match=r"unknown intruder strategy 'zigzag': installed are "
                       r"decoy, evasive, offset, straight, weave"):
        with_overrides(sc, {"intruder.strategy": "zigzag"})
    with pytest.raises(ConfigError, match=r"intruder\[1\]\.params\.amplitude_m"):
        bad = dict(data, intruder=[data["intruder"][0],
                                   dict(data["intruder"][1], params={"amplitude_m": 1})])
        scenario_from_dict(bad)
    with pytest.raises(ConfigError, match=r"intruder.count = 0 must be at least 1"):
        _fig5(**{"intruder.count": 0})
    with pytest.raises(ConfigError, match=r"\[intruder\[1\]\] needs exactly one of v_t and gamma"):
        scenario_from_dict(dict(base, intruder=[base["intruder"], {"strategy": "straight"}]))


def test_nearer_leaves_an_intruder_to_a_nearer_teammate():
    ids = np.array([0, 1, 1000])
    kinds = np.array([Kind.GUARDIAN, Kind.GUARDIAN, Kind.INTRUDER])
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [0.5, 0.0]])
    vel = np.zeros((3, 2))
    kw = {"rho_p": 0.6, "rho_a": 1.0, "sense_range": 1.0}
    for rule, want in (("none", 1000), ("nearer", None)):
        seen = perceive(0, pos[0], ids, kinds, pos, vel, frozenset(), None, assignment=rule,
                        **kw)
        assert seen.target == want, rule
    seen = perceive(1, pos[1], ids, kinds, pos, vel, frozenset(), None, assignment="nearer", **kw)
    assert seen.target == 1000
    # a pursuit under way is kept under either rule
    seen = perceive(0, pos[0], ids, kinds, pos, vel, frozenset({1000}), 1000,
                    assignment="nearer", **kw)
    assert seen.target == 1000
    # with a second intruder near guardian 0 only, it takes that one instead
    ids2 = np.array([0, 1, 1000, 1001])
    kinds2 = np.array([Kind.GUARDIAN, Kind.GUARDIAN, Kind.INTRUDER, Kind.INTRUDER])
    pos2 = np.array([[0.0, 0.0], [0.3, 0.0], [0.5, 0.0], [-0.55, 0.0]])
    seen = perceive(0, pos2[0], ids2, kinds2, pos2, np.zeros((4, 2)), frozenset(), None,
                    assignment="nearer", **kw)
    assert seen.target == 1001


def test_yielded_breaks_ties_by_id_and_ignores_non_teammates():
    d_self = np.array([0.4])
    d_team = np.array([[0.4], [0.1]])
    assert yielded(d_self, d_team, np.array([True, False]), 3, np.array([2, 9]))[0]
    assert not yielded(d_self, d_team, np.array([True, False]), 1, np.array([2, 9]))[0]
    assert not yielded(d_self, d_team, np.array([False, False]), 1, np.array([2, 9]))[0]

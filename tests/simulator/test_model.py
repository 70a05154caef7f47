"""WorldModel: a deterministic function of (scenario, seed, commands); cells; ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.cells import cell_of, cells_for_disk
from agent.config import load_scenario, with_overrides
from agent.control import law_params
from agent.controller import Bodies, MemoryState, decide
from agent.messages import INTRUDER_ID
from agent.perception import Kind, Phase
from simulator.model import WorldModel


def _poses(model: WorldModel) -> list[tuple]:
    return [(c.cell, c.ids, c.kinds, c.pos, c.vel) for c in model.cells()]


def _closed_loop(scenario, seed, ticks=None):
    """Every guardian runs `decide` on the cells of its disk, as the agent process does."""
    model = WorldModel(scenario, seed)
    law = law_params(scenario)
    memory = {g: MemoryState() for g in range(model.n)}
    events = list(model.events)
    for _ in range(scenario.ticks if ticks is None else ticks):
        cells = {c.cell: c for c in model.cells()}
        cmds, pursuit = {}, {}
        for g in range(model.n):
            own = next(c for c in cells.values() if g in c.ids)
            pos = own.positions[own.ids.index(g)]
            need = set(cells_for_disk(pos, scenario.sense_range, scenario.cell_size))
            used = [cells[c] for c in sorted(need | {own.cell}) if c in cells]
            d = decide(g, Bodies.merge(used), memory[g], scenario, law)
            memory[g] = d.state
            cmds[g] = d.acc
            if d.phase == Phase.PURSUIT:
                pursuit[g] = d.state.target
        events += model.step(cmds, pursuit)
    return model, events


def test_same_seed_same_bits_different_seed_differs():
    s = load_scenario("fig5", {"vehicle.accel_noise": 0.3})
    rng = np.random.default_rng(7)
    cmds = [{g: rng.normal(size=2) for g in range(s.swarm.n)} for _ in range(30)]
    a, b, c = WorldModel(s, 3), WorldModel(s, 3), WorldModel(s, 4)
    for k in range(30):
        assert _poses(a) == _poses(b)
        for m in (a, b, c):
            m.step(cmds[k])
    assert _poses(a) == _poses(b)
    assert _poses(a) != _poses(c)


def test_cells_hold_every_body_once_sorted_by_id_inside_bounds():
    s = load_scenario("fig5")
    m = WorldModel(s, 11)
    cells = m.cells()
    assert [c.cell for c in cells] == sorted(c.cell for c in cells)
    ids = [i for c in cells for i in c.ids]
    assert sorted(ids) == [*range(s.swarm.n), INTRUDER_ID]
    for c in cells:
        assert list(c.ids) == sorted(c.ids)
        assert c.tick == 0 and c.src == "world"
        for i, k, p in zip(c.ids, c.kinds, c.positions, strict=True):
            assert k == (Kind.INTRUDER if i == INTRUDER_ID else Kind.GUARDIAN)
            assert cell_of(p, s.cell_size) == c.cell
    assert s.cell_size == pytest.approx(1.25 * s.perception.rho_a)


def test_missing_command_is_zero_acceleration_failsafe():
    s = load_scenario("static", {"swarm.n": 3})
    a, b, c = WorldModel(s, 0), WorldModel(s, 0), WorldModel(s, 0)
    a.step({})
    b.step({0: np.zeros(2), 1: np.zeros(2), 2: np.zeros(2)})
    c.step({1: np.array([0.5, 0.0])})
    assert _poses(a) == _poses(b)
    assert np.array_equal(a.vehicles.pos[[0, 2]], c.vehicles.pos[[0, 2]])
    assert c.vehicles.vel[1, 0] == pytest.approx(0.5 * s.timing.dt)  # no delay in static


def test_intruder_flies_straight_through_guardian_0_at_arrival():
    s = load_scenario("static")  # aim = guardian 0, arrival_s = 3
    m = WorldModel(s, 5)
    g0 = m.vehicles.pos[0].copy()
    r0, v = m.intruder()
    assert np.linalg.norm(v) == pytest.approx(s.v_t)
    for _ in range(int(round(3.0 / s.timing.dt))):
        m.step({})
    r, _ = m.intruder()
    assert np.allclose(r, g0, atol=1e-9)
    assert np.allclose(r, r0 + v * 3.0)


def test_static_gamma_in_r3_is_captured_by_guardian_0():
    s = load_scenario("static", {"swarm.n": 3, "timing.duration_s": 8.0})
    assert s.gamma > 2 / (1 - s.alpha)  # Cor. 1, region R3
    model, events = _closed_loop(s, 0)
    kinds = [e.kind for e in events]
    assert kinds.index("encounter") < kinds.index("pursuit_start") < kinds.index("capture")
    sm = model.summary()
    assert sm["captured"] and sm["capturer"] == 0
    start = next(e for e in events if e.kind == "pursuit_start")
    # Definition 1 on a finite horizon: held within rho_a for capture_hold_s from the start
    hold = s.timing.capture_hold_s
    assert sm["t_capture_s"] == pytest.approx(start.t + hold, abs=2 * s.timing.dt)
    assert sm["closest_approach_m"] < s.perception.rho_p
    assert "escape" not in kinds


def test_static_gamma_below_one_escapes_never_captured():
    s = with_overrides(load_scenario("static", {"swarm.n": 3, "timing.duration_s": 8.0}),
                       {"intruder.gamma": 0.8})
    assert s.gamma < 1  # Prop. 1, region R1
    model, events = _closed_loop(s, 0)
    kinds = [e.kind for e in events]
    assert "pursuit_start" in kinds and "escape" in kinds
    assert "capture" not in kinds
    assert not model.summary()["captured"] and model.summary()["capturer"] is None


def test_closest_approach_reports_origin_and_each_guardian():
    s = load_scenario("static", {"swarm.n": 4, "timing.duration_s": 6.0})
    m = WorldModel(s, 2)
    for _ in range(s.ticks):
        m.step({})
    ev = m.closest_approach()
    assert ev.kind == "closest_approach"
    assert len(ev.data["to_guardian_m"]) == 4
    assert ev.data["nearest_guardian"] == 0 and ev.data["closest_m"] < 1e-6
    # the line through guardian 0 (at distance 3 from O) passes O at distance <= 3
    assert ev.data["to_origin_m"] <= s.swarm.ring_radius + 1e-9
    assert math.isfinite(m.summary()["closest_to_origin_m"])

"""Initial conditions: orbits of eq. (9) with the requested (R_min, v_max), the intruder's line,
and the per-seed draw order the world process and the batch engine share."""

from __future__ import annotations

import numpy as np
import pytest

from agent import theory
from agent.config import load_scenario, with_overrides
from simulator import batch
from simulator.initial import initial_guardians, intruder_line, orbit_table

ORBITS = [(0.0, 1.5), (0.1, 0.5), (0.3, 1.2), (0.8, 1.0), (0.49, 0.7)]


@pytest.mark.parametrize(("r_min", "v_max"), ORBITS)
def test_orbit_guardians_carry_the_energy_of_their_orbit(r_min, v_max):
    """Every sampled guardian has E = v^2/2 + U(|r|) (eq. 10, Remark 1's general U) equal to
    E(v_max, R_min), closest distance R_min and top speed v_max."""
    sc = with_overrides(load_scenario("fig5"), {"swarm.r_min": r_min, "swarm.v_max": v_max})
    kw = {"u_max": 1.0, "potential": "general", "k_center": sc.gains.k_center}
    pos, vel = initial_guardians(sc, np.random.default_rng(3), (200,))
    assert pos.shape == vel.shape == (200, 12, 2)
    e = np.asarray(theory.energy(np.linalg.norm(vel, axis=-1), np.linalg.norm(pos, axis=-1),
                                 **kw))
    e_orbit = theory.energy(v_max, r_min, **kw)
    assert np.max(np.abs(e - e_orbit)) < 5e-3 * e_orbit, (e.min(), e.max(), e_orbit)
    table_r, table_v = orbit_table(r_min, v_max, 1.0, sc.gains.k_center)
    assert np.min(np.linalg.norm(table_r, axis=-1)) == pytest.approx(r_min, abs=1e-3)
    assert np.max(np.linalg.norm(table_v, axis=-1)) == pytest.approx(v_max, rel=1e-3)


def test_orbit_phases_and_orientations_are_spread():
    """Phase uniform in time over the radial period and orientation uniform: the mean position
    of many guardians is near O and the senses of rotation are balanced (spin = random)."""
    sc = with_overrides(load_scenario("fig5"), {"swarm.r_min": 0.3, "swarm.v_max": 1.2})
    pos, vel = initial_guardians(sc, np.random.default_rng(0), (500,))
    assert np.linalg.norm(pos.reshape(-1, 2).mean(axis=0)) < 0.05
    h = pos[..., 0] * vel[..., 1] - pos[..., 1] * vel[..., 0]
    assert np.all(np.abs(np.abs(h) - 0.3 * 1.2) < 5e-3)  # angular momentum R_min v_max
    ccw = np.mean(h > 0)
    assert 0.45 < ccw < 0.55, ccw  # 6000 fair coins: 0.5 +- 0.02 at 99.8 %


def test_intruder_passes_the_aim_point_at_its_arrival_time():
    sc = load_scenario("fig5")
    d = batch.draw(sc, batch.trial_seeds(7, 300))
    tr = batch.place(sc, d)
    lo, hi = sc.intruder.arrival_window_s
    arrival = lo + (hi - lo) * d.intruder["arrival"]
    at_o = tr.r0 + tr.v_t * arrival[:, None]
    assert np.max(np.abs(at_o)) < 1e-12
    assert np.allclose(np.linalg.norm(tr.v_t, axis=-1), sc.v_t)
    assert lo <= arrival.min() and arrival.max() <= hi
    # through a guardian's initial position (Prop. 1's easiest case), with a lateral offset
    st = with_overrides(load_scenario("static"), {"intruder.miss_distance": 0.2})
    rng = np.random.default_rng(1)
    pos, _ = initial_guardians(st, rng)
    r0, v = intruder_line(st, rng, pos)
    t = st.intruder.arrival_s
    u, off = v / np.linalg.norm(v), r0 + v * t - pos[0]
    assert u[0] * off[1] - u[1] * off[0] == pytest.approx(0.2, abs=1e-12)  # left of heading


@pytest.mark.parametrize("preset", ["fig5", "static", "testbed"])
def test_batch_draws_each_trial_exactly_as_the_world_does_for_its_seed(preset):
    """Trial k of a batch = `default_rng(s_k)`, guardians, then intruder (the world's order)."""
    sc = load_scenario(preset)
    seeds = batch.trial_seeds(11, 5)
    tr = batch.initial_trials(sc, seeds)
    for k, s in enumerate(seeds):
        rng = np.random.default_rng(int(s))
        pos, vel = initial_guardians(sc, rng)
        r0, v = intruder_line(sc, rng, pos)
        assert np.array_equal(tr.pos[k], pos) and np.array_equal(tr.vel[k], vel)
        assert np.array_equal(tr.r0[k], r0) and np.array_equal(tr.v_t[k], v)

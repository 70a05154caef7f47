"""agent/control.py's velocity alignment (beyond the paper, docs/theory.md): F_align =
K_align (vbar_i - v_i), by its properties, inside eq. (13)'s swarming bracket, and the same bits
from the agent's perceived bodies as from the engines' masked slots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.config import load_scenario
from agent.control import align_force, guardian_accel, law_params
from agent.controller import Bodies, MemoryState, decide
from agent.errors import ConfigError
from agent.messages import INTRUDER_ID
from agent.perception import Kind, Phase
from simulator import batch

PROPS = settings(max_examples=100, deadline=None)
small = st.floats(-3.0, 3.0, allow_nan=False)


def _cloud(rng: np.random.Generator, m: int, spread: float = 0.6):
    r = rng.normal(size=2) * 0.3
    r_nb = r + rng.normal(size=(m, 2)) * spread
    return r, rng.normal(size=2), r_nb, rng.normal(size=(m, 2))


@PROPS
@given(st.integers(0, 2**32 - 1), st.integers(1, 8), small, small)
def test_zero_for_identical_velocities(s, m, vx, vy):
    rng = np.random.default_rng(s)
    r, _, r_nb, _ = _cloud(rng, m)
    v = np.array([vx, vy])
    f = align_force(v, r, r_nb, np.tile(v, (m, 1)), np.ones(m, bool), 1.7, 1e9)
    assert np.all(np.abs(f) <= 1e-12 * (1 + np.abs(v)))


@PROPS
@given(st.integers(0, 2**32 - 1), st.integers(1, 8), st.floats(0.01, 10.0))
def test_is_the_gain_times_the_mean_velocity_minus_v_and_pulls_toward_it(s, m, k):
    rng = np.random.default_rng(s)
    r, v, r_nb, v_nb = _cloud(rng, m)
    mask = rng.random(m) < 0.7
    near = mask & (np.linalg.norm(r_nb - r, axis=1) <= 0.8)
    f = align_force(v, r, r_nb, v_nb, mask, k, 0.8)
    if not near.any():
        assert np.array_equal(f, np.zeros(2))
        return
    gap = v_nb[near].mean(axis=0) - v
    assert np.allclose(f, k * gap, rtol=1e-12, atol=1e-12)
    assert f @ gap >= 0  # toward the neighbours' mean velocity, never away


def test_masked_and_distant_slots_have_exactly_zero_weight():
    """Garbage (even huge) velocities in masked slots or beyond rho_align change no bit; nobody
    in range gives exactly 0."""
    rng = np.random.default_rng(3)
    r, v, r_nb, v_nb = _cloud(rng, 5, spread=0.3)
    f = align_force(v, r, r_nb, v_nb, np.ones(5, bool), 0.9, 10.0)
    pad_r = np.vstack([r_nb[:2], r + [0.1, 0.0], r_nb[2:], r + [50.0, 0.0]])
    pad_v = np.vstack([v_nb[:2], [1e30, -1e30], v_nb[2:], [7.0, 7.0]])
    pad_m = np.array([True, True, False, True, True, True, True])
    assert np.array_equal(align_force(v, r, pad_r, pad_v, pad_m, 0.9, 10.0), f)
    assert np.array_equal(align_force(v, r, r_nb, v_nb, np.zeros(5, bool), 0.9, 10.0),
                          np.zeros(2))
    assert np.array_equal(align_force(v, r, r_nb + 100.0, v_nb, np.ones(5, bool), 0.9, 10.0),
                          np.zeros(2))


def test_broadcasts_over_leading_axes_with_the_bits_of_one_call_each():
    rng = np.random.default_rng(11)
    a, n, m = 3, 4, 6
    r, v = rng.normal(size=(a, n, 2)) * 0.5, rng.normal(size=(a, n, 2))
    r_nb, v_nb = rng.normal(size=(a, n, m, 2)) * 0.5, rng.normal(size=(a, n, m, 2))
    mask = rng.random((a, n, m)) < 0.6
    f = align_force(v, r, r_nb, v_nb, mask, 1.3, 0.9)
    assert f.shape == (a, n, 2)
    for i in range(a):
        for j in range(n):
            one = align_force(v[i, j], r[i, j], r_nb[i, j], v_nb[i, j], mask[i, j], 1.3, 0.9)
            assert np.array_equal(f[i, j], one)
    assert np.count_nonzero(np.any(f != 0, axis=-1)) > a * n // 2


def _state(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 2)) * 0.6, rng.normal(size=(n, 2)), rng.normal(size=2)


def test_in_eq13_it_is_swarming_only_and_off_at_zero_gain():
    sc0 = load_scenario("fig5")
    sc1 = load_scenario("fig5", {"gains.k_align": 0.8, "gains.rho_align": 0.7})
    p0, p1 = law_params(sc0), law_params(sc1)
    assert (p0.k_align, p0.rho_align, p1.k_align, p1.rho_align) == (0.0, 1.0, 0.8, 0.7)
    pos, vel, _ = _state(5, 2)
    r, v, r_nb, v_nb, mask = pos[0], vel[0], pos[1:], vel[1:], np.ones(4, bool)
    t_r, t_v = np.array([0.3, 0.1]), np.array([-1.0, 0.2])
    for lam in (0.0, 1.0):  # k_align = 0: the law of eq. (13) without F_align, bit for bit
        a0 = guardian_accel(r, v, lam, t_r, t_v, r_nb, v_nb, mask, p0)
        assert np.array_equal(a0, guardian_accel(r, v, lam, t_r, t_v, None, None, None, p0))
    swarm = guardian_accel(r, v, 0.0, t_r, t_v, r_nb, v_nb, mask, p1)
    extra = align_force(v, r, r_nb, v_nb, mask, 0.8, 0.7)
    assert np.any(extra != 0)
    assert np.array_equal(swarm, guardian_accel(r, v, 0.0, t_r, t_v, None, None, None, p1)
                          + extra)
    chase = guardian_accel(r, v, 1.0, t_r, t_v, r_nb, v_nb, mask, p1)
    assert np.array_equal(chase, guardian_accel(r, v, 1.0, t_r, t_v, r_nb, v_nb, mask, p0))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_agents_decision_is_the_engines_bits(seed):
    """decide() on the bodies (it perceives within rho_a, the intruder among them) and the batch
    engine's one call over all N+1 masked slots give the same acceleration, bit for bit."""
    n = 7
    sc = load_scenario("fig5", {"swarm.n": n, "gains.k_align": 1.5, "gains.rho_align": 0.9})
    p = law_params(sc)
    pos, vel, _ = _state(n, seed)
    # the intruder where some guardians perceive it (within rho_a) but none identifies it (A2:
    # within rho_p), so every guardian swarms
    grid = [np.array([x, y]) for x in np.linspace(-2, 2, 41) for y in np.linspace(-2, 2, 41)]
    d = [np.linalg.norm(pos - g, axis=1) for g in grid]
    r_t = next(g for g, di in zip(grid, d, strict=True) if di.min() > 0.55 and di.min() < 0.9)
    v_t = np.array([0.8, -0.3])
    ids = np.array([*range(n), INTRUDER_ID], dtype=np.int64)
    kinds = np.array([Kind.GUARDIAN] * n + [Kind.INTRUDER], dtype=np.int64)
    bodies = Bodies(ids, kinds, np.vstack([pos, r_t]), np.vstack([vel, v_t]))
    decisions = [decide(i, bodies, MemoryState(), sc, p) for i in range(n)]
    assert all(x.phase is Phase.SWARMING for x in decisions)
    agent = np.array([x.acc for x in decisions])
    nb = batch._neighbours(sc, pos[None], vel[None], r_t[None], v_t[None],
                           np.zeros((1, n), bool))
    engine = guardian_accel(pos[None], vel[None], 0.0, None, None, *nb, p)[0]
    assert np.array_equal(agent, engine)
    plain = guardian_accel(pos, vel, 0.0, None, None, None, None, None, p)
    assert np.count_nonzero(np.any(agent != plain, axis=-1)) >= n // 2


def test_configuration_rules_and_the_escape_proof():
    with pytest.raises(ConfigError, match="rho_align"):
        load_scenario("fig5", {"gains.k_align": 1.0, "gains.rho_align": 1.5})  # > rho_a
    with pytest.raises(ConfigError, match="rho_align"):
        load_scenario("fig5", {"gains.rho_align": 0.0})
    with pytest.raises(ConfigError, match="k_align"):
        load_scenario("fig5", {"gains.k_align": -0.1})
    fig5 = load_scenario("fig5", {"gains.h_des": None})
    assert batch.escape_rule(fig5) == "energy"
    assert batch.escape_rule(load_scenario("fig5", {"gains.k_align": 0.5})) is None
    assert load_scenario("fig5", {"gains.k_align": 0.5}).sense_range == 1.0

"""The built-in ``shape`` swarming law (agent.laws, issue 17): its fixed point is the commanded
orbit of eq. (9), it converges there from rest, broadcasts, runs in the agent processes
(recorded and verified bit for bit) and refuses shapes that are no orbit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent import laws, shape_law
from agent.config import load_scenario, scenario_toml
from agent.control import central_force, law_params
from agent.errors import ConfigError
from simulator.batch import run_batch, trial_seeds
from simulator.shape_control import track
from tests.support import run_and_verify, unique_swarm


def _scenario(eps: float, omega: float, **extra):
    return load_scenario("fig5", {"intruder.gamma": 0.9, "swarm.law": "shape",
                                  "swarm.law_params": {"eps": eps, "omega": omega}, **extra})


def _orbit_points(t: shape_law.ShapeTarget, rng: np.random.Generator, m: int):
    """m states on the commanded orbit: radius between R_min and the turning point outside,
    speed from E*, tangential part from h* = +-R_min v_max, any orientation and sense."""
    k, u = t.k_center, t.u_center
    rho = np.linspace(t.r_min, t.r_min + 0.5, 4000)
    pot = np.where(k * rho < u, 0.5 * k * rho**2, u * (rho - 0.5 * u / k))
    h = t.r_min * t.v_max
    v_r2 = 2.0 * (t.energy - pot) - (h / rho) ** 2
    ok = np.flatnonzero(v_r2 >= -1e-9)  # a circle: R_min alone
    rho = rho[ok[rng.integers(0, ok.size, m)]]
    pot = np.where(k * rho < u, 0.5 * k * rho**2, u * (rho - 0.5 * u / k))
    v_t = h / rho
    v_r = np.sqrt(np.maximum(2.0 * (t.energy - pot) - v_t**2, 0.0)) * rng.choice([-1, 1], m)
    sense = rng.choice([-1.0, 1.0], m)
    th = rng.uniform(0, 2 * np.pi, m)
    e_r = np.stack([np.cos(th), np.sin(th)], -1)
    e_t = np.stack([-np.sin(th), np.cos(th)], -1)
    r = rho[:, None] * e_r
    v = v_r[:, None] * e_r + (sense * v_t)[:, None] * e_t
    return r, v


@pytest.mark.parametrize("eps, omega", [(0.45, 0.8), (0.45, 1.0), (0.69, 0.2), (0.3, 0.5)])
def test_on_the_commanded_orbit_the_law_is_eq9_central_force(eps, omega):
    sc = _scenario(eps, omega)
    p = law_params(sc)
    t = p.law_args
    assert isinstance(t, shape_law.ShapeTarget)
    from agent import theory

    pp = sc.perception
    r_min, v_max = theory.orbit_from_eps_omega(eps, omega, v_t=sc.v_t, u_max=1.0,
                                               rho_p=pp.rho_p, rho_a=pp.rho_a)
    assert (t.r_min, t.v_max) == (r_min, v_max)  # Remark 2
    r, v = _orbit_points(t, np.random.default_rng(3), 200)
    s = shape_law.shape_accel(r, v, None, p, t)
    f = central_force(r, t.k_center, t.u_center)
    np.testing.assert_allclose(s, f, rtol=0, atol=1e-7)
    # off the orbit it corrects: slower at the same place, and the other way round
    off = shape_law.shape_accel(r, 0.7 * v, None, p, t) - central_force(r, t.k_center, t.u_center)
    assert np.all(np.linalg.norm(off, axis=-1) > 1e-3)


def test_it_broadcasts_bit_for_bit():
    sc = _scenario(0.45, 0.8)
    p = law_params(sc)
    rng = np.random.default_rng(5)
    r, v = rng.normal(size=(7, 5, 2)), rng.normal(size=(7, 5, 2))
    r[0, 0] = 0.0  # O, and at rest: finite
    v[0, 0] = 0.0
    batch = shape_law.shape_accel(r, v, None, p, p.law_args)
    one = np.array([[shape_law.shape_accel(r[i, j], v[i, j], None, p, p.law_args)
                     for j in range(5)] for i in range(7)])
    assert batch.shape == (7, 5, 2) and np.all(np.isfinite(batch))
    assert np.array_equal(batch, one)
    assert np.all(np.linalg.norm(batch, axis=-1) <= sc.vehicle.u_max * (1 + 1e-12))  # (A3)


@pytest.mark.parametrize("avoid", [False, True])
def test_from_rest_each_guardian_reaches_the_commanded_shape(avoid):
    from agent import theory

    extra = {"swarm.formation": "random"}
    if avoid:
        extra.update({"gains.k_avoid": 0.01, "gains.rho_avoid": 0.2})
    sc = _scenario(0.45, 0.8, **extra)
    r_min, v_max = track(sc, trial_seeds(0, 3), 20.0, 8.0)
    e, o = theory.eps_omega_from_orbit(r_min, v_max, v_t=sc.v_t, u_max=1.0,
                                       rho_p=sc.perception.rho_p, rho_a=sc.perception.rho_a)
    # every guardian within (eps, omega) tolerances; avoidance keeps pushing (eq. 14) and
    # leaves orbits a little less round on average
    each, mean = ((0.08, 0.2), (0.04, 0.08)) if avoid else ((0.03, 0.02), (0.02, 0.01))
    assert np.all(np.abs(e - 0.45) < each[0]) and abs(e.mean() - 0.45) < mean[0], e
    assert np.all(np.abs(o - 0.8) < each[1]) and abs(o.mean() - 0.8) < mean[1], o


def test_each_guardian_keeps_its_sense_of_rotation():
    from simulator.batch import initial_trials, integrate
    from simulator.dynamics import initial_state

    sc = _scenario(0.45, 1.0)  # the fig5 preset's orbits (random spin), commanded to a circle
    p, t = law_params(sc), law_params(sc).law_args
    tr = initial_trials(sc, trial_seeds(0, 2))
    st = initial_state(tr.pos, tr.vel, sc.vehicle, sc.timing.dt)
    none = (np.zeros(0, dtype=np.int64),) * 2
    for _ in range(int(15.0 / sc.timing.dt)):
        st = integrate(sc, p, st, (None, None, None), none, None, None)

    def h(r, v):
        return r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]

    h0, h1 = h(tr.pos, tr.vel), h(st.pos, st.vel)
    assert set(np.sign(h0).ravel()) == {-1.0, 1.0}
    assert np.array_equal(np.sign(h1), np.sign(h0))
    np.testing.assert_allclose(np.abs(h1), t.r_min * t.v_max, rtol=0.02)  # h* of the circle
    np.testing.assert_allclose(np.linalg.norm(st.pos, axis=-1), t.r_min, rtol=0.03)


@pytest.mark.parametrize("params, what", [
    ({"eps": 0.0, "omega": 0.5}, "swarm.law_params.eps = 0.0 must be > 0"),
    ({"eps": -1.0, "omega": 0.5}, "swarm.law_params.eps = -1.0 must be > 0"),
    ({"eps": 0.5, "omega": -0.1}, "swarm.law_params.omega = -0.1 must be in [0, 1]"),
    ({"eps": 0.5, "omega": 1.2}, "swarm.law_params.omega = 1.2 must be in [0, 1]"),
    ({"eps": 0.5}, "missing swarm.law_params.omega"),
    ({"eps": 0.5, "omega": 0.5, "k_energy": -1.0}, "swarm.law_params.k_energy = -1.0"),
])
def test_shapes_that_are_no_orbit_are_refused(params, what):
    with pytest.raises(ConfigError) as exc:
        load_scenario("fig5", {"swarm.law": "shape", "swarm.law_params": params})
    assert what in str(exc.value)


def test_it_is_registered_by_its_entry_point():
    found = laws.registry()["shape"]
    assert found.obj is shape_law.SHAPE and found.value == "agent.shape_law:SHAPE"
    assert shape_law.SHAPE.params is shape_law.ShapeParams
    assert shape_law.SHAPE.bind is shape_law.bind_shape


# ---- the agent processes -----------------------------------------------------------------------

SEED = 4


@pytest.mark.slow
def test_a_lockstep_run_flies_it_records_and_verifies_bit_for_bit(tmp_path: Path):
    sc = _scenario(0.45, 0.8, **{"swarm.n": 5, "timing.duration_s": 6.0,
                                 "intruder.arrival_window_s": [3.0, 4.0],
                                 "gains.k_avoid": 0.01, "gains.rho_avoid": 0.2})
    path = tmp_path / "shape.toml"
    path.write_text(scenario_toml(sc))
    summary, _ = run_and_verify(path, SEED, tmp_path / "shape.mcap", unique_swarm("shape-law"))
    assert summary["ticks"] == 300
    # the processes and the Monte Carlo engine fly the same law
    mc = run_batch(load_scenario(path), np.array([SEED]))
    assert bool(mc.captured[0]) == bool(summary["captured"])

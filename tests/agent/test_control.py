"""agent/control.py: the law of eqs. (5), (9) and (13)-(16), by its properties."""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest
from hypothesis import assume, given, seed, settings
from hypothesis import strategies as st

from agent import control
from agent.config import load_scenario, with_overrides
from agent.control import (
    angular_force,
    avoid_force,
    central_force,
    damp_force,
    guardian_accel,
    law_params,
    perp,
    pursuit_beta,
    pursuit_force,
    saturate,
)

TOL = 1e-12
coord = st.floats(-50.0, 50.0, allow_nan=False)
vec = st.tuples(coord, coord).map(np.array)
small = st.floats(-3.0, 3.0, allow_nan=False)
svec = st.tuples(small, small).map(np.array)
u_max = st.floats(0.1, 20.0)
gain = st.floats(0.01, 100.0)
frac = st.floats(0.001, 0.999)
PROPS = settings(max_examples=150, deadline=None)


def _norm(x):
    return float(np.linalg.norm(x))


def _in_domain(r_dir, r_frac, v, c_frac, b, u, rho_a=1.0):
    """A point of eq. (3)'s domain: c < u_max / rho_a and ||r_T/P|| <= rho_a."""
    c = c_frac * u / rho_a
    n = _norm(r_dir)
    r = r_dir / n * r_frac * rho_a if n > 1e-9 else np.zeros(2)
    return r, v, c, b


# ---- eq. (5) -----------------------------------------------------------------------------------


@seed(5001)
@PROPS
@given(r=vec, v=vec, c=gain, b=gain, u=u_max)
def test_pursuit_force_never_exceeds_u_max(r, v, c, b, u):
    # anywhere, also outside eq. (3)'s domain
    assert _norm(pursuit_force(r, v, c, b, u)) <= u * (1 + TOL)


@seed(5002)
@PROPS
@given(r=svec, v=svec, c=gain, b=gain, u=u_max)
def test_beta_is_one_exactly_when_unsaturated(r, v, c, b, u):
    beta = float(pursuit_beta(r, v, c, b, u))
    f = pursuit_force(r, v, c, b, u)
    if _norm(c * r + b * v) < u:
        assert beta == 1.0
        assert np.array_equal(f, c * r + b * v)  # eq. (5) with beta = 1, bit for bit
    elif _norm(b * v) > 1e-9 * u:
        assert beta <= 1.0


@seed(5003)
@PROPS
@given(rd=vec, rf=st.floats(0.0, 1.0), v=vec, cf=frac, b=gain, u=u_max)
def test_beta_star_meets_eq4_with_equality_and_is_the_largest(rd, rf, v, cf, b, u):
    r, v, c, b = _in_domain(rd, rf, v, cf, b, u)
    assume(_norm(c * r + b * v) >= u * (1 + 1e-9))  # saturated
    beta = float(pursuit_beta(r, v, c, b, u))
    assert 0.0 <= beta < 1.0
    f = c * r + beta * b * v  # eq. (5)
    assert _norm(f) == pytest.approx(u, rel=1e-9)  # equality in eq. (4)
    assert np.allclose(pursuit_force(r, v, c, b, u), f, rtol=1e-12, atol=1e-12 * u)
    for beta_up in np.linspace(beta, 1.0, 12)[1:]:
        if beta_up - beta > 1e-6:  # any larger beta breaks eq. (4)
            assert _norm(c * r + beta_up * b * v) > u
    for beta_lo in np.linspace(0.0, beta, 12):  # every smaller one is admissible
        assert _norm(c * r + beta_lo * b * v) <= u * (1 + 1e-12)


@seed(5004)
@settings(max_examples=100, deadline=None)
@given(rd=vec, rf=st.floats(0.0, 1.0), vd=vec, cf=frac, b=gain, u=u_max)
def test_beta_star_is_the_root_found_by_bisection(rd, rf, vd, cf, b, u):
    r, v, c, b = _in_domain(rd, rf, vd, cf, b, u)
    assume(_norm(c * r + b * v) > u * (1 + 1e-6))
    lo, hi = 0.0, 1.0  # ||c r + beta b v|| - u: <= 0 at 0 (domain), > 0 at 1 (saturated)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _norm(c * r + mid * b * v) <= u else (lo, mid)
    assert float(pursuit_beta(r, v, c, b, u)) == pytest.approx(lo, abs=1e-9)


@seed(5005)
@PROPS
@given(rd=vec, rf=st.floats(0.0, 1.0), vd=vec, cf=frac, b=gain, u=u_max)
def test_pursuit_force_is_continuous_across_the_saturation_boundary(rd, rf, vd, cf, b, u):
    r, v, c, b = _in_domain(rd, rf, vd, cf, b, u)
    n = _norm(v)
    assume(n > 1e-6)
    vh = v / n
    p, q = c * r, b * vh
    # s* > 0 with ||p + s* q|| = u_max: the boundary along the ray v = s vh
    pq, qq, cc = p @ q, q @ q, p @ p - u * u
    s_star = (-pq + np.sqrt(pq * pq - qq * cc)) / qq
    assume(s_star > 1e-6)
    d = 1e-9
    f_in = pursuit_force(r, s_star * (1 - d) * vh, c, b, u)
    f_out = pursuit_force(r, s_star * (1 + d) * vh, c, b, u)
    assert _norm(f_in - f_out) <= 1e-6 * u
    assert float(pursuit_beta(r, s_star * (1 + d) * vh, c, b, u)) == pytest.approx(1.0, abs=1e-6)


@seed(5006)
@PROPS
@given(vd=vec, th=st.floats(0, 2 * np.pi), c=gain, b=gain, u=u_max)
def test_pursuit_force_is_continuous_where_the_target_crosses_u_max_over_c(vd, th, c, b, u):
    # outside eq. (3)'s domain (||c r|| = u_max); pursuit has ended there, but the batch engine
    # evaluates the law everywhere, so it must not jump. Where v_T/P is perpendicular to r_T/P
    # beta* behaves like sqrt(d) there, so the change is O(sqrt(d)) u_max, not O(d).
    rh = np.array([np.cos(th), np.sin(th)])
    d = 1e-12
    f_in = pursuit_force(rh * u / c * (1 - d), vd, c, b, u)
    f_out = pursuit_force(rh * u / c * (1 + d), vd, c, b, u)
    assert _norm(f_in - f_out) <= 1e-5 * u


def test_pursuit_without_relative_velocity_is_the_spring():
    r = np.array([0.3, -0.4])
    assert float(pursuit_beta(r, np.zeros(2), 0.9, 5.0, 1.0)) == 1.0
    assert np.array_equal(pursuit_force(r, np.zeros(2), 0.9, 5.0, 1.0), 0.9 * r)


def test_pursuit_broadcasts_over_batch_axes():
    rng = np.random.default_rng(42)
    r = rng.normal(size=(3, 4, 2))
    v = 3 * rng.normal(size=(1, 4, 2))
    f = pursuit_force(r, v, 0.7, 2.0, 1.5)
    assert f.shape == (3, 4, 2)
    for i in range(3):
        for j in range(4):
            assert np.allclose(f[i, j], pursuit_force(r[i, j], v[0, j], 0.7, 2.0, 1.5),
                               rtol=0, atol=1e-15)


def test_gain_bound_of_eq3():
    assert control.pursuit_gain_bound(6.0, 0.6) == pytest.approx(10.0)


# ---- eq. (9) -----------------------------------------------------------------------------------


@seed(9001)
@PROPS
@given(r=vec, k=gain, u=u_max)
def test_central_force_eq9(r, k, u):
    f = central_force(r, k, u)
    n = _norm(r)
    assert _norm(f) <= u * (1 + TOL)
    if k * n <= u:
        assert np.array_equal(f, -k * r)
    else:
        assert np.allclose(f, -u * r / n, rtol=1e-12, atol=0)
    if n > 0:  # always toward O
        assert f @ r <= 0 and abs(f[0] * r[1] - f[1] * r[0]) <= 1e-9 * _norm(f) * n


@seed(9002)
@PROPS
@given(th=st.floats(0, 2 * np.pi), k=gain, u=u_max)
def test_central_force_is_continuous_at_k_r_equal_u_max(th, k, u):
    rh = np.array([np.cos(th), np.sin(th)])
    d = 1e-10
    f_in = central_force(rh * u / k * (1 - d), k, u)
    f_out = central_force(rh * u / k * (1 + d), k, u)
    assert _norm(f_in - f_out) <= 1e-8 * u


def test_central_force_broadcasts_a_per_guardian_saturation():
    r = np.array([[3.0, 4.0], [0.03, 0.04], [0.0, 0.0]])
    f = central_force(r, 10.0, np.array([1.0, 2.0, 3.0]))
    assert np.allclose(f, [[-0.6, -0.8], [-0.3, -0.4], [0.0, 0.0]])


# ---- eq. (14) ----------------------------------------------------------------------------------


@seed(14001)
@PROPS
@given(r=svec, v=svec, r_j=svec, v_j=svec, k=gain, rho=st.floats(0.1, 10.0))
def test_avoid_force_single_neighbour(r, v, r_j, v_j, k, rho):
    f = avoid_force(r, v, r_j[None], v_j[None], np.array([True]), k, rho)
    r_ij, v_ij = r - r_j, v - v_j
    d = _norm(r_ij)
    approaching = (r_ij @ v_ij) < 0  # d/dt ||r_ij|| < 0
    if d < rho and approaching and d > 0:
        assert np.allclose(f, k * r_ij / d**2, rtol=1e-12, atol=0)  # eq. (14)
        assert f @ r_ij > 0  # points away from the approaching neighbour
    else:  # receding, level, out of range or coincident: nothing
        assert np.array_equal(f, np.zeros(2))
    # a masked slot exerts nothing, whatever it holds
    off = avoid_force(r, v, r_j[None], v_j[None], np.array([False]), k, rho)
    assert np.array_equal(off, np.zeros(2))


def test_avoid_force_sums_over_the_approaching_set_only():
    rng = np.random.default_rng(14)
    r, v = np.zeros(2), np.array([0.5, 0.0])
    r_nb = rng.uniform(-2, 2, size=(7, 2))
    v_nb = rng.normal(size=(7, 2))
    mask = np.array([True, True, True, True, True, False, True])
    total = avoid_force(r, v, r_nb, v_nb, mask, 3.0, 2.0)
    parts = [avoid_force(r, v, r_nb[j:j + 1], v_nb[j:j + 1], mask[j:j + 1], 3.0, 2.0)
             for j in range(7)]
    assert np.allclose(total, np.sum(parts, axis=0), rtol=1e-12, atol=1e-15)
    # receding neighbours: reversing every relative velocity flips the set
    v_away = 2 * v - v_nb  # v_ij -> -v_ij
    none_left = avoid_force(r, v, r_nb, v_away, mask, 3.0, 2.0)
    both = avoid_force(r, v, r_nb, v_nb, mask, 3.0, 2.0) + none_left
    every = sum(3.0 * (r - r_nb[j]) / _norm(r - r_nb[j]) ** 2 for j in range(7)
                if mask[j] and _norm(r - r_nb[j]) < 2.0 and (r - r_nb[j]) @ (v - v_nb[j]) != 0)
    assert np.allclose(both, every)


def test_avoid_force_broadcasts():
    rng = np.random.default_rng(3)
    r, v = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    r_nb, v_nb = rng.normal(size=(5, 4, 2)), rng.normal(size=(5, 4, 2))
    mask = rng.random((5, 4)) < 0.7
    f = avoid_force(r, v, r_nb, v_nb, mask, 1.0, 1.5)
    for i in range(5):
        assert np.allclose(f[i], avoid_force(r[i], v[i], r_nb[i], v_nb[i], mask[i], 1.0, 1.5))


# ---- eqs. (15) and (16) ------------------------------------------------------------------------


@seed(15001)
@PROPS
@given(r=vec, v=vec, k=gain, r_max=st.floats(0.1, 30.0))
def test_damp_force_eq15(r, v, k, r_max):
    f = damp_force(r, v, k, r_max)
    if _norm(r) > r_max:
        assert np.array_equal(f, -k * v)
    else:
        assert np.array_equal(f, np.zeros(2))


@seed(16001)
@PROPS
@given(r=vec, v=vec, h=st.floats(-20.0, 20.0))
def test_angular_force_targets_the_angular_momentum_h_des(r, v, h):
    n = _norm(r)
    assume(n > 1e-3)
    rp = perp(r)
    assert abs(rp @ r) <= 1e-12 * n * n  # r^perp . r = 0
    assert _norm(rp) == pytest.approx(n, rel=1e-15)
    assert r[0] * rp[1] - r[1] * rp[0] == pytest.approx(n * n, rel=1e-12)  # counter-clockwise
    f = angular_force(r, v, h)
    w = f + v  # eq. (16) drives v toward w = h_des r^perp / ||r||^2
    assert r[0] * w[1] - r[1] * w[0] == pytest.approx(h, rel=1e-9, abs=1e-9)  # r x w = h_des
    assert abs(w @ r) <= 1e-9 * (abs(h) + 1)  # w is tangential
    assert _norm(w) == pytest.approx(abs(h) / n, rel=1e-9, abs=1e-12)


def test_angular_force_is_zero_on_the_desired_circle_and_finite_at_o():
    r = np.array([0.0, 2.0])
    v = 1.5 * perp(r) / 4.0
    assert np.allclose(angular_force(r, v, 1.5), 0.0, atol=1e-15)
    assert np.all(np.isfinite(angular_force(np.zeros(2), np.ones(2), 1.0)))


# ---- eq. (13) ----------------------------------------------------------------------------------


@pytest.fixture
def testbed():
    return load_scenario("testbed")


def test_lambda_switches_between_swarming_and_pursuit(testbed):
    p = law_params(testbed)
    rng = np.random.default_rng(13)
    r, v = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    r_t, v_t = r + 0.3 * rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    r_nb, v_nb = rng.normal(size=(6, 3, 2)), rng.normal(size=(6, 3, 2))
    mask = np.ones((6, 3), bool)
    lam = np.array([0, 1, 0, 1, 1, 0], float)
    a = guardian_accel(r, v, lam, r_t, v_t, r_nb, v_nb, mask, p)
    swarm = (central_force(r, p.k_center, p.u_center) + damp_force(r, v, p.k_damp, p.r_max)
             + angular_force(r, v, p.h_des))
    pursuit = pursuit_force(r_t - r, v_t - v, p.c, p.b, p.u_max)
    avoid = avoid_force(r, v, r_nb, v_nb, mask, p.k_avoid, p.rho_avoid)
    expect = np.where(lam[:, None] == 1, pursuit, swarm) + avoid  # eq. (13)
    assert np.allclose(a, expect, rtol=1e-14, atol=1e-14)
    # without neighbours F_avoid is absent
    a0 = guardian_accel(r, v, lam, r_t, v_t, None, None, None, p)
    assert np.allclose(a0, np.where(lam[:, None] == 1, pursuit, swarm), rtol=1e-14, atol=1e-14)


def test_testbed_center_saturation_follows_h_des(testbed):
    # Section IV-B: u_max = 1 + 0.6 |h_des| for F_center
    assert law_params(testbed).u_center == pytest.approx(1 + 0.6 * 0.8)
    assert law_params(testbed, h_des=-2.0).u_center == pytest.approx(1 + 0.6 * 2.0)
    assert law_params(testbed, h_des=None).h_des is None


def test_static_formation_holds_still_until_pursuit():
    s = load_scenario("static")
    p = law_params(s)
    assert not p.swarm_terms
    r, v = np.array([3.0, 0.0]), np.zeros(2)
    a = guardian_accel(r, v, 0.0, np.zeros(2), np.zeros(2), None, None, None, p)
    assert np.array_equal(a, np.zeros(2))
    a1 = guardian_accel(r, v, 1.0, r + [0.5, 0], [-2.0, 0], None, None, None, p)
    assert np.allclose(a1, pursuit_force(np.array([0.5, 0]), np.array([-2.0, 0]), p.c, p.b,
                                         p.u_max))
    fig5 = law_params(with_overrides(s, {"swarm.formation": "random"}))
    assert fig5.swarm_terms


@seed(1301)
@PROPS
@given(a=vec, u=u_max)
def test_saturate_is_a3(a, u):
    s = saturate(a, u)
    assert _norm(s) <= u * (1 + TOL)
    if _norm(a) <= u:
        assert np.array_equal(s, a)
    else:
        assert np.allclose(s / _norm(s), a / _norm(a))


# ---- docstrings cite the equations -------------------------------------------------------------

CONTROL_EQUATIONS = {
    "pursuit_beta": "eq. (5)",
    "pursuit_force": "eq. (5)",
    "central_force": "eq. (9)",
    "align_force": "docs/theory.md",  # beyond the paper
    "avoid_force": "eq. (14)",
    "damp_force": "eq. (15)",
    "angular_force": "eq. (16)",
    "guardian_accel": "eq. (13)",
    "pursuit_gain_bound": "eq. (3)",
    "saturate": "(A3)",
}


@pytest.mark.parametrize("name,citation", sorted(CONTROL_EQUATIONS.items()))
def test_control_docstrings_cite_their_equation(name, citation):
    fn = getattr(control, name)
    assert citation in (fn.__doc__ or ""), f"{name}'s docstring does not cite {citation}"
    if citation.startswith("eq.") and name not in ("pursuit_beta", "pursuit_gain_bound"):
        # the line that computes the equation carries it as a comment
        assert re.search(rf"#.*{re.escape(citation)}", inspect.getsource(fn)), name


def test_every_public_law_function_is_mapped():
    public = {n for n, f in vars(control).items() if inspect.isfunction(f)
              and f.__module__ == control.__name__ and not n.startswith("_")}
    helpers = {"law_params", "perp"}  # parameters and the r^perp helper of eq. (16)
    assert public - helpers == set(CONTROL_EQUATIONS)

"""agent/theory.py against the paper: eqs. (1), (2), (6)-(8), (10)-(12), Remarks 1 and 2."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from agent import theory
from agent.config import load_scenario, preset_names, with_overrides
from agent.control import central_force

ALPHA = st.floats(0.01, 0.99)
GAMMA = st.floats(0.05, 50.0)
POS = st.floats(0.05, 20.0)


def bisect(f, lo: float, hi: float, iters: int = 200) -> float:
    """A root of f in [lo, hi] by bisection (f(lo), f(hi) of opposite signs)."""
    f_lo = f(lo)
    assert f_lo * f(hi) < 0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if (f(mid) < 0) == (f_lo < 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ---- eq. (2) and eq. (6) -----------------------------------------------------------------------


@pytest.mark.parametrize("name", preset_names())
def test_alpha_gamma_match_the_scenario(name):
    s = load_scenario(name)
    p = s.perception
    a, g = theory.alpha_gamma(s.vehicle.u_max, p.rho_a, p.rho_p, s.v_t)
    assert a == pytest.approx(s.alpha, rel=1e-14)
    assert g == pytest.approx(s.gamma, rel=1e-14)
    assert theory.v_t_of(g, s.vehicle.u_max, p.rho_a, p.rho_p) == pytest.approx(s.v_t, rel=1e-12)


def test_testbed_numbers_of_section_iv():
    # Section IV-C: u_max = 6, rho_a = 0.6, rho_p = 0.4, v_T = 2.9 -> Gamma = 1.43, alpha = 0.67
    a, g = theory.alpha_gamma(6.0, 0.6, 0.4, 2.9)
    assert a == pytest.approx(0.667, abs=1e-3)
    assert g == pytest.approx(1.43, abs=5e-3)
    # "we required Gamma > 1.78 (or equivalently v_T < 2.6 m/s)"
    assert theory.gamma_of(6.0, 0.6, 0.4, 2.6) == pytest.approx(1.78, abs=5e-3)


@seed(20240601)
@settings(max_examples=200, deadline=None)
@given(u=POS, rho_a=POS, frac=st.floats(0.01, 0.99), v_t=POS)
def test_v0_is_independent_of_v_t(u, rho_a, frac, v_t):
    rho_p = frac * rho_a
    a, g = theory.alpha_gamma(u, rho_a, rho_p, v_t)
    v0 = theory.v0_of(v_t, a, g)  # eq. (6)
    assert v0 == pytest.approx(theory.v0_physical(u, rho_a, rho_p), rel=1e-12)
    assert v0 / v_t == pytest.approx(theory.v0_over_vt(a, g), rel=1e-12)
    # the proof's last step: (u_max / rho_a)(rho_a^2 - rho_p^2) = v_T^2 Gamma (1 - alpha) / 2
    assert u / rho_a * (rho_a**2 - rho_p**2) == pytest.approx(v_t**2 * g * (1 - a) / 2, rel=1e-12)
    # Cor. 1's proof: v0 > v_T exactly when Gamma > 2 / (1 - alpha)
    if abs(g - theory.gamma_cor1(a)) > 1e-9 * g:
        assert (v0 > v_t) == (g > theory.gamma_cor1(a))


@seed(7)
@settings(max_examples=100, deadline=None)
@given(u=POS, rho_a=POS, frac=st.floats(0.01, 0.99), k=st.floats(0.01, 1.0))
def test_capture_speed_bound_reaches_v0_only_at_the_limit_of_eq3(u, rho_a, frac, k):
    rho_p = frac * rho_a
    c = k * u / rho_a
    bound = theory.capture_speed_bound(c, rho_a, rho_p)
    v0 = theory.v0_physical(u, rho_a, rho_p)
    assert bound == pytest.approx(v0 * math.sqrt(k), rel=1e-12)
    assert bound <= v0 * (1 + 1e-12)
    # the energy of the proof of Prop. 2 at t0 equals rho_a^2 / 2 exactly at the bound
    assert 0.5 * rho_p**2 + bound**2 / (2 * c) == pytest.approx(0.5 * rho_a**2, rel=1e-12)


# ---- thresholds and regions (Fig. 3) -----------------------------------------------------------


def test_prop1_with_a_delay_reproduces_the_testbeds_requirement():
    # Section IV-C: with about 170 ms of latency "we required Gamma > 1.78 (v_T < 2.6 m/s)"
    g = theory.gamma_prop1_delay(6.0, 0.6, 0.4, 0.17)
    assert g == pytest.approx(1.787, abs=1e-3)
    assert theory.v_t_of(g, 6.0, 0.6, 0.4) == pytest.approx(2.59, abs=5e-3)
    assert theory.gamma_prop1_delay(6.0, 0.6, 0.4, 0.0) == pytest.approx(1.0, rel=1e-15)
    v_t = theory.v_t_of(g, 6.0, 0.6, 0.4)  # the boundary: escape distance equals rho_a + rho_p
    assert v_t * 0.17 + v_t**2 / 12.0 == pytest.approx(1.0, rel=1e-12)


def test_known_thresholds_at_alpha_one_half():
    t = theory.thresholds(0.5)
    assert t["prop1"] == 1.0
    assert t["cor1"] == pytest.approx(4.0, rel=1e-15)
    assert t["cor2"] == pytest.approx(1.2126, abs=1e-3)
    assert t["cor2"] == pytest.approx(1.2122462, abs=1e-7)
    assert theory.region(0.5, 0.9) == "R1"
    assert theory.region(0.5, 1.1) is None
    assert theory.region(0.5, 1.3) == "R2"
    assert theory.region(0.5, 4.0) == "R2"  # Cor. 1 is strict
    assert theory.region(0.5, 4.01) == "R3"


def _cor2_root(alpha: float, gain_ratio: float = 1.0) -> float:
    """Gamma where rho_p = (v_T - v0)^2 / u_max (Cor. 2's proof), by bisection on Gamma."""
    u, rho_a = 1.0, 1.0
    rho_p = alpha * rho_a
    v0 = math.sqrt(gain_ratio) * theory.v0_physical(u, rho_a, rho_p)

    def f(g):
        v_t = theory.v_t_of(g, u, rho_a, rho_p)
        return rho_p - (v_t - v0) ** 2 / u  # > 0: the circle of Cor. 2 fits inside rho_p

    # below: v_T large, circle too big; at the Cor. 1 boundary v_T = v0 sqrt(k) and f = rho_p > 0
    return bisect(f, 1e-3, theory.gamma_cor1(alpha, gain_ratio) * (1 - 1e-12))


@pytest.mark.parametrize("alpha", [0.01, 0.1, 0.3, 0.3086, 0.5, 0.67, 0.9, 0.99])
def test_cor2_closed_form_is_the_root_of_the_proofs_condition(alpha):
    assert theory.gamma_cor2(alpha) == pytest.approx(_cor2_root(alpha), rel=1e-10)
    # and the root of eq. (8)'s left-hand side minus one
    g = bisect(lambda x: theory.cor2_lhs(alpha, x) - 1.0, 1e-3, 1e3)
    assert theory.gamma_cor2(alpha) == pytest.approx(g, rel=1e-10)


@pytest.mark.parametrize("k", [0.1, 0.5, 0.9])
def test_cor2_with_a_gain_ratio_is_the_root_with_the_reduced_radius(k):
    for alpha in (0.2, 0.5, 0.8):
        assert theory.gamma_cor2(alpha, k) == pytest.approx(_cor2_root(alpha, k), rel=1e-10)


def test_cor2_curve_lies_strictly_between_prop1_and_cor1():
    a = np.linspace(1e-6, 1 - 1e-6, 200001)
    g1, g2, g3 = theory.gamma_prop1(a), theory.gamma_cor2(a), theory.gamma_cor1(a)
    assert np.all(g1 == 1.0)
    assert np.all(g2 > g1) and np.all(g2 < g3)
    i = int(np.argmin(g2))
    assert g2[i] == pytest.approx(1.152863, abs=1e-6)
    assert a[i] == pytest.approx(0.3086, abs=1e-3)
    assert g2[0] == pytest.approx(2.0, abs=1e-2) and g3[0] == pytest.approx(2.0, abs=1e-5)
    assert theory.gamma_cor2(1 - 1e-14) == pytest.approx(4.0, abs=1e-5)


def test_region_agrees_with_cor1_and_cor2_on_a_grid():
    a = np.linspace(0.005, 0.995, 199)[:, None]
    g = np.geomspace(0.05, 500.0, 401)[None, :]
    code = theory.region_code(a, g)
    assert code.shape == (199, 401)
    v0_over_vt = theory.v0_over_vt(a, g)
    cor2_holds = theory.cor2_lhs(a, g) > 1.0
    expect = np.where(g < 1, 1, np.where(v0_over_vt > 1, 3, np.where(cor2_holds, 2, 0)))
    # Cor. 1's proof is v0 > v_T; compare away from the boundary's rounding
    near = np.isclose(g, theory.gamma_cor1(a), rtol=1e-12)
    assert np.array_equal(code[~near], expect[~near])
    for (i, j), c in np.ndenumerate(code[::20, ::40]):
        name = theory.region(float(a[i * 20, 0]), float(g[0, j * 40]))
        assert name == theory.REGION_NAMES.get(int(c))
    assert set(np.unique(code)) == {0, 1, 2, 3}


@pytest.mark.parametrize("alpha,gamma", [(0.0, 1.0), (1.0, 1.0), (-0.2, 2.0), (0.5, 0.0),
                                         (0.5, -1.0), (0.5, math.nan), (math.nan, 1.0),
                                         (0.5, math.inf)])
def test_region_refuses_invalid_points(alpha, gamma):
    assert int(theory.region_code(alpha, gamma)) == -1
    with pytest.raises(ValueError, match="alpha"):
        theory.region(alpha, gamma)


def test_thresholds_broadcast():
    a = np.array([[0.2], [0.5]])
    t = theory.thresholds(a)
    assert all(np.shape(v) == (2, 1) for v in t.values())
    assert np.isnan(theory.gamma_cor2(np.array([0.0, 1.0, 2.0]))).all()
    assert theory.region_code(np.full((3, 1), 0.5), np.array([0.5, 2.0, 10.0])).shape == (3, 3)


# ---- orbit parameters: eqs. (10)-(12), Remarks 1 and 2 ----------------------------------------

KW = {"v_t": 1.5, "u_max": 1.0, "rho_p": 0.5, "rho_a": 1.0}
FORMS = [("saturated", None), ("unsaturated", 0.4), ("general", 2.5)]


def test_potential_forms_of_remark_1():
    rho = np.linspace(0.0, 3.0, 3001)
    u, k = 1.0, 2.5
    sat = theory.potential_energy(rho, u_max=u)
    quad = theory.potential_energy(rho, u_max=u, potential="unsaturated", k_center=k)
    gen = theory.potential_energy(rho, u_max=u, potential="general", k_center=k)
    assert np.allclose(sat, u * rho) and np.allclose(quad, k * rho**2 / 2)
    inner = rho < u / k
    assert np.array_equal(gen[inner], quad[inner])
    assert np.allclose(gen[~inner], sat[~inner] - u**2 / (2 * k))
    # U is the potential of eq. (9)'s force: dU/drho = |F_center(rho)| (continuous at u / K)
    mid = 0.5 * (rho[1:] + rho[:-1])
    force = np.linalg.norm(central_force(np.stack([mid, 0 * mid], -1), k, u), axis=-1)
    assert np.allclose(np.diff(gen) / np.diff(rho), force, atol=1e-9)
    with pytest.raises(ValueError, match="k_center"):
        theory.potential_energy(1.0, u_max=1.0, potential="general")
    with pytest.raises(ValueError, match="potential"):
        theory.potential_energy(1.0, u_max=1.0, potential="harmonic", k_center=1.0)


def test_energy_and_baseline_of_eqs_10_11():
    assert theory.energy(2.0, 0.5, u_max=3.0) == pytest.approx(0.5 * 4 + 3.0 * 0.5)
    v0 = theory.v0_physical(1.0, 1.0, 0.5)
    e0 = theory.baseline_energy(**KW)
    assert e0 == pytest.approx(0.5 * (1.5 - v0) ** 2 + 1.0 * 0.5)
    eps, _ = theory.eps_omega_from_orbit(0.5, 1.5 - v0, **KW)
    assert eps == pytest.approx(1.0)  # the baseline orbit has eps = 1


@pytest.mark.parametrize("potential,k", FORMS)
def test_extreme_orbits(potential, k):
    kw = {**KW, "potential": potential, "k_center": k}
    r, v = theory.orbit_from_eps_omega(1.7, 0.0, **kw)
    assert r == 0.0 and v > 0  # omega = 0: radial motion through O
    r, v = theory.orbit_from_eps_omega(1.7, 1.0, **kw)
    # omega = 1: circular, the centripetal acceleration v^2 / r is what eq. (9) provides there
    f = np.linalg.norm(central_force(np.array([r, 0.0]), k if k else 1e9, 1.0))
    assert v**2 / r == pytest.approx(f, rel=1e-9)
    assert theory.orbit_from_eps_omega(0.0, 0.4, **kw) == (0.0, 0.0)  # Remark 2: eps = 0


@pytest.mark.parametrize("potential,k", FORMS)
@seed(11)
@settings(max_examples=150, deadline=None)
@given(eps=st.floats(1e-3, 30.0), omega=st.floats(0.0, 1.0))
def test_remark2_inverse_round_trips(potential, k, eps, omega):
    kw = {**KW, "potential": potential, "k_center": k}
    r_min, v_max = theory.orbit_from_eps_omega(eps, omega, **kw)
    assert isinstance(r_min, float) and isinstance(v_max, float)
    assert r_min >= 0 and v_max > 0
    e2, o2 = theory.eps_omega_from_orbit(r_min, v_max, **kw)
    assert e2 == pytest.approx(eps, rel=1e-9)
    assert o2 == pytest.approx(omega, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("potential,k", FORMS)
@seed(12)
@settings(max_examples=150, deadline=None)
@given(r_min=st.floats(0.0, 5.0), v_max=st.floats(0.05, 5.0))
def test_remark2_forward_then_inverse(potential, k, r_min, v_max):
    kw = {**KW, "potential": potential, "k_center": k}
    v_star = theory.circular_speed(r_min, **{k2: kw[k2] for k2 in ("u_max", "potential",
                                                                    "k_center")})
    if v_star > v_max:  # not an orbit of the central force (omega would exceed 1)
        return
    eps, omega = theory.eps_omega_from_orbit(r_min, v_max, **kw)
    assert 0.0 <= omega <= 1.0 and eps > 0
    r2, v2 = theory.orbit_from_eps_omega(eps, omega, **kw)
    assert r2 == pytest.approx(r_min, rel=1e-9, abs=1e-12)
    assert v2 == pytest.approx(v_max, rel=1e-9)


def test_inverse_map_broadcasts_and_refuses_bad_input():
    eps = np.array([[0.5], [1.0], [3.0]])
    om = np.array([0.0, 0.5, 1.0])
    r, v = theory.orbit_from_eps_omega(eps, om, **KW)
    assert r.shape == v.shape == (3, 3)
    for i in range(3):
        for j in range(3):
            rs, vs = theory.orbit_from_eps_omega(float(eps[i, 0]), float(om[j]), **KW)
            assert (r[i, j], v[i, j]) == pytest.approx((rs, vs), rel=1e-14)
    for bad in [(-0.1, 0.5), (1.0, 1.1), (1.0, -0.01), (math.nan, 0.5)]:
        with pytest.raises(ValueError, match="eps"):
            theory.orbit_from_eps_omega(*bad, **KW)


def test_inverse_map_signature_is_what_simulator_initial_calls():
    sig = inspect.signature(theory.orbit_from_eps_omega)
    params = list(sig.parameters.values())
    assert [p.name for p in params[:2]] == ["eps", "omega"]
    kwonly = {p.name: p.default for p in params if p.kind is p.KEYWORD_ONLY}
    assert kwonly == {"v_t": inspect.Parameter.empty, "u_max": inspect.Parameter.empty,
                      "rho_p": inspect.Parameter.empty, "rho_a": inspect.Parameter.empty,
                      "potential": "saturated", "k_center": None}
    from simulator.initial import orbit_parameters

    s = with_overrides(load_scenario("fig5"), {"swarm.r_min": None, "swarm.v_max": None,
                                               "swarm.eps": 1.2, "swarm.omega": 0.6})
    r_min, v_max = orbit_parameters(s)
    eps, omega = theory.eps_omega_from_orbit(r_min, v_max, v_t=s.v_t, u_max=1.0,
                                             rho_p=0.5, rho_a=1.0)
    assert (eps, omega) == pytest.approx((1.2, 0.6), rel=1e-12)


# ---- docstrings cite the equations -------------------------------------------------------------

THEORY_EQUATIONS = {
    "alpha_of": "eq. (2)",
    "gamma_of": "eq. (2)",
    "alpha_gamma": "eq. (2)",
    "v_t_of": "eq. (2)",
    "v0_over_vt": "eq. (6)",
    "v0_of": "eq. (6)",
    "v0_physical": "eq. (6)",
    "capture_speed_bound": "Prop. 2",
    "gamma_prop1": "eq. (1)",
    "gamma_prop1_delay": "eq. (1)",
    "gamma_prop1_latency": "eq. (1)",
    "gamma_cor1": "eq. (7)",
    "gamma_cor2": "eq. (8)",
    "cor2_lhs": "eq. (8)",
    "thresholds": "eq. (1)",
    "region_code": "eq. (7)",
    "region": "eqs. (1), (7) and (8)",
    "potential_energy": "Remark 1",
    "energy": "eq. (10)",
    "baseline_energy": "eq. (11)",
    "circular_speed": "eq. (12)",
    "eps_omega_from_orbit": "eq. (11)",
    "orbit_from_eps_omega": "Remark 2",
}
#: functions whose computing line must carry the equation as a comment
COMMENTED = {"alpha_of": "eq. (2)", "gamma_of": "eq. (2)", "v_t_of": "eq. (2)",
             "v0_over_vt": "eq. (6)", "v0_of": "eq. (6)", "v0_physical": "eq. (6)",
             "gamma_prop1_delay": "eq. (1)", "gamma_cor1": "eq. (7)",
             "gamma_cor2": "eq. (8)", "cor2_lhs": "eq. (8)",
             "region_code": "eq. (8)", "energy": "eq. (10)", "baseline_energy": "eq. (11)",
             "circular_speed": "eq. (12)", "eps_omega_from_orbit": "eq. (12)",
             "orbit_from_eps_omega": "eq. (11)", "potential_energy": "Remark 1"}


@pytest.mark.parametrize("name,citation", sorted(THEORY_EQUATIONS.items()))
def test_theory_docstrings_cite_their_equation(name, citation):
    fn = getattr(theory, name)
    assert citation in (fn.__doc__ or ""), f"{name}'s docstring does not cite {citation}"
    if name in COMMENTED:
        src = inspect.getsource(fn)
        assert any("#" in line and COMMENTED[name] in line.split("#", 1)[1]
                   for line in src.splitlines()), f"{name}: no '# {COMMENTED[name]}' comment"


def test_every_public_theory_function_is_mapped():
    public = {n for n, f in vars(theory).items() if inspect.isfunction(f)
              and f.__module__ == theory.__name__ and not n.startswith("_")}
    assert public == set(THEORY_EQUATIONS) and set(theory.__all__) >= public

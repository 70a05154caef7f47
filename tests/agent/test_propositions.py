"""Prop. 1, Prop. 2 and Cor. 1 by simulation with the project's own law and vehicle model.

The pursuit phase is `simulator.propositions`: it starts at t0 with the target at distance
rho_p (the moment (A2) reveals it) and lasts while it stays within rho_a. The pursuer runs
eq. (5) through `agent.control.pursuit_force` and moves by `simulator.dynamics.step` (A3, exact
zero-order hold); the target flies straight at constant speed. Units are nondimensional:
u_max = 1, rho_a = 1, rho_p = alpha.

What these tests establish (numbers in docs/theory.md):

- Prop. 1 holds: for Gamma < 1 a guardian at rest never keeps a target whose line passes through
  it, whatever the gains; with c -> u_max / rho_a and large b the empirical threshold is 1.
- Prop. 2 as stated (capture for ||v_T/P(t0)|| <= v0, whatever c and b under eq. 3) is false for
  smaller c and weak damping. Its proof gives, and the simulations confirm, the bound
  sqrt(c (rho_a^2 - rho_p^2)) = v0 sqrt(c rho_a / u_max) for every b > 0, tight as b -> 0.
"""

from __future__ import annotations

import numpy as np
import pytest

from agent import theory
from simulator.propositions import (
    RHO_A,
    prop1_threshold,
    pursue,
    random_encounters,
    through_the_guardian,
)
from simulator.propositions import U_MAX as U

# ---- Prop. 1 -----------------------------------------------------------------------------------


def test_prop1_a_guardian_at_rest_never_captures_below_gamma_one():
    rng = np.random.default_rng(101)
    alpha = np.array([0.3, 0.5, 0.67])[:, None, None, None]
    cf = np.array([0.1, 0.5, 0.99])[None, :, None, None]
    b = np.array([0.3, 3.0, 30.0, 100.0])[None, None, :, None]
    gamma = np.array([0.25, 0.5, 0.8, 0.95, 0.999])[None, None, None, :]
    alpha, cf, b, gamma = np.broadcast_arrays(alpha, cf, b, gamma)
    r0, v0 = through_the_guardian(alpha, gamma, rng)
    sup, escaped, _ = pursue(r0, v0, cf * U / RHO_A, b, dt=1e-3, t_max=8.0, settle=True)
    assert escaped.all(), f"captured at Gamma < 1: {np.argwhere(~escaped)}"


def _threshold(alpha, cf, b, lo=0.9, hi=3.0, rounds=3, dt=1e-3, delay=0.0):
    """Empirical capture threshold in Gamma: (largest Gamma that escaped, smallest captured).

    `prop1_threshold` raises if an encounter is undecided, capture is not monotone in Gamma,
    or nothing is captured up to `hi`.
    """
    return prop1_threshold(alpha, cf, b, np.random.default_rng(102), lo=lo, hi=hi,
                           rounds=rounds, dt=dt, delay=delay)


@pytest.mark.parametrize("b", [3.0, 30.0])
def test_prop1_threshold_approaches_one_with_strong_gains(b):
    lo, hi = _threshold(0.5, 0.99, b)
    assert lo >= 0.999  # nothing captured below Gamma = 1 (to the sampling of the trajectory)
    assert hi <= 1.005  # measured: captured from Gamma = 1.00001 on


def test_prop1_threshold_is_higher_with_weak_damping():
    lo, hi = _threshold(0.5, 0.99, 0.3)
    assert 1.7 <= lo <= hi <= 1.9  # measured 1.819


def test_prop1_with_the_testbeds_delay_needs_gamma_1_78():
    # Section IV-C: 170 ms of latency; nondimensional delay 0.17 s * sqrt(u_max / rho_a)
    alpha, tau = 0.4 / 0.6, 0.17 * np.sqrt(6.0 / 0.6)
    g_d = theory.gamma_prop1_delay(U, RHO_A, alpha * RHO_A, tau)
    assert g_d == pytest.approx(1.787, abs=1e-3)
    lo, hi = _threshold(alpha, 0.99, 3.0, lo=1.0, hi=3.0, dt=tau / 100, delay=tau)
    assert g_d * (1 - 1e-3) <= lo <= hi <= g_d * 1.01


# ---- Prop. 2 -----------------------------------------------------------------------------------

ALPHA = 0.5
GAIN_FRACS = np.array([0.1, 0.3, 0.7, 0.99])  # c / (u_max / rho_a), eq. (3)
DAMPINGS = np.array([0.05, 0.5, 5.0, 30.0])


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8])
def test_prop2_the_bound_of_its_proof_holds_for_every_gain(alpha):
    rng = np.random.default_rng(201)
    cf, b = (x.ravel() for x in np.meshgrid(GAIN_FRACS, DAMPINGS, indexing="ij"))
    m = 32
    cf, b = np.repeat(cf, m), np.repeat(b, m)
    c = cf * U / RHO_A
    bound = theory.capture_speed_bound(c, RHO_A, alpha * RHO_A)
    s = np.sqrt(rng.random(c.shape))
    s[::8] = 1.0  # the radial encounters exactly at the bound
    rhat, v = random_encounters(c.size, s * bound, rng)
    v_p0 = rng.normal(size=v.shape)  # the pursuer's own velocity does not matter
    sup, escaped, _ = pursue(alpha * RHO_A * rhat, v, c, b, dt=5e-3, t_max=2 * np.pi / 0.1**0.5,
                             v_p0=v_p0)
    assert not escaped.any(), (
        f"escapes within sqrt(c (rho_a^2 - rho_p^2)): c/c_max={cf[escaped]}, b={b[escaped]}")
    assert sup.max() > 0.9  # the weakly damped radial encounters come close to rho_a


def test_prop2_as_stated_fails_for_a_smaller_gain():
    rng = np.random.default_rng(202)
    v0 = theory.v0_physical(U, RHO_A, ALPHA * RHO_A)
    c, b = 0.1 * U / RHO_A, 0.05  # eq. (3) holds: 0 < c < u_max / rho_a
    # a radial encounter at 0.9 v0: inside Prop. 2's circle, yet the target escapes
    sup, escaped, _ = pursue([[ALPHA, 0.0]], [[-0.9 * v0, 0.0]], c, b, dt=5e-3, t_max=10.0)
    assert escaped[0] and sup[0] > 1.3
    # and so do most random encounters within v0
    rhat, v = random_encounters(64, v0 * np.sqrt(rng.random(64)), rng)
    sup, escaped, _ = pursue(ALPHA * RHO_A * rhat, v, c, b, dt=5e-3, t_max=20.0)
    assert escaped.mean() > 0.5


@pytest.mark.parametrize("cf", [0.3, 0.7, 0.99])
def test_prop2_bound_is_tight_when_damping_is_weak(cf):
    c, b = cf * U / RHO_A, 0.005
    bound = theory.capture_speed_bound(c, RHO_A, ALPHA * RHO_A)
    speeds = np.array([1.0, 1.05]) * bound
    r0 = np.tile([ALPHA * RHO_A, 0.0], (2, 1))
    v = np.stack([-speeds, 0 * speeds], -1)  # radial, through the pursuer
    sup, escaped, _ = pursue(r0, v, c, b, dt=2e-3, t_max=np.pi / c**0.5 + 1.0)
    assert escaped.tolist() == [False, True]
    assert sup[0] > 0.98  # the excursion at the bound nearly reaches rho_a


def test_prop2_v0_is_tight_in_the_limit_of_eq3():
    # c -> u_max / rho_a: the bound tends to v0; slightly above v0 a radial encounter escapes
    v0 = theory.v0_physical(U, RHO_A, ALPHA * RHO_A)
    speeds = np.array([0.99, 1.03]) * v0
    r0 = np.tile([ALPHA * RHO_A, 0.0], (2, 1))
    sup, escaped, _ = pursue(r0, np.stack([-speeds, 0 * speeds], -1), 0.99, 0.005, dt=2e-3,
                             t_max=4.5)
    assert escaped.tolist() == [False, True]


def test_strong_damping_captures_well_beyond_v0():
    # with c near u_max / rho_a and b large, eq. (5) brakes at u_max: the target is kept up to
    # about |v_T/P(t0)| = sqrt(2 u_max sqrt(rho_a^2 - rho_p^2)) in the worst (tangential)
    # direction (pure braking; the spring adds a little: measured 1.564 v0 for b = 30)
    rng = np.random.default_rng(203)
    v0 = theory.v0_physical(U, RHO_A, ALPHA * RHO_A)
    v_worst = np.sqrt(2 * U * np.sqrt(RHO_A**2 - (ALPHA * RHO_A) ** 2))
    assert v_worst / v0 == pytest.approx(1.5197, abs=1e-4)
    rhat, v = random_encounters(48, np.full(48, 0.97 * v_worst), rng)
    sup, escaped, _ = pursue(ALPHA * rhat, v, 0.99, 30.0, dt=2e-3, t_max=5.0)
    assert not escaped.any()
    tangential = np.array([[0.0, -1.08 * v_worst]])
    assert pursue([[ALPHA, 0.0]], tangential, 0.99, 30.0, dt=2e-3, t_max=5.0)[1][0]


# ---- Cor. 1 ------------------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [0.3, 0.67])
def test_cor1_holds_for_the_gain_adjusted_boundary(alpha):
    rng = np.random.default_rng(301)
    k = np.array([0.5, 0.99])[:, None, None]
    b = np.array([0.05, 5.0])[None, :, None]
    k, b = (x * np.ones((2, 2, 16)) for x in (k, b))
    gamma = 1.02 * np.asarray(theory.gamma_cor1(alpha, k))
    v_t = theory.v_t_of(gamma, U, RHO_A, alpha * RHO_A)
    rhat, v = random_encounters(k.size, v_t.ravel(), rng)  # guardian at rest: v_T/P = v_T
    sup, escaped, _ = pursue(alpha * rhat, v, k.ravel() * U / RHO_A, b.ravel(), dt=5e-3,
                             t_max=10.0)
    assert not escaped.any()
    # the paper's eq. (7) (k = 1) is not enough for k = 0.5: a radial encounter escapes
    g7 = 1.02 * theory.gamma_cor1(alpha)
    v_t = theory.v_t_of(g7, U, RHO_A, alpha * RHO_A)
    _, esc, _ = pursue([[alpha, 0.0]], [[-v_t, 0.0]], 0.5, 0.01, dt=5e-3, t_max=6.0)
    assert esc[0]

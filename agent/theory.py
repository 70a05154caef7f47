"""The theory of Section III of Shishika & Paley: capture conditions and orbit parameters.

Pure functions (numpy and the standard library only) that broadcast over array arguments.

Capture conditions, in the nondimensional parameters of eq. (2), alpha = rho_p / rho_a and
Gamma = 2 u_max (rho_a + rho_p) / v_T^2:

- Prop. 1, eq. (1): a guardian at rest when the pursuit starts never captures if Gamma < 1;
- Prop. 2, eq. (6): capture is guaranteed if ||v_T/P(t0)|| <= v0 = v_T sqrt(Gamma (1 - alpha) / 2)
  (see `capture_speed_bound` for the bound that holds for a given gain c: the proof of Prop. 2
  gives sqrt(c (rho_a^2 - rho_p^2)), which reaches v0 only as c -> u_max / rho_a);
- Cor. 1, eq. (7): a guardian at rest is guaranteed to capture if Gamma > 2 / (1 - alpha);
- Cor. 2, eq. (8): a circling swarm is guaranteed to capture if
  sqrt(Gamma / 2) (sqrt(alpha / (1 + alpha)) + sqrt(1 - alpha)) > 1.

These split the (alpha, Gamma) plane into the regions of Fig. 3 (`region`). Orbit parameters of
Section III-C: the energy E of eq. (10) with the potential U of Remark 1, the normalized energy
eps of eq. (11), the roundness omega of eq. (12) and the inverse map of Remark 2.

Units: lengths [m], speeds [m/s], accelerations [m/s^2], gains [1/s^2]; alpha, Gamma, eps and
omega are nondimensional.
"""

from __future__ import annotations

import math

import numpy as np

#: the three forms of the potential U(rho) of Remark 1
POTENTIALS = ("saturated", "unsaturated", "general")

#: region codes returned by `region_code`: 0 = no guarantee either way, -1 = invalid input
REGION_NAMES = {1: "R1", 2: "R2", 3: "R3"}


def _out(x: np.ndarray) -> float | np.ndarray:
    """A Python float for 0-d results, the array otherwise."""
    x = np.asarray(x)
    return float(x) if x.ndim == 0 else x


# ---- eq. (2) ---------------------------------------------------------------------------------


def alpha_of(rho_p, rho_a):
    """alpha = rho_p / rho_a, eq. (2): ratio of the identity and awareness ranges (A1, A2)."""
    return _out(np.asarray(rho_p, dtype=float) / np.asarray(rho_a, dtype=float))  # eq. (2)


def gamma_of(u_max, rho_a, rho_p, v_t):
    """Gamma = 2 u_max (rho_a + rho_p) / v_T^2, eq. (2): guardian capability over intruder speed.

    u_max [m/s^2], rho_a, rho_p [m], v_t [m/s].
    """
    u, ra, rp, vt = (np.asarray(x, dtype=float) for x in (u_max, rho_a, rho_p, v_t))
    return _out(2.0 * u * (ra + rp) / vt**2)  # eq. (2)


def alpha_gamma(u_max, rho_a, rho_p, v_t):
    """(alpha, Gamma) of eq. (2) from the physical parameters."""
    return alpha_of(rho_p, rho_a), gamma_of(u_max, rho_a, rho_p, v_t)


def v_t_of(gamma, u_max, rho_a, rho_p):
    """The intruder speed v_T [m/s] that gives `gamma`: eq. (2) solved for v_T."""
    g, u, ra, rp = (np.asarray(x, dtype=float) for x in (gamma, u_max, rho_a, rho_p))
    return _out(np.sqrt(2.0 * u * (ra + rp) / g))  # eq. (2)


# ---- Prop. 2, eq. (6) ------------------------------------------------------------------------


def v0_over_vt(alpha, gamma):
    """v0 / v_T = sqrt(Gamma (1 - alpha) / 2), eq. (6) (Prop. 2's capture radius over v_T)."""
    a, g = np.asarray(alpha, dtype=float), np.asarray(gamma, dtype=float)
    return _out(np.sqrt(g * (1.0 - a) / 2.0))  # eq. (6)


def v0_of(v_t, alpha, gamma):
    """v0 = v_T sqrt(Gamma (1 - alpha) / 2), eq. (6) [m/s].

    Equal to sqrt(u_max (rho_a^2 - rho_p^2) / rho_a): it does not depend on v_T.
    """
    return _out(np.asarray(v_t, dtype=float) * np.asarray(v0_over_vt(alpha, gamma)))  # eq. (6)


def v0_physical(u_max, rho_a, rho_p):
    """v0 of eq. (6) from physical parameters: sqrt(u_max (rho_a^2 - rho_p^2) / rho_a) [m/s]."""
    u, ra, rp = (np.asarray(x, dtype=float) for x in (u_max, rho_a, rho_p))
    return _out(np.sqrt(u * (ra**2 - rp**2) / ra))  # eq. (6) with eq. (2) substituted


def capture_speed_bound(c, rho_a, rho_p):
    """The capture guarantee the proof of Prop. 2 gives for the gain c: sqrt(c (rho_a^2 - rho_p^2)).

    Under eq. (5) the energy V = |r_T/P|^2 / 2 + |v_T/P|^2 / (2c) never increases, so an
    encounter with ||v_T/P(t0)|| <= sqrt(c (rho_a^2 - rho_p^2)) [m/s] keeps the target within
    rho_a, for every damping gain b > 0. This equals v0 of eq. (6) times sqrt(c rho_a / u_max):
    under eq. (3) it is strictly below v0, and reaches it only as c -> u_max / rho_a. The
    simulations of tests/agent/test_propositions.py show that it is tight for small b and that
    v0 itself is not a guarantee for smaller c (docs/theory.md).
    """
    c, ra, rp = (np.asarray(x, dtype=float) for x in (c, rho_a, rho_p))
    return _out(np.sqrt(c * (ra**2 - rp**2)))  # proof of Prop. 2, before eq. (6)


# ---- thresholds of Fig. 3: the Gamma boundaries at a given alpha -----------------------------


def _alpha(alpha) -> np.ndarray:
    a = np.asarray(alpha, dtype=float)
    return np.where((a > 0) & (a < 1), a, np.nan)


def gamma_prop1(alpha):
    """The boundary of Prop. 1, eq. (1): Gamma = 1 at every alpha in (0, 1) (NaN outside)."""
    # eq. (1) at equality, u_max = v_T^2 / (2 (rho_p + rho_a)), is Gamma = 1 by eq. (2)
    return _out(np.where(np.isnan(_alpha(alpha)), np.nan, 1.0))


def gamma_prop1_delay(u_max, rho_a, rho_p, delay):
    """Prop. 1's boundary, eq. (1), for a guardian that reacts only after an actuation delay.

    An extension, not in the paper: a guardian at rest that can accelerate (at most u_max) only
    `delay` [s] after the pursuit starts loses a target flying through it if
    v_T delay + v_T^2 / (2 u_max) > rho_a + rho_p, that is if Gamma < 1 + 2 u_max delay / v_T.
    Returns that Gamma boundary; delay = 0 gives eq. (1)'s Gamma = 1. With the testbed of
    Section IV (u_max = 6, rho_a = 0.6, rho_p = 0.4, 0.17 s) it is 1.787, the "Gamma > 1.78"
    the experiments needed.
    """
    u, ra, rp, tau = (np.asarray(x, dtype=float) for x in (u_max, rho_a, rho_p, delay))
    v_t = -u * tau + np.sqrt((u * tau) ** 2 + 2.0 * u * (ra + rp))  # eq. (1) with the delay
    return _out(2.0 * u * (ra + rp) / v_t**2)  # eq. (2) at that speed


#: halvings of the bisection in `gamma_prop1_latency` (the bracket is at most a few seconds wide:
#: 2^-80 of it is far below a double's resolution)
_BISECT_STEPS = 80


def _lag_motion(s, lag, u):
    """Speed [m/s] and distance [m] gained by a pursuer at rest s [s] after full command u_max
    reaches its first-order lag of time constant `lag` [s] (a(s) = u (1 - exp(-s / lag)))."""
    t = np.where(lag > 0, lag, 1.0)
    e = -np.expm1(-s / t)  # 1 - exp(-s / T), accurate for s << T
    speed = np.where(lag > 0, u * (s - t * e), u * s)
    dist = np.where(lag > 0, u * (0.5 * s * s - t * s + t * t * e), 0.5 * u * s * s)
    return speed, dist


def gamma_prop1_latency(u_max, rho_a, rho_p, delay=0.0, lag=0.0):
    """Prop. 1's boundary, eq. (1), for a bang-bang pursuer behind a delay and a first-order lag.

    An extension, not in the paper (Section IV-A's "about 170 ms" of latency, two ways to model
    it). Prop. 1's easiest case: the guardian at rest, the intruder's line through it at speed
    v_T. The pursuit starts when the intruder is rho_p [m] ahead; the guardian commands u_max
    [m/s^2] along v_T; that command passes a pure delay `delay` [s], then a first-order lag of
    time constant `lag` [s] (da/dt = (a_cmd - a) / lag, a = 0 at first), the order of
    `simulator.dynamics`. At s = t - delay >= 0 the guardian's acceleration, speed and distance
    are a(s) = u_max (1 - e^(-s/lag)), v(s) = u_max (s - lag (1 - e^(-s/lag))) and
    p(s) = u_max (s^2/2 - lag s + lag^2 (1 - e^(-s/lag))). The intruder gains on it until the
    speeds match, v(s*) = v_T, where its lead is x(s*) = v_T (delay + s*) - p(s*) - rho_p; the
    target escapes (A2) iff x(s*) > rho_a. No command does better: a(s) is monotone in the
    command, so full u_max maximizes v at every instant and so minimizes x(s*).

    The boundary x(s*) = rho_a is one scalar equation. Written in s*, with v_T = v(s*),
    f(s*) = v(s*) (delay + s*) - p(s*) - (rho_a + rho_p) = 0, and df/ds* = a(s*) (delay + s*)
    > 0, so f has one root on s* > 0 (f(0) < 0): found here by bisection. Then
    Gamma = 2 u_max (rho_a + rho_p) / v_T^2 (eq. (2)). Without a lag, v = u_max s* and the root is
    `gamma_prop1_delay`'s closed form, returned as such: delay = 0 gives eq. (1)'s Gamma = 1,
    and the lag's root tends to it as lag -> 0. The testbed (u_max = 6, rho_a = 0.6,
    rho_p = 0.4): a 0.17 s delay 1.787, a 0.17 s lag 1.616, both 2.733. Broadcasts.
    """
    u, ra, rp, tau, lag = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (u_max, rho_a, rho_p, delay, lag)))
    room = ra + rp

    def f(s):
        v, p = _lag_motion(s, lag, u)
        return v * (tau + s) - p - room  # the lead at the speed match, minus rho_a

    hi = np.ones_like(u)
    for _ in range(64):  # bracket: f(hi) >= 0 (f grows at least like u_max s^2 / 2)
        low = f(hi) < 0
        if not low.any():
            break
        hi = np.where(low, 2.0 * hi, hi)
    lo = np.zeros_like(u)
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        neg = f(mid) < 0
        lo, hi = np.where(neg, mid, lo), np.where(neg, hi, mid)
    v_t = _lag_motion(0.5 * (lo + hi), lag, u)[0]
    gamma = 2.0 * u * room / v_t**2  # eq. (2) at that speed
    closed = np.asarray(gamma_prop1_delay(u, ra, rp, tau))
    return _out(np.where(lag > 0, gamma, closed))


def gamma_cor1(alpha, gain_ratio=1.0):
    """The boundary of Cor. 1, eq. (7): Gamma = 2 / (1 - alpha) (NaN outside alpha in (0, 1)).

    `gain_ratio` k = c rho_a / u_max in (0, 1]: with v0 replaced by the bound that holds for the
    gain c (`capture_speed_bound`, v0 sqrt(k)), the condition v_T < v0 sqrt(k) becomes
    Gamma > 2 / (k (1 - alpha)). The paper's eq. (7) is the limit k = 1 of eq. (3).
    """
    k = np.asarray(gain_ratio, dtype=float)
    return _out(2.0 / (k * (1.0 - _alpha(alpha))))  # eq. (7)


def gamma_cor2(alpha, gain_ratio=1.0):
    """The boundary of Cor. 2, eq. (8): Gamma = 2 / (sqrt(alpha / (1 + alpha)) + sqrt(1 - alpha))^2.

    Eq. (8) solved for Gamma (NaN outside alpha in (0, 1)). Over (0, 1) this curve lies
    strictly between the other two: it is at least 1.15286 (its minimum, at alpha = 0.3086), so
    above Prop. 1's Gamma = 1, and below Cor. 1's 2 / (1 - alpha) because
    sqrt(alpha / (1 + alpha)) + sqrt(1 - alpha) > sqrt(1 - alpha); both boundaries tend to 2 as
    alpha -> 0, and it tends to 4 as alpha -> 1.

    `gain_ratio` k = c rho_a / u_max in (0, 1]: the proof of Cor. 2 with v0 sqrt(k) in place of
    v0 (see `gamma_cor1`) gives 2 / (sqrt(alpha / (1 + alpha)) + sqrt(k (1 - alpha)))^2.
    """
    a = _alpha(alpha)
    k = np.asarray(gain_ratio, dtype=float)
    s = np.sqrt(a / (1.0 + a)) + np.sqrt(k * (1.0 - a))
    return _out(2.0 / s**2)  # eq. (8)


def cor2_lhs(alpha, gamma):
    """The left-hand side of eq. (8), sqrt(Gamma / 2) (sqrt(alpha / (1 + alpha)) + sqrt(1 - alpha)).

    Cor. 2 guarantees capture by a circling swarm where it exceeds 1.
    """
    a, g = _alpha(alpha), np.asarray(gamma, dtype=float)
    return _out(np.sqrt(g / 2.0) * (np.sqrt(a / (1.0 + a)) + np.sqrt(1.0 - a)))  # eq. (8)


def thresholds(alpha) -> dict[str, float | np.ndarray]:
    """The Gamma boundaries at `alpha`: {"prop1": eq. (1), "cor1": eq. (7), "cor2": eq. (8)}."""
    return {"prop1": gamma_prop1(alpha), "cor1": gamma_cor1(alpha), "cor2": gamma_cor2(alpha)}


def region_code(alpha, gamma):
    """The region of Fig. 3 for each (alpha, Gamma), as an integer array (broadcasts).

    1 = R1, Gamma < 1: a static guardian never captures (Prop. 1, eq. (1));
    2 = R2, Cor. 2 curve < Gamma <= 2 / (1 - alpha): a circling swarm is guaranteed to capture
        (Cor. 2, eq. (8)) but a static one is not (Cor. 1, eq. (7));
    3 = R3, Gamma > 2 / (1 - alpha): a static guardian is guaranteed to capture (Cor. 1, eq. (7));
    0 = 1 <= Gamma <= Cor. 2 curve: the paper neither guarantees nor rules out capture;
    -1 = invalid input (alpha outside (0, 1), Gamma not a positive number).
    Since 1 < Cor. 2 curve < Cor. 1 curve on (0, 1) (see `gamma_cor2`), the cases are disjoint.
    """
    a, g = np.broadcast_arrays(_alpha(alpha), np.asarray(gamma, dtype=float))
    valid = ~np.isnan(a) & (g > 0) & np.isfinite(g)
    g = np.where(valid, g, 1.0)
    code = np.zeros(a.shape, dtype=np.int64)
    code = np.where(g < 1.0, 1, code)  # eq. (1)
    code = np.where(np.asarray(cor2_lhs(a, g)) > 1.0, 2, code)  # eq. (8), strict as in the paper
    code = np.where(g > np.asarray(gamma_cor1(a)), 3, code)  # eq. (7)
    return np.where(valid, code, -1)


def region(alpha: float, gamma: float) -> str | None:
    """The region of Fig. 3: "R1", "R2", "R3", or None where the paper guarantees nothing.

    Scalar form of `region_code` (eqs. (1), (7) and (8)); raises ValueError for alpha outside
    (0, 1) or a Gamma that is not a positive finite number.
    """
    code = int(region_code(alpha, gamma))
    if code < 0:
        raise ValueError(
            f"need 0 < alpha < 1 and a positive finite Gamma (got alpha={alpha}, Gamma={gamma})"
        )
    return REGION_NAMES.get(code)


# ---- orbit parameters, eqs. (10)-(12), Remarks 1 and 2 ----------------------------------------


def _check_potential(potential: str, k_center) -> None:
    if potential not in POTENTIALS:
        raise ValueError(f"potential = {potential!r} must be one of {', '.join(POTENTIALS)}")
    if potential != "saturated" and (k_center is None or not k_center > 0):
        raise ValueError(f"potential = {potential!r} needs k_center > 0 (got {k_center})")


def potential_energy(rho, *, u_max, potential: str = "saturated", k_center=None):
    """U(rho) of eq. (10) in the three forms of Remark 1 [m^2/s^2].

    "saturated" (K_center large, F_center always at u_max): U = u_max rho;
    "unsaturated" (K_center small, never saturated): U = K_center rho^2 / 2;
    "general": K_center rho^2 / 2 for |rho| < u_max / K_center, else
               u_max (rho - u_max / (2 K_center)), the potential of eq. (9)'s force.
    """
    _check_potential(potential, k_center)
    rho = np.asarray(rho, dtype=float)
    u = np.asarray(u_max, dtype=float)
    if potential == "saturated":
        return _out(u * rho)  # Remark 1 / Section III-C: U = u_max rho
    k = float(k_center)
    quad = 0.5 * k * rho**2  # Remark 1: U = K_center rho^2 / 2
    if potential == "unsaturated":
        return _out(quad)
    lin = u * (np.abs(rho) - u / (2.0 * k))  # Remark 1, general case, |rho| >= u_max / K_center
    return _out(np.where(np.abs(rho) < u / k, quad, lin))


def energy(v, rho, *, u_max, potential: str = "saturated", k_center=None):
    """E(v, rho) = v^2 / 2 + U(rho), eq. (10) [m^2/s^2], with U of Remark 1."""
    u_rho = potential_energy(rho, u_max=u_max, potential=potential, k_center=k_center)
    return _out(0.5 * np.asarray(v, dtype=float) ** 2 + np.asarray(u_rho))  # eq. (10)


def baseline_energy(*, v_t, u_max, rho_p, rho_a, potential: str = "saturated", k_center=None):
    """E0 = E(v_T - v0, rho_p) of eq. (11): the circling motion of Cor. 2 [m^2/s^2].

    v0 of eq. (6) from the same u_max: v0 = sqrt(u_max (rho_a^2 - rho_p^2) / rho_a).
    """
    v0 = np.asarray(v0_physical(u_max, rho_a, rho_p))
    return energy(np.asarray(v_t, dtype=float) - v0, rho_p, u_max=u_max, potential=potential,
                  k_center=k_center)  # eq. (11): E0 = E(v_T - v0, rho_p)


def circular_speed(r, *, u_max, potential: str = "saturated", k_center=None):
    """v*_max of eq. (12): the speed of a circular orbit of radius r [m/s].

    sqrt(u_max r) for the saturated force (the paper's eq. (12)); sqrt(K_center) r unsaturated;
    sqrt(r min(K_center r, u_max)) in general, so that omega = 1 is a circle in every form.
    """
    _check_potential(potential, k_center)
    r = np.asarray(r, dtype=float)
    u = np.asarray(u_max, dtype=float)
    if potential == "saturated":
        return _out(np.sqrt(u * r))  # eq. (12): v*_max = sqrt(u_max R_min)
    k = float(k_center)
    if potential == "unsaturated":
        return _out(math.sqrt(k) * r)  # centripetal K r = v^2 / r
    return _out(np.sqrt(r * np.minimum(k * r, u)))  # centripetal |F_center(r)| = v^2 / r


def eps_omega_from_orbit(r_min, v_max, *, v_t, u_max, rho_p, rho_a, potential: str = "saturated",
                         k_center=None):
    """(eps, omega) of the orbit with closest distance R_min [m] and speed v_max there [m/s].

    eps = E(v_max, R_min) / E0, eq. (11), with E of eq. (10) and E0 of `baseline_energy`;
    omega = v*_max / v_max, eq. (12), with v*_max of `circular_speed`. Orbits of the central
    force have omega in [0, 1] (omega > 1: no such orbit, R_min > v_max^2 / u_max in the
    saturated case). The origin (0, 0) gives eps = 0 and omega = NaN (Remark 2).
    """
    kw = {"u_max": u_max, "potential": potential, "k_center": k_center}
    e0 = np.asarray(baseline_energy(v_t=v_t, rho_p=rho_p, rho_a=rho_a, **kw))
    eps = np.asarray(energy(v_max, r_min, **kw)) / e0  # eq. (11)
    v = np.asarray(v_max, dtype=float)
    v_star = np.asarray(circular_speed(r_min, **kw))
    with np.errstate(divide="ignore", invalid="ignore"):
        omega = np.where(v > 0, v_star / np.where(v > 0, v, 1.0), np.nan)  # eq. (12)
    return _out(eps), _out(omega)


def orbit_from_eps_omega(eps, omega, *, v_t, u_max, rho_p, rho_a, potential: str = "saturated",
                         k_center=None) -> tuple[float, float]:
    """(R_min [m], v_max [m/s]) of the orbit with energy eps and roundness omega, Remark 2.

    The inverse of `eps_omega_from_orbit`, in closed form. With E = eps E0 (eq. (11)) and
    v*_max = omega v_max (eq. (12)):
    saturated:   E = v^2 (1/2 + omega^2),  R = omega^2 v^2 / u_max;
    unsaturated: E = v^2 (1 + omega^2) / 2,  R = omega v / sqrt(K_center);
    general:     the unsaturated branch while R < u_max / K_center, otherwise
                 E = v^2 (1/2 + omega^2) - u_max^2 / (2 K_center), R = omega^2 v^2 / u_max.
    eps = 0 maps to the origin. Broadcasts; raises ValueError unless eps >= 0, 0 <= omega <= 1.
    """
    _check_potential(potential, k_center)
    eps = np.asarray(eps, dtype=float)
    om = np.asarray(omega, dtype=float)
    if not (np.all(eps >= 0) and np.all((om >= 0) & (om <= 1))):
        raise ValueError(f"need eps >= 0 and 0 <= omega <= 1 (got eps={eps}, omega={om})")
    u = np.asarray(u_max, dtype=float)
    e = eps * np.asarray(baseline_energy(v_t=v_t, u_max=u_max, rho_p=rho_p, rho_a=rho_a,
                                         potential=potential, k_center=k_center))  # eq. (11)
    v_sat = np.sqrt(e / (0.5 + om**2))  # eqs. (10)-(12), U = u_max rho
    if potential == "saturated":
        return _out(om**2 * v_sat**2 / u), _out(v_sat)  # eq. (12): R = (omega v)^2 / u_max
    k = float(k_center)
    v_quad = np.sqrt(2.0 * e / (1.0 + om**2))  # eqs. (10)-(12), U = K rho^2 / 2
    r_quad = om * v_quad / math.sqrt(k)  # eq. (12): omega v = sqrt(K) R
    if potential == "unsaturated":
        return _out(r_quad), _out(v_quad)
    v_lin = np.sqrt((e + u**2 / (2.0 * k)) / (0.5 + om**2))  # Remark 1's linear branch
    r_lin = om**2 * v_lin**2 / u
    quad = r_quad < u / k
    return _out(np.where(quad, r_quad, r_lin)), _out(np.where(quad, v_quad, v_lin))


__all__ = [
    "POTENTIALS",
    "REGION_NAMES",
    "alpha_gamma",
    "alpha_of",
    "baseline_energy",
    "capture_speed_bound",
    "circular_speed",
    "cor2_lhs",
    "energy",
    "eps_omega_from_orbit",
    "gamma_cor1",
    "gamma_cor2",
    "gamma_of",
    "gamma_prop1",
    "gamma_prop1_delay",
    "gamma_prop1_latency",
    "orbit_from_eps_omega",
    "potential_energy",
    "region",
    "region_code",
    "thresholds",
    "v0_of",
    "v0_over_vt",
    "v0_physical",
    "v_t_of",
]

"""agent/perception.py: (A1) and (A2) as a state machine, by property tests over distance paths.

The reference is the rule read straight from Section II, not a recursion: after tick k a body's
identity is known iff there is a tick j <= k at which it was within rho_p and it stayed within
rho_a at every tick from j to k. Pursuit of an intruder starts at rho_p and lasts while it stays
within rho_a, so the same rule decides whether it is the target.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from agent.config import load_scenario
from agent.control import guardian_accel, law_params
from agent.controller import Bodies, MemoryState, decide
from agent.perception import Kind, Phase, perceive, update_identity

RHO_P, RHO_A = 0.5, 1.0
dist_path = st.lists(st.floats(0.0, 2.5), min_size=1, max_size=40)
ranges = st.tuples(st.floats(0.05, 1.0), st.floats(1.05, 3.0)).map(lambda t: (t[0], t[0] * t[1]))
PROPS = settings(max_examples=200, deadline=None)


def known_by_definition(d: list[float], rho_p: float, rho_a: float) -> list[bool]:
    """(A2) read literally: identified at some j <= k within rho_p, within rho_a since."""
    out = []
    for k in range(len(d)):
        out.append(any(d[j] <= rho_p and all(x <= rho_a for x in d[j:k + 1])
                       for j in range(k + 1)))
    return out


@seed(2001)
@PROPS
@given(d=dist_path, rr=ranges)
def test_update_identity_follows_a2(d, rr):
    rho_p, rho_a = rr
    d = [x * rho_a for x in d]
    known = np.array(False)
    got = []
    for x in d:
        new = update_identity(x, known, rho_p, rho_a)
        if new and not known:
            assert x <= rho_p  # identity is learnt only within rho_p
        if known and x <= rho_a:
            assert new  # and kept while within rho_a
        if x > rho_a:
            assert not new  # forgotten beyond rho_a
        known = new
        got.append(bool(known))
    assert got == known_by_definition(d, rho_p, rho_a)


@seed(2002)
@settings(max_examples=50, deadline=None)
@given(paths=st.lists(st.lists(st.floats(0.0, 2.5), min_size=12, max_size=12), min_size=1,
                      max_size=6))
def test_update_identity_is_elementwise_over_batches(paths):
    d = np.array(paths)  # (bodies, ticks)
    known = np.zeros(d.shape[0], bool)
    for k in range(d.shape[1]):
        known = update_identity(d[:, k], known, RHO_P, RHO_A)
        expect = [known_by_definition(list(row), RHO_P, RHO_A)[k] for row in d]
        assert known.tolist() == expect
    grid = update_identity(np.full((2, 3), 0.7), np.array([[True], [False]]), RHO_P, RHO_A)
    assert grid.tolist() == [[True] * 3, [False] * 3]


def _view(d_intruder, d_guardian, theta, known, target, sense_range=RHO_A):
    ids = np.array([7, 3, 1000])  # self, another guardian, the intruder
    kinds = np.array([Kind.GUARDIAN, Kind.GUARDIAN, Kind.INTRUDER])
    u = np.array([np.cos(theta), np.sin(theta)])
    pos = np.array([[0.0, 0.0], -d_guardian * u, d_intruder * u])
    vel = np.array([[0.0, 0.0], [0.1, 0.2], [-1.0, 0.5]])
    return perceive(7, pos[0], ids, kinds, pos, vel, known, target, RHO_P, RHO_A, sense_range)


@seed(2003)
@PROPS
@given(d=dist_path, g=dist_path, theta=st.floats(0, 2 * np.pi),
       extra=st.sampled_from([RHO_A, 2.0]))
def test_pursuit_starts_at_rho_p_and_lasts_while_within_rho_a(d, g, theta, extra):
    g = (g * len(d))[: len(d)]
    expect_t = known_by_definition(d, RHO_P, RHO_A)
    expect_g = known_by_definition(g, RHO_P, RHO_A)
    known, target = frozenset(), None
    for k, (di, dg) in enumerate(zip(d, g, strict=True)):
        seen = _view(di, dg, theta, known, target, sense_range=extra)
        known, target = seen.known, seen.target
        assert (target == 1000) == expect_t[k]
        assert (1000 in known) == expect_t[k] and (3 in known) == expect_g[k]
        assert 7 not in seen.ids  # never perceives itself
        assert list(seen.ids) == sorted(seen.ids)
        # (A1): position and velocity within the sense range, identity hidden until (A2)
        for body, dist, exp in ((1000, di, expect_t[k]), (3, dg, expect_g[k])):
            present = body in seen.ids
            assert present == (dist <= extra)
            if present:
                kind = seen.kind[list(seen.ids).index(body)]
                want = (Kind.INTRUDER if body == 1000 else Kind.GUARDIAN) if exp else Kind.UNKNOWN
                assert kind == want


def test_nearest_identified_intruder_becomes_the_target_and_is_kept():
    ids = np.array([0, 1001, 1002])
    kinds = np.array([Kind.GUARDIAN, Kind.INTRUDER, Kind.INTRUDER])
    vel = np.zeros((3, 2))

    def step(d1, d2, known, target):
        pos = np.array([[0.0, 0.0], [d1, 0.0], [0.0, d2]])
        return perceive(0, pos[0], ids, kinds, pos, vel, known, target, RHO_P, RHO_A, RHO_A)

    s = step(0.45, 0.3, frozenset(), None)
    assert s.target == 1002  # both within rho_p: the nearer
    s = step(0.1, 0.9, s.known, s.target)
    assert s.target == 1002  # kept while within rho_a although 1001 is nearer
    s = step(0.1, 1.01, s.known, s.target)
    assert s.target == 1001  # lost beyond rho_a: the other identified intruder takes over
    s = step(0.6, 0.4, s.known, s.target)
    assert s.target == 1001


def test_decide_switches_lambda_with_perception():
    sc = load_scenario("fig5")
    p = law_params(sc)
    me = np.array([0.2, 0.1])

    def bodies(d):
        return Bodies(np.array([0, 1000]), np.array([Kind.GUARDIAN, Kind.INTRUDER]),
                      np.array([me, me + [d, 0.0]]), np.array([[0.0, 0.3], [-1.0, 0.0]]))

    state = MemoryState()
    outcomes = []
    for d in (1.5, 0.9, 0.49, 0.9, 1.0, 1.01, 0.7):
        dec = decide(0, bodies(d), state, sc, p)
        state = dec.state
        outcomes.append(dec.phase)
        lam = 1.0 if dec.phase is Phase.PURSUIT else 0.0
        expect = guardian_accel(me, np.array([0.0, 0.3]), lam, me + [d, 0.0],
                                np.array([-1.0, 0.0]), None, None, None, p)
        assert np.allclose(dec.acc, expect, rtol=1e-14, atol=1e-15)
        assert dec.hidden == (1 if (d <= RHO_A and dec.phase is Phase.SWARMING) else 0)
    S, P = Phase.SWARMING, Phase.PURSUIT
    assert outcomes == [S, S, P, P, P, S, S]
    missing = decide(5, bodies(0.3), MemoryState(), sc, p)
    assert missing.phase is Phase.FAILSAFE and missing.own_pose_missing
    assert np.array_equal(missing.acc, np.zeros(2))


@pytest.mark.parametrize("kind", [Kind.GUARDIAN, Kind.INTRUDER])
def test_a_guardian_is_never_pursued(kind):
    ids = np.array([0, 5])
    kinds = np.array([Kind.GUARDIAN, kind])
    pos = np.array([[0.0, 0.0], [0.2, 0.0]])
    seen = perceive(0, pos[0], ids, kinds, pos, np.zeros((2, 2)), frozenset(), None, RHO_P,
                    RHO_A, RHO_A)
    assert (seen.target == 5) == (kind is Kind.INTRUDER)

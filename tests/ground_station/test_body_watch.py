"""The body watch: a rigid body frozen, missing or untracked for longer than the mocap timeout
is reported once when it starts and once when it ends; a repeated sample is no news."""

from __future__ import annotations

import pytest

from ground_station.natnet.parse import RigidBody
from ground_station.poses import BodyFault, BodyWatch

TIMEOUT = 0.1
DT = 0.01  # 100 Hz


def rb(k: int, valid: bool = True) -> RigidBody:
    """A tracked body with Motive's noise: every sample differs from the one before."""
    return RigidBody(3, (0.5 + 1e-5 * k, 1.0, -0.2), (0.0, 1e-6 * k, 0.0, 1.0), 0.0,
                     1 if valid else 0)


@pytest.mark.parametrize("fault", list(BodyFault))
def test_each_fault_starts_after_the_timeout_and_ends_with_the_first_good_sample(fault):
    w = BodyWatch(TIMEOUT)
    changes = []
    fresh = []
    for k in range(100):
        t = k * DT
        sample = rb(k)
        if 20 <= k < 50:  # the fault: 0.3 s
            sample = {BodyFault.FROZEN: rb(19), BodyFault.MISSING: None,
                      BodyFault.UNTRACKED: rb(k, valid=False)}[fault]
        ok, ch = w.observe(t, sample)
        fresh.append(ok)
        changes += [(k, f, phase) for f, phase in ch]
    # the last good sample is frame 19 (t = 0.19 s): the fault starts once t - 0.19 > 0.1
    assert changes == [(30, fault, "start"), (50, fault, "end")]
    assert fresh == [True] * 20 + [False] * 30 + [True] * 50
    assert w.fault is None


def test_a_short_dropout_is_no_fault_and_a_body_never_seen_is_not_watched():
    w = BodyWatch(TIMEOUT)
    assert w.observe(0.0, None) == (False, [])  # never seen: the unknown-ids report says it
    for k in range(1, 200):
        assert w.observe(k * DT, None)[1] == []
    w = BodyWatch(TIMEOUT)
    out = [w.observe(k * DT, None if 10 <= k < 19 else rb(k))[1] for k in range(40)]
    assert not any(out)  # 90 ms missing: within the timeout


def test_one_fault_turning_into_another_ends_the_first():
    w = BodyWatch(TIMEOUT)
    seq = [rb(k) for k in range(10)] + [rb(9)] * 15 + [None] * 15 + [rb(50)]
    changes = [(k, f, p) for k, s in enumerate(seq) for f, p in w.observe(k * DT, s)[1]]
    assert changes == [(20, BodyFault.FROZEN, "start"), (25, BodyFault.FROZEN, "end"),
                       (25, BodyFault.MISSING, "start"), (40, BodyFault.MISSING, "end")]

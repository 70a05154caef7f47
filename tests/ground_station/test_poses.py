"""Mocap frame conventions, headings, and the velocity/validity tracker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground_station.poses import Axis, BodyTracker, from_world, to_world, yaw_of, yaw_quat


def test_axis_conventions():
    # Motive Y-up (X, Y up, Z): world x = X, y = -Z, z = Y
    assert np.allclose(to_world((1.0, 2.0, 3.0), Axis.Y_UP), (1.0, -3.0, 2.0))
    assert np.allclose(to_world((1.0, 2.0, 3.0), Axis.Z_UP), (1.0, 2.0, 3.0))
    assert np.allclose(to_world((1.0, 2.0, 3.0), Axis.Z_UP, origin=(0.5, -1.0)), (0.5, 3.0, 3.0))
    for axis in Axis:
        p = (0.3, -1.2, 0.8)
        assert np.allclose(to_world(from_world(p, axis, (0.1, 0.2)), axis, (0.1, 0.2)), p)


@pytest.mark.parametrize("axis", list(Axis))
def test_yaw_round_trip(axis):
    for yaw in np.linspace(-3.0, 3.0, 13):
        assert math.isclose(yaw_of(yaw_quat(yaw, axis), axis), yaw, abs_tol=1e-12)
    # a Y-up body rotated +90 deg about Motive's +Y points its x axis along Motive -Z = world +y
    q = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
    if axis is Axis.Y_UP:
        assert math.isclose(yaw_of(q, axis), math.pi / 2)
    assert math.isclose(yaw_of(yaw_quat(0.0, axis), axis, offset_rad=0.25), 0.25)


def test_tracker_velocity_and_validity():
    tr = BodyTracker(alpha=1.0, max_gap_s=0.1)
    p = tr.update(0.00, 1, (0.0, 0.0, 1.0), 0.0, True)
    assert p.vel == (0.0, 0.0) and p.valid
    p = tr.update(0.01, 2, (0.02, -0.01, 1.0), 0.0, True)  # 2 m/s, -1 m/s
    assert np.allclose(p.vel, (2.0, -1.0)) and p.valid
    p = tr.update(0.02, 3, (9.0, 9.0, 9.0), 0.0, False)  # tracking lost: keep, mark invalid
    assert not p.valid and p.pos == (0.02, -0.01) and p.vel == (0.0, 0.0) and p.frame == 2
    p = tr.update(0.03, 4, (0.06, -0.01, 1.0), 0.0, True)  # back: a plain difference over 20 ms
    assert p.valid and np.allclose(p.vel, (2.0, 0.0))
    p = tr.update(0.50, 5, (1.0, 1.0, 1.0), 0.0, True)  # after a long gap: no velocity guess
    assert p.vel == (0.0, 0.0)
    p = tr.update(0.51, 6, (1.0, 1.0, float("nan")), 0.0, True)  # NaN is not a pose
    assert not p.valid
    smooth = BodyTracker(alpha=0.5)
    smooth.update(0.0, 1, (0.0, 0.0, 0.0), 0.0, True)
    smooth.update(0.01, 2, (0.01, 0.0, 0.0), 0.0, True)  # raw 1 m/s -> 0.5
    assert np.allclose(smooth.update(0.02, 3, (0.02, 0.0, 0.0), 0.0, True).vel, (0.75, 0.0))

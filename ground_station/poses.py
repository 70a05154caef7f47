"""Mocap rigid bodies -> the planar world frame of the control law. Pure numpy.

Motive streams positions in metres in its own frame, Y-up by default (X, Y up, Z) or Z-up
(X, Y, Z up), both right-handed. The world frame of the paper is planar, (x, y) relative to the
protected point O, with z up:

    Y-up: (x, y, z) = (X, -Z, Y) - origin        Z-up: (x, y, z) = (X, Y, Z) - origin

The heading psi [rad] is the angle of the rigid body's local x axis projected on the floor, plus a
per-vehicle offset (the body's axes are Motive's at the moment the rigid body was created).
Velocity is not streamed: `BodyTracker` differentiates successive valid positions using Motive's
frame timestamps, low-pass filtered (v <- v + alpha (dp/dt - v)); a body whose tracking-valid
flag is clear, or that is missing from the frame, keeps its last valid pose but is marked invalid
so its guardian holds instead of flying on old data. `BodyWatch` says when a body has been
frozen (bit-identical samples), missing or untracked for longer than the mocap timeout.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np


class BodyFault(enum.StrEnum):
    FROZEN = "frozen"
    """tracked, but position and orientation bit-identical frame after frame"""
    MISSING = "missing"
    """absent from the frames"""
    UNTRACKED = "untracked"
    """present with the tracking-valid flag clear"""


class Axis(enum.StrEnum):
    Y_UP = "y_up"  # Motive's default
    Z_UP = "z_up"


def to_world(pos, axis: Axis, origin=(0.0, 0.0)) -> np.ndarray:
    """(x, y, z) [m, world: planar relative to O, z up] of a Motive position (X, Y, Z) [m]."""
    p = np.asarray(pos, dtype=float)
    if axis is Axis.Y_UP:
        w = np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)
    else:
        w = p.copy()
    w[..., 0] -= origin[0]
    w[..., 1] -= origin[1]
    return w


def body_x_axis(quat) -> np.ndarray:
    """The rigid body's local x axis in Motive coordinates, from (qx, qy, qz, qw)."""
    qx, qy, qz, qw = (float(q) for q in quat)
    return np.array([1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy + qz * qw),
                     2.0 * (qx * qz - qy * qw)])


def yaw_of(quat, axis: Axis, offset_rad: float = 0.0) -> float:
    """Heading [rad, world] of the body's x axis on the floor, plus `offset_rad`."""
    fwd = to_world(body_x_axis(quat), axis)
    return float(math.remainder(math.atan2(fwd[1], fwd[0]) + offset_rad, 2.0 * math.pi))


def yaw_quat(yaw: float, axis: Axis) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) in Motive coordinates of a level body with heading `yaw` [rad]: the
    inverse of `yaw_of` (used by the fake Motive)."""
    h = 0.5 * yaw
    if axis is Axis.Y_UP:  # world z is Motive +Y: a world yaw is a rotation about +Y
        return (0.0, math.sin(h), 0.0, math.cos(h))
    return (0.0, 0.0, math.sin(h), math.cos(h))


def from_world(pos_xyz, axis: Axis, origin=(0.0, 0.0)) -> tuple[float, float, float]:
    """Motive (X, Y, Z) of a world position (x, y, z): the inverse of `to_world`."""
    x, y, z = float(pos_xyz[0]) + origin[0], float(pos_xyz[1]) + origin[1], float(pos_xyz[2])
    if axis is Axis.Y_UP:
        return (x, z, -y)
    return (x, y, z)


@dataclass(frozen=True)
class Pose:
    """One vehicle's state estimate after a mocap frame."""

    pos: tuple[float, float]
    """[m, world]"""
    vel: tuple[float, float]
    """[m/s, world], from successive frames"""
    z: float
    """height [m]"""
    vz: float
    """climb rate [m/s]"""
    yaw: float
    """heading [rad]"""
    valid: bool
    """tracked in this frame (tracking-valid flag set, finite, present)"""
    t: float
    """Motive timestamp of the last valid sample [s]"""
    frame: int
    """frame number of the last valid sample"""


class BodyTracker:
    """Velocity estimate and validity of one rigid body across frames."""

    def __init__(self, alpha: float = 0.6, max_gap_s: float = 0.1) -> None:
        self.alpha = alpha
        self.max_gap_s = max_gap_s
        self.pose: Pose | None = None

    def update(self, t: float, frame: int, xyz, yaw: float, valid: bool) -> Pose:
        """Account one frame; `xyz` [m, world] and `yaw` [rad] as measured."""
        xyz = np.asarray(xyz, dtype=float)
        ok = valid and bool(np.all(np.isfinite(xyz))) and math.isfinite(yaw)
        prev = self.pose
        if not ok:
            return self.missing()
        vel, vz = (0.0, 0.0), 0.0
        dt = t - prev.t if prev is not None else 0.0
        if prev is not None and 0.0 < dt <= self.max_gap_s:
            raw = ((xyz[0] - prev.pos[0]) / dt, (xyz[1] - prev.pos[1]) / dt,
                   (xyz[2] - prev.z) / dt)
            # filter only across consecutive valid samples; after a dropout start afresh
            a = self.alpha if prev.valid else 1.0
            vel = (prev.vel[0] + a * (raw[0] - prev.vel[0]),
                   prev.vel[1] + a * (raw[1] - prev.vel[1]))
            vz = prev.vz + a * (raw[2] - prev.vz)
        self.pose = Pose((float(xyz[0]), float(xyz[1])), (float(vel[0]), float(vel[1])),
                         float(xyz[2]), float(vz), float(yaw), True, float(t), int(frame))
        return self.pose

    def missing(self) -> Pose | None:
        """The body is absent or not tracked in this frame: keep the pose, mark it invalid."""
        if self.pose is None:
            return None
        p = self.pose
        self.pose = Pose(p.pos, (0.0, 0.0), p.z, 0.0, p.yaw, False, p.t, p.frame)
        return self.pose


class BodyWatch:
    """Whether one rigid body has been frozen, missing or untracked for longer than `timeout_s`
    of mocap time, from the samples of successive frames.

    Real Motive noise never repeats a tracked body's position and orientation to the bit, so a
    repeated sample carries no news: it is not fresh (the station does not count it as a pose
    received, so the vehicle goes stale and to failsafe after the same timeout as a lost one).
    A body never seen yet is not watched (the station reports unknown rigid-body ids instead)."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.sample: tuple | None = None
        """(pos, quat) of the last tracked sample"""
        self.t_good: float | None = None
        """mocap time of the last fresh sample [s]"""
        self.fault: BodyFault | None = None
        """the fault reported ("start" sent, "end" not yet)"""

    def observe(self, t: float, rb) -> tuple[bool, list[tuple[BodyFault, str]]]:
        """The body's sample in the frame at mocap time `t` [s] (a `RigidBody`, or None when
        absent): (whether it is fresh, the (fault, "start" | "end") changes it brings)."""
        if rb is None:
            cond = BodyFault.MISSING
        elif not rb.valid:
            cond = BodyFault.UNTRACKED
        elif (rb.pos, rb.quat) == self.sample:
            cond = BodyFault.FROZEN
        else:
            cond = None
            self.sample = (rb.pos, rb.quat)
        out: list[tuple[BodyFault, str]] = []
        if cond is None:
            self.t_good = t
            if self.fault is not None:
                out.append((self.fault, "end"))
                self.fault = None
            return True, out
        if self.t_good is not None and t - self.t_good > self.timeout_s and \
                cond is not self.fault:
            if self.fault is not None:
                out.append((self.fault, "end"))
            self.fault = cond
            out.append((cond, "start"))
        return False, out

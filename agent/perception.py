"""Perception rules (A1) and (A2) of Section II, as a small pure state machine.

(A1) a guardian perceives the position and velocity of every body within rho_a; (A2) it learns a
body's identity (intruder or guardian) only once that body comes within rho_p < rho_a, and keeps
it while the body stays within rho_a. The pursuit phase starts when an identified intruder is
within rho_p and lasts while it stays within rho_a (lambda of eq. 13).

`update_identity` is elementwise and broadcasts, so the Monte Carlo engine applies it to
(trials x guardians x bodies) arrays; `perceive` applies the same rule to one guardian's view for
the agent process. The controller never sees a kind that these rules hide.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class Kind(enum.IntEnum):
    """What a body is. UNKNOWN is what the controller sees before (A2) reveals it."""

    UNKNOWN = -1
    GUARDIAN = 0
    INTRUDER = 1


class Phase(enum.IntEnum):
    """A guardian's phase, as its status and the world report it."""

    SWARMING = 0  # lambda = 0 in eq. (13)
    PURSUIT = 1  # lambda = 1 in eq. (13)
    LOST = 2  # the world stopped hearing from this agent (lockstep timeout)
    FAILSAFE = 3  # commands or mocap went stale: hold / land


_UNKNOWN = int(Kind.UNKNOWN)
_INTRUDER = int(Kind.INTRUDER)


def update_identity(
    dist: np.ndarray, known: np.ndarray, rho_p: float, rho_a: float
) -> np.ndarray:
    """Identity knowledge after one observation, (A2): known within rho_p, kept within rho_a.

    dist: distances from the guardian to each body [m]; known: whether each body's identity was
    known before. Returns the new `known` (same shape). A body beyond rho_a is forgotten.
    """
    dist = np.asarray(dist, dtype=float)
    return (dist <= rho_a) & (np.asarray(known, dtype=bool) | (dist <= rho_p))


def yielded(d_self: np.ndarray, d_team: np.ndarray, team: np.ndarray, self_id: np.ndarray,
            team_ids: np.ndarray) -> np.ndarray:
    """The "nearer" assignment rule: (..., K) True where some teammate this guardian perceives
    is nearer to intruder k than it is (on a tie, the lower id), so it leaves k to them.

    d_self: (..., K) its distances to the intruders; d_team: (..., M, K) each perceived body's
    distance to each intruder; team: (..., M) which of those bodies are teammates it perceives;
    self_id (...) and team_ids (..., M) break ties. Perception only: every input is a position
    within its sense range (A1), nothing is sent."""
    d_self = np.asarray(d_self, dtype=float)[..., None, :]
    ids = np.asarray(team_ids)[..., :, None] < np.asarray(self_id)[..., None, None]
    nearer = (d_team < d_self) | ((d_team == d_self) & ids)
    return np.any(nearer & np.asarray(team, dtype=bool)[..., :, None], axis=-2)


@dataclass(frozen=True)
class Percept:
    """What one guardian's controller is allowed to see at one tick."""

    ids: np.ndarray
    """(M,) body ids, sorted"""
    pos: np.ndarray
    """(M, 2) positions [m, world frame]"""
    vel: np.ndarray
    """(M, 2) velocities [m/s, world frame]"""
    kind: np.ndarray
    """(M,) Kind values; UNKNOWN unless (A2) has revealed the body"""
    known: frozenset[int]
    """ids whose identity is known after this tick (carried to the next tick)"""
    target: int | None
    """the intruder being pursued, if any (lambda = 1)"""


def perceive(
    self_id: int,
    self_pos: np.ndarray,
    ids: np.ndarray,
    kinds: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    known: frozenset[int],
    target: int | None,
    rho_p: float,
    rho_a: float,
    sense_range: float,
    assignment: str = "none",
) -> Percept:
    """Apply (A1) and (A2) to the bodies a guardian received for one tick.

    ids, kinds, pos, vel: every body the transport delivered (the true kinds, as the world or
    mocap labels them); `self_id` is excluded. Bodies farther than `sense_range` (rho_a, or
    rho_avoid where collision avoidance reaches farther) are not perceived at all. The target is
    kept while it stays within rho_a; otherwise the nearest identified intruder within rho_p
    becomes the target (pursuit starts at rho_p). With `assignment = "nearer"` an intruder
    that a perceived teammate is nearer to is not taken up (`yielded`); a pursuit under way is
    kept all the same. One guardian pursues one target at a time.
    """
    ids = np.asarray(ids, dtype=np.int64)
    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    vel = np.asarray(vel, dtype=float).reshape(-1, 2)
    kinds = np.asarray(kinds, dtype=np.int64)
    d = np.sqrt(np.sum((pos - np.asarray(self_pos, dtype=float)) ** 2, axis=-1))
    idx = np.flatnonzero((ids != self_id) & (d <= sense_range))
    idx = idx[np.argsort(ids[idx], kind="stable")]  # sorted by id: a fixed summation order
    ids_s, pos_s, vel_s, kinds_s, d_s = ids[idx], pos[idx], vel[idx], kinds[idx], d[idx]
    id_list = ids_s.tolist()
    was_known = np.array([i in known for i in id_list], dtype=bool)
    now_known = update_identity(d_s, was_known, rho_p, rho_a)
    shown = np.where(now_known, kinds_s, _UNKNOWN)
    new_known = frozenset(i for i, k in zip(id_list, now_known.tolist(), strict=True) if k)
    intruders = now_known & (kinds_s == _INTRUDER)
    if target is not None and target in new_known and np.any(intruders & (ids_s == target)):
        new_target = target
    else:
        open_ = intruders & (d_s <= rho_p)
        if assignment == "nearer" and np.any(open_):
            cand = np.flatnonzero(open_)
            team = kinds_s == int(Kind.GUARDIAN)
            diff = pos_s[:, None, :] - pos_s[None, cand, :]
            d_team = np.sqrt(np.sum(diff * diff, axis=-1))  # (M, C)
            open_[cand] &= ~yielded(d_s[cand], d_team, team, np.int64(self_id), ids_s)
        if np.any(open_):
            cand = np.flatnonzero(open_)
            new_target = int(ids_s[cand[np.argmin(d_s[cand])]])
        else:
            new_target = None
    return Percept(ids_s, pos_s, vel_s, shown.astype(np.int64), new_known, new_target)

"""One guardian's decision for one tick: perception (A1, A2) then the law of eq. (13).

Pure and deterministic: the same bodies, prior state and parameters give the same bits. The agent
process calls `decide` on what its range-limited subscriptions delivered; `mosquito verify`
calls it again on the inputs a recorded command names, and must get the same acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.config import Scenario
from agent.control import LawParams, guardian_accel
from agent.perception import Kind, Phase, perceive

_GUARDIAN = int(Kind.GUARDIAN)
_UNKNOWN = int(Kind.UNKNOWN)


@dataclass(frozen=True)
class Bodies:
    """Every body one agent received for one tick, merged from its pose cells."""

    ids: np.ndarray
    """(M,) int64"""
    kinds: np.ndarray
    """(M,) int64 true kinds (perception.Kind)"""
    pos: np.ndarray
    """(M, 2) [m]"""
    vel: np.ndarray
    """(M, 2) [m/s]"""

    @staticmethod
    def merge(cells: list) -> Bodies:
        """Concatenate `agent.messages.PoseCell` samples (any order; `perceive` sorts by id)."""
        if not cells:
            return Bodies(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                          np.zeros((0, 2)))
        return Bodies(
            np.concatenate([np.asarray(c.ids, dtype=np.int64) for c in cells]),
            np.concatenate([np.asarray(c.kinds, dtype=np.int64) for c in cells]),
            np.concatenate([c.positions for c in cells]),
            np.concatenate([c.velocities for c in cells]),
        )


@dataclass(frozen=True)
class MemoryState:
    """What a guardian carries from one tick to the next: (A2) identities and its target."""

    known: frozenset[int] = frozenset()
    target: int | None = None


@dataclass(frozen=True)
class Decision:
    acc: np.ndarray
    """(2,) commanded acceleration [m/s^2], eq. (13)"""
    phase: Phase
    state: MemoryState
    """memory after this tick"""
    hidden: int
    """bodies perceived whose identity (A2) withheld from the controller this tick"""
    own_pose_missing: bool = False


def fail_safe(state: MemoryState) -> Decision:
    """The decision of a guardian whose own pose is not tracked (mocap's valid flag False):
    zero acceleration, phase FAILSAFE, memory kept. The agent and `mosquito verify` both use it."""
    return Decision(np.zeros(2), Phase.FAILSAFE, state, 0)


def decide(
    gid: int, bodies: Bodies, state: MemoryState, scenario: Scenario, params: LawParams
) -> Decision:
    """Guardian `gid`'s command for one tick from the bodies it received."""
    me = np.flatnonzero(bodies.ids == gid)
    if me.size == 0:
        return Decision(np.zeros(2), Phase.FAILSAFE, state, 0, own_pose_missing=True)
    r = bodies.pos[me[0]]
    v = bodies.vel[me[0]]
    p = scenario.perception
    seen = perceive(gid, r, bodies.ids, bodies.kinds, bodies.pos, bodies.vel, state.known,
                    state.target, p.rho_p, p.rho_a, scenario.sense_range, p.assignment)
    pursuing = seen.target is not None
    if pursuing:
        k = int(np.flatnonzero(seen.ids == seen.target)[0])
        r_t, v_t = seen.pos[k], seen.vel[k]
    else:
        r_t, v_t = np.zeros(2), np.zeros(2)
    # eq. (14) is avoidance between guardians ("collisions between the pursuers", Section
    # III-D): a guardian knows its teammates' ids (they fly one swarm), so S_avoid holds the
    # perceived guardians and never the intruder, identified or not. This knowledge selects
    # S_avoid only; the phase switch still waits for (A2). See docs/architecture.md.
    teammates = {i for i, k in zip(bodies.ids.tolist(), bodies.kinds.tolist(), strict=True)
                 if k == _GUARDIAN}
    nb = np.array([i in teammates for i in seen.ids.tolist()], dtype=bool)
    acc = guardian_accel(r, v, 1.0 if pursuing else 0.0, r_t, v_t, seen.pos, seen.vel, nb,
                         params)
    hidden = int(np.count_nonzero(seen.kind == _UNKNOWN))
    phase = Phase.PURSUIT if pursuing else Phase.SWARMING
    return Decision(np.asarray(acc, dtype=float), phase, MemoryState(seen.known, seen.target),
                    hidden)

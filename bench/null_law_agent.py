"""A guardian process whose decision is the bare central force, eq. (9) (benchmark only).

Everything else is the real agent (`agent.node`): cell subscriptions, tick assembly, decoding,
provenance, commands and statuses. Instead of `agent.controller.decide` (perception (A1)/(A2)
and all of eq. (13)) it commands F_center alone, one vectorized call that keeps the swarm
around O as the real law does (so the world publishes as many cells). bench_lockstep.py runs it
to separate what the transport and the runtime cost from what perception and eq. (13) cost.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agent import node  # noqa: E402
from agent.control import central_force  # noqa: E402
from agent.controller import Decision  # noqa: E402
from agent.perception import Phase  # noqa: E402


def null_decide(gid, bodies, state, scenario, params) -> Decision:
    r = bodies.pos[np.flatnonzero(bodies.ids == gid)[0]]
    return Decision(central_force(r, params.k_center, params.u_center), Phase.SWARMING, state, 0)


if __name__ == "__main__":
    node.decide = null_decide
    from agent.__main__ import main

    sys.exit(main())

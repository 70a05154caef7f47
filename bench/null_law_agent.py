"""A guardian process whose control law is replaced by zero acceleration (benchmark only).

Everything else is the real agent (`agent.node`): cell subscriptions, tick assembly, decoding,
provenance, commands and statuses. bench_lockstep.py runs it to separate what the transport and
the runtime cost from what perception and eq. (13) (`agent.controller.decide`) cost.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agent import node  # noqa: E402
from agent.controller import Decision  # noqa: E402
from agent.perception import Phase  # noqa: E402


def null_decide(gid, bodies, state, scenario, params) -> Decision:
    return Decision(np.zeros(2), Phase.SWARMING, state, 0)


if __name__ == "__main__":
    node.decide = null_decide
    from agent.__main__ import main

    sys.exit(main())

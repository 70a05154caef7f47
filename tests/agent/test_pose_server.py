"""agent/pose_server.py: publishers of cells left empty go (a body flying away leaves none)."""

from __future__ import annotations

import numpy as np

from agent.keys import Keys
from agent.messages import PoseCell
from agent.pose_server import PoseServer
from agent.transport import make_config, open_session


def test_a_body_flying_away_leaves_no_publisher_per_cell_behind(swarm_name):
    s = open_session(make_config("peer"))  # no endpoints: a session of its own
    try:
        server = PoseServer(s, Keys(swarm_name), "world", history=8)
        home = PoseCell.build("world", 0, 0.0, (0, 0), [0], [0], np.zeros((1, 2)),
                                   np.zeros((1, 2)))
        for k in range(300):  # body 1 crosses a new cell every frame; body 0 stays home
            away = PoseCell.build("world", k, 0.0, (k + 1, 0), [1], [1],
                                       [[k + 1.5, 0.5]], [[50.0, 0.0]])
            server.publish(k, 0.02 * k, [home, away])
            assert len(server._pubs) <= 2 * 2 + 16 + 1
        assert (0, 0) in server._pubs and (300, 0) in server._pubs
        assert server.published["pose"] == 600
        server.close()
    finally:
        s.close()

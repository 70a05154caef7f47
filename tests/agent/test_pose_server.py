"""agent/pose_server.py: a body flying away costs no publisher churn, and every cell is heard."""

from __future__ import annotations

import threading

import numpy as np

from agent import pose_server
from agent.keys import Keys
from agent.messages import PoseCell, decode
from agent.pose_server import PoseServer
from agent.transport import make_config, open_session


def test_a_body_flying_away_never_undeclares_and_every_cell_is_delivered(swarm_name,
                                                                         monkeypatch):
    monkeypatch.setattr(pose_server, "MAX_PUBLISHERS", 16)
    keys = Keys(swarm_name)
    s = open_session(make_config("peer"))  # no endpoints: a session of its own
    got: list[tuple[str, int]] = []
    done = threading.Event()
    frames = 100

    def on_sample(sample):
        got.append((str(sample.key_expr), decode("pose", sample.payload.to_bytes()).tick))
        if len(got) == 2 * frames:
            done.set()

    try:
        sub = s.declare_subscriber(keys.pose_all(), on_sample)
        server = PoseServer(s, keys, "world", history=8)
        declared = []
        for k in range(frames):  # body 1 crosses a new cell every frame; body 0 stays home
            home = PoseCell.build("world", k, 0.0, (0, 0), [0], [0], np.zeros((1, 2)),
                                  np.zeros((1, 2)))
            away = PoseCell.build("world", k, 0.0, (k + 1, 0), [1], [1],
                                  [[k + 1.5, 0.5]], [[50.0, 0.0]])
            server.publish(k, 0.02 * k, [home, away])
            declared.append(dict(server._pubs))
        # publishers are kept (never undeclared) and capped; later cells go through put
        assert len(server._pubs) == 16
        for before, after in zip(declared, declared[1:], strict=False):
            assert all(after[c] is p for c, p in before.items())
        assert (0, 0) in server._pubs and (frames, 0) not in server._pubs
        assert done.wait(30), f"{len(got)} of {2 * frames} samples arrived"
        assert sorted(got) == sorted([(keys.pose(0, 0), k) for k in range(frames)]
                                     + [(keys.pose(k + 1, 0), k) for k in range(frames)])
        assert server.published["pose"] == 2 * frames
        server.close()
        sub.undeclare()
    finally:
        s.close()

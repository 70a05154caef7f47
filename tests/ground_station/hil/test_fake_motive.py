"""`mosquito fake-motive`: the NatNet server streaming a plant or a simulator run."""

from __future__ import annotations

from ground_station.hil.fake_motive import SimSource
from ground_station.natnet.client import NatNetClient
from ground_station.vehicles import MocapConfig, MocapTransport
from tests.support import wait_for


def test_fake_motive_command_streams_a_simulator_run(procs):
    """`mosquito fake-motive` without --ppm-port streams the world's own run of the scenario:
    the bytes decode to the world's positions, through Motive's Y-up axes and back."""
    import json

    import numpy as np

    from agent.config import load_scenario
    from ground_station.poses import Axis, to_world
    from simulator.model import WorldModel

    p = procs.start(["agent.cli", "fake-motive", "--vehicles", "testbed", "--scenario",
                     "testbed", "--seed", "4", "--unicast", "--command-port", "0", "--rate",
                     "50"], text=True)
    ready = json.loads(p.stdout.readline())
    assert ready["event"] == "ready" and ready["multicast"] is False
    cfg = MocapConfig(server="127.0.0.1", local="127.0.0.1", transport=MocapTransport.UNICAST,
                      command_port=ready["command_port"])
    frames = []
    client = NatNetClient(cfg, lambda f, t: frames.append(f))
    client.start()
    try:
        wait_for(lambda: len(frames) >= 3, 20, "frames from the fake-motive process")
    finally:
        client.stop()
    f = frames[0]
    sim = SimSource(load_scenario("testbed", {"seed": 4}), 4)
    for _ in range(f.frame):  # the frame carries the state after `frame` world ticks
        sim.step()
    assert client.version == (4, 1) and [b.id for b in f.rigid_bodies] == [1, 2, 3, 4, 5]
    got = np.array([to_world(b.pos, Axis.Y_UP)[:2] for b in f.rigid_bodies])
    assert np.allclose(got, sim.model.vehicles.pos, atol=1e-5)  # float32 on the wire
    assert np.allclose(WorldModel(load_scenario("testbed", {"seed": 4}), 4).vehicles.pos,
                       sim.model.vehicles.pos, atol=0.5)  # the world's formation, moving

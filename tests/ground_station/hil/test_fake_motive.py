"""`mosquito fake-motive`: the NatNet server streaming a plant or a simulator run."""

from __future__ import annotations

import pytest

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
                     "50", "--noise-m", "0"], text=True)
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


# ---- faults at the source ------------------------------------------------------------------

def _hil_plan(text: str):
    import tomllib

    from agent.config import load_scenario
    from agent.faults import plan_from_dict

    sc = load_scenario("testbed", {"swarm.n": 3, "timing.duration_s": 10.0})
    return plan_from_dict(tomllib.loads(text), sc, context="hil")


def _sample(k: int):
    from ground_station.natnet.parse import RigidBody

    return [RigidBody(rb, (0.01 * k, 1.0, -0.1 * rb), (0.0, 0.0, 0.0, 1.0), 0.0003, 1)
            for rb in (1, 2, 3)]


BODY_FAULTS = """
[[fault]]
kind = "freeze"
bodies = [0]
at_s = 1.0
until_s = 2.0

[[fault]]
kind = "body_missing"
bodies = [1]
at_s = 1.0
until_s = 2.0

[[fault]]
kind = "body_untracked"
bodies = [2]
at_s = 1.0
until_s = 2.0
"""


def test_body_faults_show_a_body_frozen_missing_or_untracked_until_their_end():
    from ground_station.hil.inject import SourceFaults

    lines = []
    sf = SourceFaults({0: 1, 1: 2, 2: 3}, lines.append)
    freeze, missing, untracked = _hil_plan(BODY_FAULTS).faults
    assert sf.bodies(_sample(9)) == _sample(9)  # nothing announced: the frame as it is
    for f in (freeze, missing, untracked):
        sf.on_fault(f, "start")
    assert sf.apply(10) == (None, [])
    for k in (10, 11, 12):
        got = {b.id: b for b in sf.bodies(_sample(k))}
        assert set(got) == {1, 3}  # body 2 (vehicle 1) absent
        assert got[1] == _sample(10)[0]  # vehicle 0's sample of the first faulted frame
        assert got[3].pos == _sample(k)[2].pos and not got[3].valid  # present, untracked
    for f in (freeze, missing, untracked):
        sf.on_fault(f, "end")
    sf.apply(13)
    assert sf.bodies(_sample(13)) == _sample(13)
    said = [(x["fault"], x["phase"], x["frame"]) for x in lines]
    assert said == [("freeze", "start", 10), ("body_missing", "start", 10),
                    ("body_untracked", "start", 10), ("freeze", "end", 13),
                    ("body_missing", "end", 13), ("body_untracked", "end", 13)]
    assert all(x["event"] == "fault" and x["mono"] > 0 for x in lines)
    sf.on_fault(freeze, "end")  # an end without its start: nothing
    assert sf.apply(14) == (None, []) and len(lines) == 6


def test_stream_faults_lose_the_frames_named_hold_bursts_and_restart():
    from ground_station.hil.inject import SourceFaults

    lines = []
    sf = SourceFaults({0: 1}, lines.append)
    lost, burst, restart = _hil_plan(
        '[[fault]]\nkind = "frames_lost"\nfraction = 0.5\nseed = 2\nat_s = 1.0\nuntil_s = 2.0\n'
        '[[fault]]\nkind = "frames_burst"\nburst = 4\nat_s = 3.0\nuntil_s = 4.0\n'
        '[[fault]]\nkind = "motive_restart"\nat_s = 5.0\ndown_s = 0.5\n').faults
    sf.on_fault(lost, "start")
    sf.apply(1)
    sent = [k for k in range(1, 41) if sf.release(k, bytes([k]))]
    assert sent == [k for k in range(1, 41) if not lost.loses_frame(k)]
    assert 10 < len(sent) < 30  # about half
    sf.on_fault(lost, "end")
    sf.apply(41)
    assert sf.release(41, b"x") == [b"x"]
    assert lines[-1]["lost_frames"] == [k for k in range(1, 41) if lost.loses_frame(k)]
    # a burst: frames held and released `burst` at once; its end releases what is held
    sf.on_fault(burst, "start")
    sf.apply(50)
    out = [sf.release(k, bytes([k])) for k in range(50, 60)]
    assert [len(x) for x in out] == [0, 0, 0, 4, 0, 0, 0, 4, 0, 0]
    assert out[3] == [bytes([k]) for k in range(50, 54)]
    sf.on_fault(burst, "end")
    assert sf.apply(60) == (None, [bytes([58]), bytes([59])])
    assert lines[-1]["bursts"] == [4, 4, 2]
    # a restart is handed to the frame loop, which performs it
    sf.on_fault(restart, "start")
    assert sf.apply(61) == (restart, [])


def test_motive_noise_never_repeats_and_a_down_motive_answers_nothing():
    import socket

    import numpy as np

    from ground_station.hil.fake_motive import FakeMotive, noisy
    from ground_station.natnet import pack
    from ground_station.natnet.parse import parse

    rng = np.random.default_rng(0)
    b = _sample(1)[0]
    a, c = noisy(b, rng, 1e-4), noisy(b, rng, 1e-4)
    assert a.pos != c.pos and a.quat != c.quat and noisy(b, rng, 0.0) is b
    assert np.allclose(a.pos, b.pos, atol=1e-3) and np.isclose(np.linalg.norm(a.quat), 1.0)
    server = FakeMotive(command_port=0, multicast=False)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(5.0)
    try:
        client.sendto(pack.connect_request(), ("127.0.0.1", server.command_port))
        assert parse(client.recv(65536), server.version).app_name.startswith("Motive")
        wait_for(lambda: server.clients, 10, "the client registered")
        server.go_down()
        assert not server.clients  # forgotten
        client.sendto(pack.connect_request(), ("127.0.0.1", server.command_port))
        wait_for(lambda: server.counts["requests_while_down"] == 1, 10, "the ignored request")
        server.come_up()
        client.sendto(pack.connect_request(), ("127.0.0.1", server.command_port))
        assert parse(client.recv(65536), server.version).app_name.startswith("Motive")
        assert server.counts["connects"] == 2 and server.counts["restarts"] == 1
    finally:
        client.close()
        server.close()


def test_the_fake_motive_process_follows_the_announcements(procs, swarm_name):
    """`fake-motive --swarm S --connect EP`: a body_missing from its "start" to its "end" and
    a restart (frame numbers from 1 again), as the station announces them on Zenoh."""
    import json
    import threading

    from agent.faults import Fault
    from agent.keys import Keys
    from agent.messages import Event, encode
    from agent.transport import make_config, open_session
    from ground_station.hil.runner import _free_udp_port as free_udp_port
    from tests.support import StreamLines, endpoint

    ep = endpoint()
    router = open_session(make_config("router", [], [ep]))
    data_port = free_udp_port()
    p = procs.start(["agent.cli", "fake-motive", "--vehicles", "testbed", "--scenario",
                     "testbed", "--multicast", "--command-port", "0", "--data-port",
                     str(data_port), "--rate", "50", "--swarm", swarm_name, "--connect", ep],
                    text=True)
    out = StreamLines(p.stdout, p)
    ready = json.loads(out.wait('"ready"'))
    assert ready["following"] is True
    cfg = MocapConfig(server="127.0.0.1", local="127.0.0.1", transport=MocapTransport.MULTICAST,
                      command_port=ready["command_port"], data_port=data_port)
    frames, lock = [], threading.Lock()

    def on_frame(f, t):
        with lock:
            frames.append(f)
    client = NatNetClient(cfg, on_frame)
    client.start()
    pub = router.declare_publisher(Keys(swarm_name).event("fault"))
    missing = Fault(index=0, kind="body_missing", start=0, end=50, bodies=(1,), at_s=0.0,
                    until_s=1.0)
    restart = Fault(index=1, kind="motive_restart", start=60, end=61, at_s=1.2, until_s=1.7,
                    down_s=0.5)

    def announce(f, phase):
        pub.put(encode(Event(kind="fault", tick=-1, t=0.0, src="gs",
                             data=f.event_data(phase))))

    def applied(index, phase):
        return next((json.loads(x) for x in out.lines if '"fault"' in x
                     and json.loads(x).get("index") == index
                     and json.loads(x).get("phase") == phase), None)

    try:
        wait_for(lambda: len(frames) >= 3, 20, "frames")
        wait_for(lambda: announce(missing, "start") or applied(0, "start"), 20,
                 "the body_missing applied")  # re-sent until the subscription is up
        k0 = applied(0, "start")["frame"]
        wait_for(lambda: frames[-1].frame > k0 + 5, 20, "frames without the body")
        announce(missing, "end")
        k1 = wait_for(lambda: applied(0, "end"), 20, "the end applied")["frame"]
        wait_for(lambda: frames[-1].frame > k1 + 5, 20, "frames with the body again")
        with lock:
            seen = [(f.frame, [b.id for b in f.rigid_bodies]) for f in frames]
        assert all(ids == [1, 3, 4, 5] for k, ids in seen if k0 <= k < k1)
        assert all(ids == [1, 2, 3, 4, 5] for k, ids in seen if k < k0 or k >= k1)
        announce(restart, "start")
        down = wait_for(lambda: applied(1, "start"), 20, "the restart")
        up = wait_for(lambda: applied(1, "end"), 20, "Motive back")
        assert 0.5 <= up["mono"] - down["mono"] < 1.5
        wait_for(lambda: frames[-1].frame < down["frame"], 20, "frame numbers starting over")
    finally:
        client.stop()
        router.close()
    with lock:
        after = [f for f in frames if f.frame < down["frame"] and f.timestamp < 1.0]
    assert after and after[0].frame <= 3 and after[0].timestamp == pytest.approx(
        after[0].frame / 50)


def test_a_transmitter_without_ppm_leaves_the_motors_off():
    """An Arduino unplugged or rebooting sends no PPM: after PPM_SILENCE_S its vehicle's
    channels are gone in the plant (motors off), and come back with the next datagram."""
    import json
    import socket
    import time

    from agent.config import load_scenario
    from ground_station.hil.fake_motive import PPM_SILENCE_S, _PpmInput
    from ground_station.hil.plant import Plant
    from ground_station.vehicles import load_vehicles

    sticks = [v.sticks for v in load_vehicles("testbed").vehicles]
    plant = Plant(load_scenario("testbed"), 1, sticks)
    inp = _PpmInput(0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        ch = [1500, 1500, 1500, 1500, 1500, 1500]
        tx.sendto(json.dumps({"vid": 2, "channels": ch}).encode(), ("127.0.0.1", inp.port))
        wait_for(lambda: inp.drain(plant) or plant.channels[2] == ch, 10, "the datagram")
        inp.drain(plant)
        assert plant.channels[2] == ch  # heard just now
        inp.heard[2] = time.monotonic() - PPM_SILENCE_S - 0.01  # as if silent since then
        inp.drain(plant)
        assert plant.channels[2] is None and inp.counts["ppm_silences"] == 1
        assert plant.channels[1] is None and 1 not in inp.heard  # never heard: nothing to do
    finally:
        tx.close()
        inp.sock.close()

"""The NatNet client against the fake Motive server, on loopback: unicast and multicast."""

from __future__ import annotations

import dataclasses
import socket
import struct
import threading

import pytest

from ground_station.hil.fake_motive import FakeMotive
from ground_station.natnet.client import NatNetClient
from ground_station.natnet.parse import RigidBody
from ground_station.vehicles import MocapConfig, MocapTransport
from tests.support import wait_for


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bodies(k: int):
    return [RigidBody(1, (0.01 * k, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0002, 1),
            RigidBody(2, (0.0, 1.0, -0.5), (0.0, 0.0, 0.0, 1.0), 0.0, 0 if k == 3 else 1)]


@pytest.mark.parametrize("transport,version", [("unicast", (4, 1)), ("unicast", (3, 1)),
                                               ("multicast", (4, 1)), ("multicast", (4, 0))])
def test_client_receives_frames(transport, version):
    multicast = transport == "multicast"
    data_port = free_udp_port()
    server = FakeMotive(version=version, command_port=0, multicast=multicast,
                        data_port=data_port)
    # the client assumes 4.1 until the server info says otherwise
    cfg = MocapConfig(server="127.0.0.1", local="127.0.0.1",
                      transport=MocapTransport(transport), command_port=server.command_port,
                      data_port=data_port, keepalive_s=0.05)
    frames, lock = [], threading.Lock()

    def on_frame(f, t_arrival):
        with lock:
            frames.append((f, t_arrival))

    client = NatNetClient(cfg, on_frame)
    try:
        client.start()
        wait_for(client.info_event.is_set, 10, "the server info")
        assert client.version == version
        assert client.server_info.clock_hz == server.clock_hz
        if not multicast:
            wait_for(lambda: server.clients, 10, "the unicast client registration")
        for k in range(1, 6):
            server.send(100 + k, 0.01 * k, bodies(k))
        wait_for(lambda: len(frames) >= 5, 10, "five frames")
        # a late duplicate, a truncated and an unknown packet: dropped and counted
        target = (cfg.multicast_group, data_port) if multicast else next(iter(server.clients))
        send = server.out if multicast else server.cmd
        send.sendto(b"\x07\x00\x40\x00" + bytes(10), target)
        send.sendto(struct.pack("<HH", 77, 0), target)
        server.send(102, 0.02, bodies(2))
        server.send(107, 0.07, bodies(7))
        wait_for(lambda: len(frames) >= 6, 10, "the frame after the bad ones")
        if not multicast:
            wait_for(lambda: server.counts["keepalives"] >= 2, 10, "keep-alives")
    finally:
        client.stop()
        server.close()
    got = [f.frame for f, _ in frames]
    assert got == [101, 102, 103, 104, 105, 107]
    f3 = frames[2][0]
    assert [b.valid for b in f3.rigid_bodies] == [True, False]
    assert f3.rigid_bodies[0].pos == pytest.approx((0.03, 1.0, 0.0))
    # the fake stamps 5 ms exposure-to-transmit, 3 ms of which in "Motive"
    assert f3.software_latency_s(server.clock_hz) == pytest.approx(0.003, abs=1e-6)
    assert f3.system_latency_s(server.clock_hz) == pytest.approx(0.005, abs=1e-6)
    c = client.counts
    assert c["dropped_truncated"] == 1 and c["dropped_unknown_id"] == 1
    assert c["frames_out_of_order"] == 1 and c["frames_missed"] == 1  # 106 never sent


def test_client_refuses_to_bind_a_bad_interface():
    from agent.errors import HardwareError

    cfg = dataclasses.replace(MocapConfig(), local="192.0.2.1", transport=MocapTransport.UNICAST)
    with pytest.raises(HardwareError, match="NatNet sockets"):
        NatNetClient(cfg, lambda f, t: None).start()

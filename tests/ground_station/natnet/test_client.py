"""The NatNet client against the fake Motive server, on loopback: unicast and multicast, the wait
for the server info (real NatNet 3.0 frames are not misread meanwhile), the version read from
the frames when no server info ever comes, and the reconnect after Motive restarts."""

from __future__ import annotations

import dataclasses
import io
import socket
import struct
import threading

import pytest

from ground_station.hil.fake_motive import FakeMotive
from ground_station.natnet import pack
from ground_station.natnet.client import NatNetClient
from ground_station.natnet.parse import NAT_CONNECT, RigidBody, parse
from ground_station.natnet.stream import FrameStream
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
    # the client asks for 4.1 and reads frames with the version the server info names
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
    assert got == [101, 102, 103, 104, 105, 102, 107]  # every frame that parses
    stream = FrameStream()  # the station's accounting: the late 102 dropped, 106 missed
    kept = [f.frame for f, t in frames if stream.accept(f.frame, f.timestamp, t / 1e9,
                                                        t / 1e9)[0] is not None]
    assert kept == [101, 102, 103, 104, 105, 107]
    assert stream.counts["frames_late"] == 1 and stream.counts["frames_missed"] == 1
    f3 = frames[2][0]
    assert [b.valid for b in f3.rigid_bodies] == [True, False]
    assert f3.rigid_bodies[0].pos == pytest.approx((0.03, 1.0, 0.0))
    # the fake stamps 5 ms exposure-to-transmit, 3 ms of which in "Motive"
    assert f3.software_latency_s(server.clock_hz) == pytest.approx(0.003, abs=1e-6)
    assert f3.system_latency_s(server.clock_hz) == pytest.approx(0.005, abs=1e-6)
    c = client.counts
    assert c["dropped_truncated"] == 1 and c["dropped_unknown_id"] == 1
    assert c["frames_before_info"] == 0 and c["dropped"] == 2


class SilentMotive:
    """A command port that hears NAT_CONNECT but answers only when told to: Motive's server
    info late, or never, while its frames stream by multicast."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.clients: set = set()
        self.answer = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            if getattr(parse(data, (4, 1)), "id", None) == NAT_CONNECT:
                self.clients.add(addr)
                if self.answer is not None:
                    self.sock.sendto(self.answer, addr)

    def close(self):
        self._stop.set()
        self._t.join(2)
        self.sock.close()


def stream_frames(server, stop, bodies_of=bodies):
    k = 0
    while not stop.wait(0.01):
        k += 1
        server.send(k, 0.01 * k, bodies_of(k))


@pytest.mark.parametrize("late_info", [True, False])
def test_natnet_3_frames_wait_for_the_server_info_or_are_read_by_their_layout(late_info):
    """Motive 2.x streams NatNet 3.0 by multicast. Until its server info arrives no frame is
    parsed (never misread as the 4.1 the client asks for: no "corrupt" drops); they are counted.
    If it never comes, after info_timeout_s the client says what to check in Motive and reads
    the frames by their layout."""
    data_port = free_udp_port()
    server = FakeMotive(version=(3, 0), command_port=0, multicast=True, data_port=data_port)
    silent = SilentMotive()
    log = io.StringIO()
    cfg = MocapConfig(server="127.0.0.1", local="127.0.0.1", transport=MocapTransport.MULTICAST,
                      command_port=silent.port, data_port=data_port,
                      info_timeout_s=30.0 if late_info else 0.5)
    frames, stop = [], threading.Event()
    client = NatNetClient(cfg, lambda f, t: frames.append(f), log=log)
    streamer = threading.Thread(target=stream_frames, args=(server, stop), daemon=True)
    try:
        client.start()
        streamer.start()
        wait_for(lambda: client.counts["frames_before_info"] >= 20, 20, "frames before info")
        wait_for(lambda: silent.clients, 10, "NAT_CONNECT")
        if late_info:
            assert frames == [] and client.version is None
            silent.answer = pack.server_info(server.info())
            wait_for(client.info_event.is_set, 10, "the late server info")
            assert client.version == (3, 0) and client.version_source == "server info"
        else:
            wait_for(lambda: client.version is not None, 20, "the version from the frames")
            assert client.version == (3, 1) and client.version_source == "frames"  # 3.x layout
            assert client.server_info is None
        wait_for(lambda: len(frames) >= 5, 10, "frames after the version is known")
    finally:
        stop.set()
        streamer.join(2)
        client.stop()
        server.close()
        silent.close()
    c = client.counts
    assert c["dropped"] == 0, dict(c)  # not one frame misread as corrupt
    f = frames[-1]
    assert [b.id for b in f.rigid_bodies] == [1, 2]
    assert f.rigid_bodies[0].pos == pytest.approx((0.01 * f.frame, 1.0, 0.0))
    text = log.getvalue()
    if late_info:
        assert text == ""
    else:
        assert "no server info from Motive at 127.0.0.1" in text
        assert "frames arrived meanwhile" in text and "Streaming pane" in text
        assert "detected from their layout" in text


def test_unicast_client_reconnects_after_motive_restarts():
    """A restarted Motive forgets its unicast clients: after SILENT_S without frames the client
    says so (a "silent" natnet_fault), asks again with NAT_CONNECT, and frames flow again."""
    server = FakeMotive(command_port=0, multicast=False)
    port = server.command_port
    cfg = MocapConfig(server="127.0.0.1", local="127.0.0.1", transport=MocapTransport.UNICAST,
                      command_port=port, keepalive_s=0.2)
    frames, events, log = [], [], io.StringIO()
    client = NatNetClient(cfg, lambda f, t: frames.append(f),
                          on_event=lambda kind, d: events.append((kind, d)), log=log)
    try:
        client.start()
        wait_for(lambda: server.clients, 10, "the registration")
        for k in range(1, 6):
            server.send(1000 + k, 10 + 0.01 * k, bodies(k))
        wait_for(lambda: len(frames) >= 5, 10, "frames before the restart")
        server.close()
        server = FakeMotive(command_port=port, multicast=False)  # no clients known
        wait_for(lambda: server.clients, 20, "the reconnect")
        for k in range(1, 6):
            server.send(k, 0.01 * k, bodies(k))
        wait_for(lambda: len(frames) >= 10, 10, "frames after the restart")
    finally:
        client.stop()
        server.close()
    assert [f.frame for f in frames] == [1001, 1002, 1003, 1004, 1005, 1, 2, 3, 4, 5]
    assert client.infos == 2 and client.info_changes == 0  # the same Motive, answering again
    assert [(k, d["fault"], d["phase"]) for k, d in events] == [
        ("natnet_fault", "silent", "start"), ("natnet_fault", "silent", "end")]
    assert "no frame from Motive" in log.getvalue()


def test_client_refuses_to_bind_a_bad_interface():
    from agent.errors import HardwareError

    cfg = dataclasses.replace(MocapConfig(), local="192.0.2.1", transport=MocapTransport.UNICAST)
    with pytest.raises(HardwareError, match="NatNet sockets"):
        NatNetClient(cfg, lambda f, t: None).start()

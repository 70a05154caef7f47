"""A recorded multi-process run seen through Foxglove: exported, and live over the WebSocket.

Real processes and real Zenoh: a router (this process), the recorder, four guardian agents,
the world (lockstep, `static` scenario: the intruder flies through guardian 0 with Gamma in R3,
so pursuit starts and the capture comes, Cor. 1), and the live viewer. During run A a plain
WebSocket client speaking foxglove.sdk.v1 subscribes to /scene and reads, and a second client
subscribes and never reads. Run B is the same seed through `mosquito run --record`, without any
viewer: its commands must be the same, bit for bit; its recording is the one exported.
"""

from __future__ import annotations

import base64
import json
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from agent.keys import Keys
from agent.messages import decode
from agent.transport import free_tcp_port, make_config, open_session, viewer_qos, viewer_zid
from logs.foxglove_export import export
from logs.reader import open_log
from simulator.viewer import viewer_command
from tests.logs.foxglove_runs import entity, meta_of, read_export, start_swarm, wait_token
from tests.support import ROOT, Procs, endpoint, unique_swarm

N, SEED, DURATION = 4, 1, 8.0


class Client:
    """A Foxglove WebSocket client (foxglove.sdk.v1) on its own thread.

    read=False: it subscribes, then never reads again (a 4 kB receive buffer and a queue of 2
    messages, so the server's side of the socket fills at once) until `close()`."""

    def __init__(self, port: int, topics: tuple[str, ...], read: bool = True) -> None:
        self.port = port
        self.channels: dict[str, dict] = {}
        self.received: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        self.subscribed = threading.Event()
        self.subprotocol: str | None = None
        self._sub_topic: dict[int, str] = {}
        self._want = set(topics)
        self._read = read
        self._closing = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _subscribe(self, ws) -> None:
        subs = []
        for n, topic in enumerate(sorted(self._want & set(self.channels))):
            sid = 100 + n
            if sid not in self._sub_topic:
                self._sub_topic[sid] = topic
                subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        if subs:
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _run(self) -> None:
        from websockets.sync.client import connect

        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", self.port))
        try:
            with connect(f"ws://127.0.0.1:{self.port}", sock=sock, max_queue=2,
                         subprotocols=["foxglove.sdk.v1"], open_timeout=20) as ws:
                self.subprotocol = ws.subprotocol
                while len(self._sub_topic) < len(self._want):  # until every topic is ours
                    msg = ws.recv(timeout=30)
                    if isinstance(msg, str):
                        m = json.loads(msg)
                        if m["op"] == "advertise":
                            self.channels.update({c["topic"]: c for c in m["channels"]})
                            self._subscribe(ws)
                self.subscribed.set()
                while not self._closing.is_set():
                    if not self._read:
                        self._closing.wait(1.0)  # subscribed, and never reads again
                        continue
                    try:
                        msg = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(msg, bytes) and msg[0] == 1:  # MessageData
                        sid, log_time = struct.unpack_from("<IQ", msg, 1)
                        self.received[self._sub_topic[sid]].append((log_time, msg[13:]))
        except Exception as exc:  # the server stops at the end of the run, or a failure
            self.error = exc

    def decoder(self, topic: str):
        c = self.channels[topic]
        return DecoderFactory().decoder_for("protobuf", Schema(
            id=1, name=c["schemaName"], encoding=c["schemaEncoding"],
            data=base64.b64decode(c["schema"])))

    def close(self) -> None:
        self._closing.set()
        self.thread.join(timeout=10)


def _run(tmp, name: str, with_viewer: bool) -> dict:
    ep = endpoint()
    swarm = unique_swarm(name)
    out = tmp / f"{name}.mcap"
    procs = Procs()
    port = free_tcp_port()
    # as the launcher hosts it: samples to the viewer with congestion control DROP
    router = open_session(make_config("router", listen=[ep],
                                      extra=viewer_qos([viewer_zid(swarm, port)])))
    result: dict = {"out": out, "swarm": swarm}
    clients: list[Client] = []
    try:
        def viewer() -> None:
            # --rate 200: scenes at about every tick, so the stuck client's socket fills
            v = procs.start([*viewer_command(swarm, [ep], port, scenario="static")[2:],
                             "--rate", "200"], stdout=None, stderr=None)
            wait_token(router, Keys(swarm).alive("viewer", 0), 30, "the viewer", v)
            reader = Client(port, ("/scene", "/events"))
            stuck = Client(port, ("/scene", "/tf", "/swarm"), read=False)
            clients.extend([reader, stuck])
            for c in clients:
                assert c.subscribed.wait(30), f"client did not subscribe ({c.error!r})"
            result["viewer"] = v

        world, rec = start_swarm(procs, router, ep, swarm, out, "static", N, SEED, DURATION,
                                 before_world=viewer if with_viewer else None)
        stdout, stderr = world.communicate(timeout=90)
        assert world.returncode == 0, stderr.decode()[-2000:]
        result["summary"] = json.loads(stdout.decode().strip().splitlines()[-1])
        if with_viewer:
            reader = clients[0]
            deadline = time.monotonic() + 10  # the last frames of the run reach the client
            while not reader.received["/events"] or not any(
                    b"run_end" in d for _, d in reader.received["/events"]):
                assert time.monotonic() < deadline, "run_end never reached the client"
                time.sleep(0.05)
            result["client"] = reader
            result["stuck_subprotocol"] = clients[1].subprotocol
    finally:
        for c in clients:
            c.close()
        procs.close()
        router.close()
    return result


def _launcher_run(tmp) -> dict:
    """Run B: `mosquito run ... --record PATH`, the way a user records a run."""
    out = tmp / "fxb.mcap"
    r = subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", "static",
                        "--agents", str(N), "--seed", str(SEED), "--duration", str(DURATION),
                        "--record", str(out), "--json"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return {"out": out, "summary": json.loads(r.stdout.strip().splitlines()[-1])}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("live")
    a = _run(tmp, "fxa", with_viewer=True)
    b = _launcher_run(tmp)
    return a, b


def _world_poses(path) -> dict[int, dict[int, tuple[float, float]]]:
    """tick -> body -> recorded position, from the recording."""
    out: dict[int, dict[int, tuple[float, float]]] = {}
    for topic, _, m in open_log(path).wire_messages(topics=["pose"]):
        cell = decode(topic, m.data)
        for i, (x, y) in zip(cell.ids, cell.positions.tolist(), strict=True):
            out.setdefault(cell.tick, {})[i] = (x, y)
    return out


def test_run_captures(runs):
    a, b = runs
    for r in (a, b):  # Cor. 1: Gamma in R3, the intruder through guardian 0
        assert r["summary"]["captured"] is True and r["summary"]["agents_lost"] == []
        assert r["summary"]["ticks"] == int(DURATION / 0.02)


def test_export_of_a_recorded_run(runs, tmp_path):
    _, a = runs  # recorded by `mosquito run --record`
    s = export(a["out"], tmp_path / "fox.mcap")
    poses = _world_poses(a["out"])
    assert s.frames == len(poses) >= a["summary"]["ticks"] and s.frames_incomplete == 0
    msgs, _, _ = read_export(tmp_path / "fox.mcap")
    pose_log_time = {}
    for topic, _, m in open_log(a["out"]).wire_messages(topics=["pose"]):
        t = decode(topic, m.data).tick
        pose_log_time[t] = max(pose_log_time.get(t, 0), m.log_time)
    first_pursuit = None
    for log_time, scene in msgs["/scene"]:
        tick = int(meta_of(entity(scene, "guardian/0"))["tick"])
        assert log_time == pose_log_time[tick]  # the same log time as the recorded poses
        for body, (x, y) in poses[tick].items():
            e = entity(scene, f"intruder/{body}" if body >= 1000 else f"guardian/{body}")
            assert e is not None, (tick, body)
            assert (e.spheres[0].pose.position.x, e.spheres[0].pose.position.y) == (x, y)
            if first_pursuit is None and meta_of(e)["phase"] == "pursuit":
                first_pursuit = (tick, body)
    events = [m for _, m in msgs["/events"]]
    starts = [m for m in events if m.message.startswith("pursuit_start")]
    captures = [m for m in events if m.message.startswith("capture")]
    assert starts and captures and "guardian=0" in captures[0].message
    # the phase turns to pursuit right after the world's pursuit_start tick
    assert first_pursuit is not None and first_pursuit[1] == 0
    start_t = float(starts[0].message.split("t=")[1].split(" ")[0])
    assert abs(first_pursuit[0] * 0.02 - start_t) <= 0.04 + 1e-9


def test_live_client_sees_the_worlds_poses(runs):
    a, _ = runs
    client = a["client"]
    assert client.subprotocol == "foxglove.sdk.v1"
    assert client.channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert client.channels["/scene"]["encoding"] == "protobuf"
    decode_scene = client.decoder("/scene")
    scenes = [decode_scene(data) for _, data in client.received["/scene"]]
    assert len(scenes) >= 5
    poses = _world_poses(a["out"])
    for scene in scenes:
        tick = int(meta_of(entity(scene, "guardian/0"))["tick"])
        for body, (x, y) in poses[tick].items():
            e = entity(scene, f"intruder/{body}" if body >= 1000 else f"guardian/{body}")
            assert (e.spheres[0].pose.position.x, e.spheres[0].pose.position.y) == (x, y)
    ticks = [int(meta_of(entity(s, "guardian/0"))["tick"]) for s in scenes]
    assert ticks == sorted(ticks) and ticks[-1] >= a["summary"]["ticks"] - 5
    logs = client.decoder("/events")
    texts = [logs(d).message for _, d in client.received["/events"]]
    assert any(t.startswith("capture") for t in texts)


def test_a_client_that_never_reads_changes_no_command(runs):
    a, b = runs
    assert a["stuck_subprotocol"] == "foxglove.sdk.v1"

    def commands(path):
        out = {}
        for topic, _args, m in open_log(path).wire_messages(topics=["cmd"]):
            c = decode(topic, m.data)
            out[(c.id, c.tick)] = (c.acc, c.phase, c.target, c.inputs, c.known_in, c.h_des)
        return out

    ca, cb = commands(a["out"]), commands(b["out"])
    assert len(ca) == N * a["summary"]["ticks"]
    assert ca == cb  # lockstep, same seed: the viewer and its clients changed nothing

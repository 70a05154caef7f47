"""The ground station in one process with real parts around it: a Zenoh router, the fake Motive
server on UDP, fake Arduinos on ptys. The test plays the guardians' side of the wire (it reads
poses and publishes commands), so every rule of the bridge can be checked exactly."""

from __future__ import annotations

import math
import threading
import time
import tomllib

import numpy as np
import pytest

from agent.cells import cell_of
from agent.config import load_scenario, with_overrides
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Clock, Command, Event, GsTelemetry, decode, encode
from agent.perception import Kind, Phase
from agent.transport import make_config, open_session
from ground_station import sticks
from ground_station.framing import FrameType
from ground_station.hil.fake_arduino import FakeArduino, PtyPort
from ground_station.hil.fake_motive import FakeMotive
from ground_station.natnet.parse import RigidBody
from ground_station.poses import Axis, from_world, to_world, yaw_quat
from ground_station.station import Station, StationOptions
from ground_station.vehicles import VEHICLES_DIR, vehicles_from_dict
from simulator.model import WorldModel
from tests.support import endpoint, wait_for

N = 3
SEED = 11
HOVER = [np.array([0.5, 0.2, 0.8]), np.array([-0.6, 0.4, 0.8]), np.array([0.1, -0.9, 0.8])]
YAW = [0.3, -1.0, 2.0]


class Plant:
    """Static hovering bodies streamed at 50 Hz; body 3 can be made untracked. Each height
    carries a +-1 um jitter, Motive's noise in miniature (a sample repeated to the bit is a
    frozen body to the station), which leaves the planar poses exact."""

    def __init__(self, motive: FakeMotive):
        self.motive = motive
        self.untracked: set[int] = set()
        self.frame = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.wait(0.02):
            self.frame += 1
            jitter = np.array([0.0, 0.0, 1e-6 * (-1) ** self.frame])
            bodies = [RigidBody(i + 1, from_world(HOVER[i] + jitter, Axis.Y_UP),
                                yaw_quat(YAW[i], Axis.Y_UP), 0.0002,
                                0 if i + 1 in self.untracked else 1) for i in range(N)]
            self.motive.send(self.frame, self.frame * 0.02, bodies)

    def stop(self):
        self._stop.set()
        self._t.join(2)


def loopback_vehicles(motive, ports) -> dict:
    """The testbed vehicles file on loopback: the fake Motive, one pty per vehicle. Timeouts are
    3x the lab's: this process runs the plant, the boards and the station at once, on a loaded
    machine, and a 100 ms stall must not read as a lost body."""
    data = tomllib.loads((VEHICLES_DIR / "testbed.toml").read_text())
    data["mocap"].update(server="127.0.0.1", local="127.0.0.1", transport="unicast",
                         command_port=motive.command_port, velocity_filter=1.0, timeout_s=0.3)
    data["serial"].update(command_timeout_s=0.75)
    data["vehicle"] = [{"id": i, "rigid_body": i + 1, "serial": port.name}
                       for i, port in enumerate(ports)]
    return data


@pytest.fixture
def rig(swarm_name):
    motive = FakeMotive(command_port=0, multicast=False)
    boards, ports, frames, threads = [], [], [], []
    for _ in range(N):
        port = PtyPort()
        got: list = []
        board = FakeArduino(port, on_frame=got.append)
        t = threading.Thread(target=board.run, daemon=True)
        t.start()
        boards.append(board)
        ports.append(port)
        frames.append(got)
        threads.append(t)
    vcfg = vehicles_from_dict(loopback_vehicles(motive, ports))
    scenario = with_overrides(load_scenario("testbed"), {"swarm.n": N, "seed": SEED})
    ep = endpoint()
    router = open_session(make_config("router", [], [ep]))
    client = open_session(make_config("client", [ep]))
    keys = Keys(swarm_name)
    station = Station(router, keys, scenario, vcfg,
                      StationOptions(seed=SEED, duration_s=3.0, wait_agents=False))
    plant = Plant(motive)
    yield dict(station=station, client=client, keys=keys, frames=frames, boards=boards,
               plant=plant, scenario=scenario, vcfg=vcfg)
    plant.stop()
    station.close()
    for b, t, p in zip(boards, threads, ports, strict=True):
        b.stop()
        t.join(2)
        p.close()
    motive.close()
    client.close()
    router.close()


def test_station_bridges_mocap_commands_and_failsafe(rig):
    st, client, keys = rig["station"], rig["client"], rig["keys"]
    scenario, frames, plant = rig["scenario"], rig["frames"], rig["plant"]
    poses: dict[int, dict] = {}
    clocks: list[Clock] = []
    events: list[Event] = []
    tele: list[GsTelemetry] = []

    def on_pose(s):
        pc = decode("pose", s.payload.to_bytes())
        assert str(s.key_expr) == keys.pose(*pc.cell)
        poses.setdefault(pc.tick, {})[pc.cell] = pc

    subs = [client.declare_subscriber(keys.pose_all(), on_pose),
            client.declare_subscriber(keys.clock(),
                                      lambda s: clocks.append(decode("clock",
                                                                     s.payload.to_bytes()))),
            client.declare_subscriber(keys.event_all(),
                                      lambda s: events.append(decode("event",
                                                                     s.payload.to_bytes()))),
            client.declare_subscriber(keys.gs_all(),
                                      lambda s: tele.append(decode("gs", s.payload.to_bytes())))]
    pubs = {i: client.declare_publisher(keys.cmd(i)) for i in range(N)}
    st.open()
    runner = threading.Thread(target=st.run, daemon=True)
    runner.start()

    def command(gid, acc, tick):
        cmd = Command(id=gid, tick=tick, t=0.0, acc=acc, phase=int(Phase.SWARMING),
                      target=None, inputs=(), known_in=(), target_in=None, param_seq=0,
                      h_des=None)
        pubs[gid].put(encode(cmd))

    # takeoff is immediate (the bodies already hover at z_des), then the mission starts
    wait_for(lambda: any(e.kind == "run_start" for e in events), 20, "run_start")
    start = next(e for e in events if e.kind == "run_start")
    # the virtual intruder: the simulator's draws for this seed (aim = origin)
    world = WorldModel(scenario, SEED)
    assert np.allclose(start.data["intruder_r0"], world.intruder_r0)
    assert np.allclose(start.data["intruder_v"], world.intruder_v)

    # drive vehicle 0 for a while with a = (1, 0); vehicles 1, 2 get zero commands
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        tick = clocks[-1].tick
        command(0, (1.0, 0.0), tick)
        command(1, (0.0, 0.0), tick)
        command(2, (0.0, 0.0), tick)
        time.sleep(0.02)
    ch0 = [f for f in frames[0] if f.type == FrameType.CHANNELS][-1].words
    cfg = rig["vcfg"].vehicles[0].sticks
    expect = sticks.mix(cfg, np.array([1.0, 0.0]), YAW[0], 0.8, 0.0, sticks.AltState(), 0.0)
    assert ch0[1:] == expect.channels[1:]  # AILE, ELEV, RUDD, aux: exactly the stick mapping
    assert abs(ch0[0] - expect.channels[0]) <= 5  # throttle: hover + a small integral term

    # poses: per cell, exactly the world's layout; one clock per frame listing the cells
    clock = clocks[-2]  # a complete frame of the mission (the latest may still be arriving)
    tick = clock.tick
    wait_for(lambda: set(poses.get(tick, {})) >= set(clock.cells), 5, "that frame's cells")
    cells = poses[tick]
    assert set(clock.cells) == set(cells) and clock.src == "gs"
    bodies = {i: (pc, k) for pc in cells.values() for k, i in enumerate(pc.ids)}
    assert set(bodies) == {0, 1, 2, INTRUDER_ID}
    for i in range(N):
        pc, k = bodies[i]
        assert pc.src == "gs" and pc.kinds[k] == Kind.GUARDIAN and pc.valid[k]
        assert np.allclose(pc.positions[k], HOVER[i][:2], atol=1e-6)
        assert np.allclose(pc.velocities[k], 0.0, atol=1e-6)
        assert pc.cell == cell_of(HOVER[i][:2], scenario.cell_size)
    pc, k = bodies[INTRUDER_ID]
    t_mission = pc.t - start.data["t0"]
    assert pc.kinds[k] == Kind.INTRUDER
    assert np.allclose(pc.positions[k], world.intruder_r0 + world.intruder_v * t_mission)

    # no command yet at the mission's start: every vehicle began in the host failsafe
    first = [e.data for e in events if e.kind == "failsafe" and e.data["on"]]
    assert {d["vid"] for d in first if d["reason"] == "command"} == {0, 1, 2}
    n_before = len(events)
    # vehicle 1's agent falls silent: failsafe sticks after command_timeout_s (0.75 s here)
    plant.untracked.add(3)  # and vehicle 2's rigid body loses tracking
    fs1 = sticks.failsafe_channels(rig["vcfg"].vehicles[1].sticks)
    t_end = time.monotonic() + 1.5
    while time.monotonic() < t_end:
        command(0, (0.0, 0.5), clocks[-1].tick)
        command(2, (0.0, 0.0), clocks[-1].tick)
        time.sleep(0.02)
    fails = [{k: e.data[k] for k in ("vid", "on", "reason")} for e in events[n_before:]
             if e.kind == "failsafe" and e.data["on"]]
    assert all(e.data["mission_t"] == pytest.approx(e.t - start.data["t0"])
               for e in events[n_before:])
    assert {"vid": 1, "on": True, "reason": "command"} in fails
    assert {"vid": 2, "on": True, "reason": "mocap"} in fails
    assert not any(d["vid"] == 0 for d in fails), fails
    assert [f for f in frames[1] if f.type == FrameType.CHANNELS][-1].words == fs1
    fs2 = sticks.failsafe_channels(rig["vcfg"].vehicles[2].sticks)
    assert [f for f in frames[2] if f.type == FrameType.CHANNELS][-1].words == fs2
    clock = clocks[-2]  # a frame whose cells have all arrived (the last one may be arriving)
    wait_for(lambda: set(poses.get(clock.tick, {})) >= set(clock.cells), 5, "its cells")
    untracked = [(pc, k) for pc in poses[clock.tick].values() for k, i in enumerate(pc.ids)
                 if i == 2]
    assert untracked and not untracked[0][0].valid[untracked[0][1]]  # marked, not dropped

    # the mission ends after 3 s: run_end with the referee's summary
    wait_for(lambda: any(e.kind == "run_end" for e in events), 10, "run_end")
    end = next(e for e in events if e.kind == "run_end").data
    assert end["reason"] == "mission_end" and end["captured"] is False
    assert end["latency"]["n"] > 20 and end["latency"]["p50_ms"] > 0
    topics = {t.topic for t in tele}
    assert {"natnet", "serial", "arduino"} <= topics
    cmd_tele = [t for t in tele if t.topic == "serial" and t.data["why"] == "command"]
    assert cmd_tele and all(t.data["latency_ms"] > 0 for t in cmd_tele[-5:])
    assert bytes.fromhex(cmd_tele[-1].data["bytes"])[:2] == b"\xa5\x5a"
    nat = next(t for t in tele if t.topic == "natnet" and t.vid == 0)
    assert nat.data["rigid_body"] == 1 and math.isclose(nat.data["yaw"], YAW[0], abs_tol=1e-6)
    st.stop()
    runner.join(5)
    for s in subs:
        s.undeclare()
    assert st.drops.total == 0
    assert to_world(from_world(HOVER[0], Axis.Y_UP), Axis.Y_UP)[2] == pytest.approx(0.8)


"""The ground station under faults, in one process with real parts around it: a Zenoh router,
the fake Motive on UDP (unicast), fake Arduinos on ptys; the test plays the guardians (zero
commands for every vehicle) and reads everything the station publishes.

- a drill (`--faults`, the station injects): a body frozen, missing, untracked; a serial link
  unplugged; an Arduino reset (a pty has no DTR: nothing done, said so); NatNet frames lost and
  in a burst. Each fault announced as `event/fault`, each detected as its event, the faulted
  vehicle alone in failsafe, the others flying on, everything back after;
- Motive restarting mid-mission (frame numbers and timestamps from 1): one server_restart, the
  ticks and the mocap time on the wire monotonic, poses flowing again; with one vehicle, and no
  intruder (no referee);
- rigid bodies the vehicles file expects that Motive does not stream: said, with the ids.
"""

from __future__ import annotations

import argparse
import io
import os
import threading
import time
import tomllib

import numpy as np
import pytest

from agent.config import with_overrides
from agent.faults import GROUND_STATION, plan_from_dict
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Command, decode, encode
from agent.perception import Phase
from agent.transport import make_config, open_session
from ground_station import framing, sticks
from ground_station.framing import FrameType, StatusFlag
from ground_station.hil.fake_arduino import FakeArduino, PtyPort
from ground_station.hil.fake_motive import FakeMotive
from ground_station.launch import flight_scenario
from ground_station.natnet.parse import RigidBody
from ground_station.poses import Axis, from_world, yaw_quat
from ground_station.station import Station, StationOptions
from ground_station.vehicles import VEHICLES_DIR, vehicles_from_dict
from tests.support import endpoint, wait_for

SEED = 5
HOVER = [np.array([0.5, 0.2, 0.8]), np.array([-0.6, 0.4, 0.8]), np.array([0.1, -0.9, 0.8])]
TIMEOUT_S = 0.3
"""mocap.timeout_s here: 3x the lab's (this process runs plant, boards and station at once on a
loaded machine, and a 100 ms stall must not read as a lost body)"""


class Log(io.StringIO):
    """The station's log, readable while it writes."""

    def __init__(self):
        super().__init__()
        self.lock = threading.Lock()

    def write(self, s):
        with self.lock:
            return super().write(s)

    def text(self) -> str:
        with self.lock:
            return self.getvalue()


class Rig:
    """Station + fake Motive streaming `streamed` rigid bodies at 50 Hz + one fake Arduino per
    vehicle + a client session playing the guardians."""

    def __init__(self, swarm, n=3, streamed=None, faults=(), duration=3.0, intruder=True,
                 commands=True, land_timeout_s=0.5):
        self.n = n
        self.streamed = streamed or [i + 1 for i in range(n)]
        self.motive = FakeMotive(command_port=0, multicast=False)
        self.port_no = self.motive.command_port
        self.ports = [PtyPort() for _ in range(n)]
        self.frames = [[] for _ in range(n)]
        self.frame_rx = [[] for _ in range(n)]
        """monotonic arrival time of each frame at each board"""
        self.boards = [FakeArduino(p, on_frame=lambda f, i=i: self._board_frame(i, f))
                       for i, p in enumerate(self.ports)]
        self.board_threads = [threading.Thread(target=b.run, daemon=True) for b in self.boards]
        for t in self.board_threads:
            t.start()
        data = tomllib.loads((VEHICLES_DIR / "testbed.toml").read_text())
        data["mocap"].update(server="127.0.0.1", local="127.0.0.1", transport="unicast",
                             command_port=self.port_no, velocity_filter=1.0,
                             timeout_s=TIMEOUT_S)
        data["serial"].update(command_timeout_s=0.75)
        data["flight"].update(land_timeout_s=land_timeout_s)
        data["vehicle"] = [{"id": i, "rigid_body": i + 1, "serial": self.ports[i].name}
                           for i in range(n)]
        self.vcfg = vehicles_from_dict(data)
        self.log = Log()
        args = argparse.Namespace(scenario="testbed", seed=SEED, set=[], vehicles="rig",
                                  duration=duration)
        self.scenario = flight_scenario(args, self.vcfg)  # swarm.n from the vehicles file
        plan = plan_from_dict({"fault": list(faults)}, with_overrides(
            self.scenario, {"timing.duration_s": duration}), GROUND_STATION) if faults else None
        ep = endpoint()
        self.router = open_session(make_config("router", [], [ep]))
        self.client = open_session(make_config("client", [ep]))
        self.keys = Keys(swarm)
        self.station = Station(self.router, self.keys, self.scenario, self.vcfg, StationOptions(
            seed=SEED, duration_s=duration, wait_agents=False, intruder=intruder,
            faults=plan), log=self.log)
        self.events, self.event_rx, self.clocks, self.clock_rx, self.poses = [], [], [], [], []
        self.subs = [
            self.client.declare_subscriber(self.keys.event_all(), self._event),
            self.client.declare_subscriber(self.keys.clock(), self._clock),
            self.client.declare_subscriber(self.keys.pose_all(), lambda s: self.poses.append(
                decode("pose", s.payload.to_bytes())))]
        self.pubs = {i: self.client.declare_publisher(self.keys.cmd(i)) for i in range(n)}
        self._stop = threading.Event()
        self.frame_no, self.t0_frame, self.down = 0, 0, False
        self.threads = [threading.Thread(target=self._stream, daemon=True)]
        if commands:
            self.threads.append(threading.Thread(target=self._command, daemon=True))

    def _board_frame(self, i, f):
        self.frames[i].append(f)
        self.frame_rx[i].append(time.monotonic())

    def _event(self, s):
        self.events.append(decode("event", s.payload.to_bytes()))
        self.event_rx.append(time.monotonic())

    def _clock(self, s):
        self.clocks.append(decode("clock", s.payload.to_bytes()))
        self.clock_rx.append(time.monotonic())

    def start(self, run=True):
        """Open the station and stream; `run`: fly it on a thread (else the caller runs it)."""
        self.station.open()
        if run:
            self.runner = threading.Thread(target=self.station.run, daemon=True)
            self.runner.start()
        for t in self.threads:
            t.start()

    def _stream(self):
        rng = np.random.default_rng(SEED)
        while not self._stop.wait(0.02):
            if self.down:
                continue
            self.frame_no += 1
            bodies = []
            for k, rb in enumerate(self.streamed):
                xyz = HOVER[k % 3] + rng.normal(0.0, 1e-4, 3)  # Motive's noise
                bodies.append(RigidBody(rb, from_world(xyz, Axis.Y_UP),
                                        yaw_quat(0.1 * k, Axis.Y_UP), 0.0002, 1))
            self.motive.send(self.frame_no, self.frame_no * 0.02, bodies)

    def _command(self):
        while not self._stop.wait(0.02):
            for gid, pub in self.pubs.items():
                pub.put(encode(Command(id=gid, tick=self.frame_no, t=0.0, acc=(0.0, 0.0),
                                       phase=int(Phase.SWARMING), target=None, inputs=(),
                                       known_in=(), target_in=None, param_seq=0, h_des=None)))

    def restart_motive(self, down_s: float):
        """Motive stops, comes back on the same port knowing no client, numbering from 1."""
        self.down = True
        time.sleep(down_s)  # the outage itself (what is being simulated), not a readiness wait
        self.motive.close()
        self.motive = FakeMotive(command_port=self.port_no, multicast=False)
        self.frame_no = 0
        self.down = False

    def of(self, kind, **match):
        return [e for e in list(self.events) if e.kind == kind and
                all(e.data.get(k) == v for k, v in match.items())]

    def seen_at(self, event) -> float:
        """When this test received `event` [s, monotonic]."""
        return next(t for e, t in zip(list(self.events), list(self.event_rx), strict=False)
                    if e is event)

    def commanded(self, vid, t0, t1) -> int:
        """Channels frames other than the failsafe values vehicle `vid` got in [t0, t1]."""
        fs = self.failsafe(vid)
        return sum(1 for f, t in zip(list(self.frames[vid]), list(self.frame_rx[vid]),
                                     strict=False)
                   if t0 <= t <= t1 and f.type == FrameType.CHANNELS and tuple(f.words) != fs)

    def last_channels(self, vid):
        return next(f.words for f in reversed(list(self.frames[vid]))
                    if f.type == FrameType.CHANNELS)

    def failsafe(self, vid):
        return sticks.failsafe_channels(self.vcfg.vehicles[vid].sticks)

    def close(self):
        self._stop.set()
        for t in self.threads:
            if t.is_alive():
                t.join(2)
        self.station.stop()
        if hasattr(self, "runner"):
            self.runner.join(5)
        self.station.close()
        for b, t, p in zip(self.boards, self.board_threads, self.ports, strict=True):
            b.stop()
            t.join(2)
            p.close()
        self.motive.close()
        for s in self.subs:
            s.undeclare()
        self.client.close()
        self.router.close()


@pytest.fixture
def make_rig(swarm_name):
    rigs = []

    def make(**kw):
        rigs.append(Rig(swarm_name, **kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


DRILL = [
    {"kind": "freeze", "bodies": [0], "at_s": 0.5, "until_s": 1.1},
    {"kind": "body_missing", "bodies": [1], "at_s": 1.3, "until_s": 1.9},
    {"kind": "body_untracked", "bodies": [2], "at_s": 2.1, "until_s": 2.7},
    {"kind": "serial_unplug", "vehicles": [0], "at_s": 2.9, "until_s": 3.5},
    {"kind": "arduino_reset", "vehicles": [1], "at_s": 3.0},
    {"kind": "frames_lost", "fraction": 1.0, "at_s": 3.7, "until_s": 4.0},
    {"kind": "frames_burst", "burst": 5, "at_s": 4.2, "until_s": 4.6},
]
BODY = {0: "frozen", 1: "missing", 2: "untracked"}


def test_a_drill_on_the_ground_station(make_rig):
    rig = make_rig(faults=DRILL, duration=5.0)
    rig.start()
    for vid, kind in BODY.items():
        # the fault detected, the vehicle in failsafe sticks, the others flying on
        wait_for(lambda vid=vid, kind=kind: rig.of("mocap_fault", vid=vid, fault=kind,
                                                   phase="start"), 20, f"{kind} detected")
        wait_for(lambda vid=vid: rig.last_channels(vid) == rig.failsafe(vid), 5,
                 f"vehicle {vid}'s failsafe sticks")
        wait_for(lambda vid=vid, kind=kind: rig.of("mocap_fault", vid=vid, fault=kind,
                                                   phase="end"), 10, f"{kind} over")
        wait_for(lambda vid=vid: rig.last_channels(vid) != rig.failsafe(vid), 5,
                 f"vehicle {vid} commanded again")
        t0 = rig.seen_at(rig.of("mocap_fault", vid=vid, fault=kind, phase="start")[0])
        t1 = rig.seen_at(rig.of("mocap_fault", vid=vid, fault=kind, phase="end")[0])
        assert rig.commanded(vid, t0 + 0.1, t1 - 0.1) == 0  # failsafe sticks only, meanwhile
        for other in set(range(3)) - {vid}:  # at 50 Hz, whatever a stall takes of it
            assert rig.commanded(other, t0, t1) >= 5, (vid, other)
    wait_for(lambda: rig.of("run_end"), 20, "the mission's end")
    wait_for(lambda: not rig.runner.is_alive(), 20, "the landing")
    ev = rig.events
    # the schedule announced as the world announces it: every start and end, in time order
    sched = [(e.data["index"], e.data["phase"]) for e in ev if e.kind == "fault"]
    assert sched == [(0, "start"), (0, "end"), (1, "start"), (1, "end"), (2, "start"),
                     (2, "end"), (3, "start"), (4, "start"), (3, "end"), (5, "start"),
                     (5, "end"), (6, "start"), (6, "end")]
    for e in (e for e in ev if e.kind == "fault"):
        d, f = e.data, DRILL[e.data["index"]]
        assert d["fault"] == f["kind"] and d["t"] == (f["at_s"] if d["phase"] == "start"
                                                      else f["until_s"])
        assert d["mission_t"] >= d["t"] - 0.05  # announced when due, not before
    # failsafe: on (mocap) near each body fault's start, off again after its end
    for vid, kind in BODY.items():
        mine = [e for e in ev if e.kind == "failsafe" and e.data["vid"] == vid
                and e.data["reason"] == "mocap"]
        start = rig.of("mocap_fault", vid=vid, fault=kind, phase="start")[0]
        end = rig.of("mocap_fault", vid=vid, fault=kind, phase="end")[0]
        assert any(e.data["on"] and abs(e.t - start.t) < 1.0 for e in mine), (vid, start.t)
        assert any(not e.data["on"] and e.t >= end.t for e in mine), (vid, end.t)
    # the unplugged link: reported, held in failsafe "serial" while down (the Arduino's own
    # failsafe flies it), reopened, failsafe values and arming restored
    assert [e.data["fault"] for e in ev if e.kind == "serial_fault" and e.data["vid"] == 0][:2] \
        == ["unplugged", "replugged"]
    assert [e.data["on"] for e in ev if e.kind == "failsafe" and e.data["vid"] == 0
            and e.data["reason"] == "serial"] == [True, False]
    cfg0 = [k for k, f in enumerate(rig.frames[0]) if f.type == FrameType.CONFIG]
    assert len(cfg0) >= 2  # at start, and again after the replug
    assert any(f.type == FrameType.ARM and f.words[0] == 1 for f in rig.frames[0][cfg0[-1]:])
    assert "has no DTR line (a pty or socket): nothing done" in rig.log.text()
    # the stream's faults
    lost = [e.data for e in ev if e.kind == "natnet_fault" and e.data["fault"] == "frames_lost"]
    assert lost and 5 <= sum(d["count"] for d in lost) <= 25  # 0.3 s of 50 Hz frames
    bursts = [e.data for e in ev if e.kind == "natnet_fault" and e.data["fault"] == "burst"]
    assert any(d["count"] >= 5 for d in bursts), bursts
    # mocap time on the wire: monotonic through it all
    ts = [c.t for c in rig.clocks]
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
    s = rig.station.summary()
    assert s["faults_injected"]["frames_lost"] == sum(d["count"] for d in lost)
    assert s["faults_injected"]["freeze"] > 0


def test_motive_restart_mid_mission_with_one_vehicle_and_no_intruder(make_rig):
    rig = make_rig(n=1, duration=4.0, intruder=False)
    assert rig.scenario.swarm.n == 1  # the testbed's 5, from the vehicles file's one vehicle
    rig.start()
    wait_for(lambda: rig.of("run_start"), 20, "the mission")
    wait_for(lambda: len(rig.clocks) > 20, 10, "frames")
    rig.restart_motive(0.8)
    wait_for(lambda: rig.of("natnet_fault", fault="server_restart"), 20, "the restart seen")
    n_clocks = len(rig.clocks)
    wait_for(lambda: len(rig.clocks) > n_clocks + 20, 10, "frames after the restart")
    wait_for(lambda: not rig.runner.is_alive(), 30, "the landing")
    ev = rig.events
    assert len(rig.of("natnet_fault", fault="server_restart")) == 1
    assert rig.of("natnet_fault", fault="silent", phase="start")
    ticks, ts = [c.tick for c in rig.clocks], [c.t for c in rig.clocks]
    assert all(b > a for a, b in zip(ticks, ticks[1:], strict=False))  # ticks monotonic
    assert all(b > a for a, b in zip(ts, ts[1:], strict=False))  # and mocap time
    gap = max(b - a for a, b in zip(ts, ts[1:], strict=False))
    assert 0.8 <= gap < 5.0  # the outage is in the mocap time: continuous, not restarted
    silent = rig.of("natnet_fault", fault="silent", phase="start")[0]
    after = [e.data["on"] for e in ev if e.kind == "failsafe" and e.data["reason"] == "mocap"
             and e.t >= silent.t - 1.0]
    assert after[:2] == [True, False]  # the outage failsafes it, and it recovers
    # no intruder: no referee at all
    start, end = rig.of("run_start")[0].data, rig.of("run_end")[0].data
    assert start["intruder"] is False and "intruder_r0" not in start
    assert "closest_approach_m" not in end and "captured" not in end
    assert end["mean_speed_mps"] >= 0.0 and "max_radius_m" in end
    assert not rig.of("encounter") and not rig.of("capture")
    assert all(INTRUDER_ID not in pc.ids for pc in rig.poses)
    assert "has swarm.n = 5; flying the vehicles file's 1 guardian(s)" not in rig.log.text()


def test_rigid_bodies_motive_does_not_stream_are_named(make_rig):
    rig = make_rig(streamed=[1, 2, 7])
    rig.start()
    wait_for(lambda: rig.of("mocap_ids"), 20, "the mocap_ids event")
    d = rig.of("mocap_ids")[0].data
    assert d == {"streaming": [1, 2, 7], "expected": [1, 2, 3], "never_seen": [3],
                 "mission_t": None}
    text = rig.log.text()
    assert "Motive streams rigid bodies [1, 2, 7] but the vehicles file expects [1, 2, 3]: " \
           "[3] never seen" in text
    wait_for(lambda: "waiting: vehicles not tracked [2]" in rig.log.text(), 20,
             "the waiting line")


def test_an_arduino_that_stops_reading_stalls_nothing_and_a_reset_is_undone(make_rig):
    rig = make_rig(n=2, duration=30.0)
    rig.start()
    wait_for(lambda: rig.of("run_start"), 20, "the mission")
    # vehicle 1's Arduino reboots mid-flight: its boot status (sequence 0, READY, disarmed)
    n1 = len(rig.frames[1])
    rig.ports[1].write(framing.encode_status(0, StatusFlag.READY | StatusFlag.FAILSAFE, 0))
    wait_for(lambda: rig.of("serial_fault", vid=1, fault="arduino_reset"), 10, "the reset")
    wait_for(lambda: any(f.type == FrameType.ARM and f.words[0] == 1
                         for f in rig.frames[1][n1:]), 10, "vehicle 1 re-armed")
    assert any(f.type == FrameType.CONFIG and tuple(f.words) == rig.failsafe(1)
               for f in rig.frames[1][n1:])  # its failsafe values sent again first
    # vehicle 0's Arduino stops reading (its pty stays open) and its buffer is full (filled
    # here at once, rather than by 50 frames a second for a minute)
    rig.boards[0].stop()
    rig.board_threads[0].join(2)
    fd = os.open(rig.ports[0].name, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)
    try:
        while True:
            os.write(fd, bytes(4096))
    except BlockingIOError:
        pass
    finally:
        os.close(fd)
    wait_for(lambda: rig.of("serial_fault", vid=0, fault="busy"), 30, "vehicle 0 busy")
    t, n_clocks = time.monotonic(), len(rig.clocks)
    wait_for(lambda: len(rig.clocks) > n_clocks + 25, 20,
             "poses flowing while vehicle 0 does not read")
    wait_for(lambda: rig.commanded(1, t, time.monotonic()) > 25, 20,
             "vehicle 1 commanded while vehicle 0 does not read")
    assert rig.station.c["serial_busy"] > 0

"""The ground station: mocap in -> poses on Zenoh; commands from Zenoh -> sticks -> serial out.

Threads: NatNet receive (`natnet.client`: each frame, after the drill's injected faults
(`drill.Drill`) and the stream's accounting (`natnet.stream.FrameStream`: lost, bursts, Motive
restarts), its rigid bodies -> planar poses watched for frozen, missing and untracked bodies
(`poses.BodyWatch`), plus the virtual intruders during the mission, published by
`agent.pose_server.PoseServer` exactly as the world publishes them), the Zenoh command callback
(a guardian's Command -> `sticks.mix` -> its Arduino's channels frame at once), one thread per
serial link (status frames, reconnecting: `serial_link.py`), the main loop (the flight's
phases, the drill's fault schedule, the watchdog: failsafe sticks for a stale command or pose,
else the last sticks repeated) and telemetry (`telemetry.py`). No serial write waits on its
port, so no vehicle's lock is held for long and one dead link stalls nothing else. Signal
handlers only count (`interrupt`): the main loop lands on the first and stops on the second.
The Station holds the flight's `flight.FlightSequencer` and is its `FlightHost`. Times on the
wire are mocap time, seconds since the first frame, continuous across Motive restarts. The
whole story: docs/hardware.md.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from agent.cells import cells_of
from agent.config import Scenario
from agent.errors import ConfigError, HardwareError
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Command, DropCounter, PoseCell
from agent.perception import Kind, Phase
from agent.pose_server import PoseServer
from ground_station import sticks
from ground_station.drill import Drill
from ground_station.flight import FlightPhase, FlightSequencer
from ground_station.natnet.client import NatNetClient
from ground_station.natnet.parse import FrameOfData
from ground_station.natnet.stream import Accepted, FrameStream
from ground_station.poses import BodyFault, BodyTracker, BodyWatch, Pose, to_world, yaw_of
from ground_station.serial_link import LinkBusy, LinkDown, SerialLink
from ground_station.telemetry import Telemetry, latency_stats
from ground_station.vehicles import VehiclesConfig, VehicleSpec


@dataclass(frozen=True)
class StationOptions:
    seed: int = 0
    intruder: bool = True
    duration_s: float | None = None
    """mission length [s]; None: the scenario's timing.duration_s"""
    takeoff: bool = True
    """take off and hover before the mission; False: vehicles are already flying"""
    takeoff_timeout_s: float = 30.0
    wait_agents: bool = True
    bypass_agents: bool = False
    """bench baseline: no agents; each frame commands zero acceleration through the same path"""
    faults: Any = None
    """the drill's `agent.faults.FaultPlan` (its ground kinds), or None"""
    faults_at_source: bool = False
    """the fakes inject the faults (HIL): announce the schedule only"""


IDS_AFTER_S = 2.0
"""rigid bodies the vehicles file expects but Motive does not stream: said after this long [s]"""
REPORT_EVERY_S = 30.0
"""... and again this rarely, as the waiting line [s]"""


class Vehicle:
    """One vehicle's runtime state (guarded by `lock`)."""

    def __init__(self, spec: VehicleSpec, link: SerialLink, alpha: float, max_gap: float,
                 timeout_s: float):
        self.spec, self.link = spec, link
        self.cfg = spec.sticks
        self.tracker = BodyTracker(alpha, max_gap)
        self.watch = BodyWatch(timeout_s)
        self.pose_rx = -math.inf
        """monotonic time of the last valid pose"""
        self.alt = sticks.AltState()
        self.alt_t: float | None = None
        self.cmd: Command | None = None
        self.cmd_rx = -math.inf
        self.last_write = -math.inf
        self.last_channels = sticks.failsafe_channels(self.cfg)
        self.failsafe: str | None = "start"
        self.hold: np.ndarray | None = None
        self.lock = threading.Lock()

    @property
    def pose(self) -> Pose | None:
        return self.tracker.pose


class Station:
    """The ground station on one Zenoh session; its `flight` sequences the phases (the Station
    is its `flight.FlightHost`)."""

    def __init__(self, session: zenoh.Session, keys: Keys, scenario: Scenario,
                 vehicles: VehiclesConfig, opts: StationOptions, log=None) -> None:
        import sys

        ids = sorted(v.id for v in vehicles.vehicles)
        if ids != list(range(scenario.swarm.n)):
            raise ConfigError(
                f"the vehicles file flies guardians {ids} but scenario {scenario.name!r} has "
                f"swarm.n = {scenario.swarm.n} (ids 0..{scenario.swarm.n - 1}): list one "
                "[[vehicle]] per guardian, or set swarm.n")
        self.session, self.keys, self.scenario, self.vcfg, self.opts = (
            session, keys, scenario, vehicles, opts)
        self.log = log or sys.stderr
        self.n = scenario.swarm.n
        self.vehicles: dict[int, Vehicle] = {}
        self.by_rb = vehicles.by_rigid_body()
        self.c: Counter[str] = Counter()
        self.drops = DropCounter()
        self.arrivals: OrderedDict[int, int] = OrderedDict()
        self.latencies_ns: list[int] = []
        self.t_now = 0.0
        """mocap time of the latest frame [s since the first]"""
        self.t_now_mono = time.monotonic()
        """monotonic time of the latest frame [s]"""
        self.stream = FrameStream()
        self.drill = Drill(opts.faults, {v.id: v.rigid_body for v in vehicles.vehicles},
                           opts.faults_at_source, self.event,
                           lambda vid: self.vehicles[vid].link, self.log) \
            if opts.faults else None
        """the `--faults` drill, or None"""
        self._infos = (0, 0)
        self.rb_seen: set[int] = set()
        """rigid-body ids Motive has streamed"""
        self.rb_last: tuple[int, ...] = ()
        """rigid-body ids of the latest frame"""
        self._t_start = time.monotonic()
        self._t_first_frame: float | None = None
        """monotonic time of the first frame [s]"""
        self._reported: dict[str, float] = {}
        self.agents_alive: set[int] = set()
        self.flight = FlightSequencer(
            self, self.vehicles, lambda: self.t_now, scenario, vehicles.flight, seed=opts.seed,
            intruder=opts.intruder, duration_s=opts.duration_s or scenario.timing.duration_s,
            takeoff=opts.takeoff, takeoff_timeout_s=opts.takeoff_timeout_s,
            wait_agents=opts.wait_agents and not opts.bypass_agents, log=self.log)
        self.server = PoseServer(session, keys, "gs")
        self.tele = Telemetry(session, keys, lambda: (self.wire_time(), self.flight.t0),
                              self.log)
        self._stop = threading.Event()
        self._interrupts = 0
        self.mocap: NatNetClient | None = None
        self._subs: list = []
        self._token = None
        self._status_seen: dict[int, tuple] = {}

    # ---- start-up -------------------------------------------------------------------------------
    def open(self) -> None:
        """Open every serial link (waiting for READY), configure failsafe values, start mocap,
        subscribe to commands and agents, announce `alive/gs/0`."""
        s, m = self.vcfg.serial, self.vcfg.mocap
        for spec in sorted(self.vcfg.vehicles, key=lambda v: v.id):
            link = SerialLink(spec.serial, s.baud, spec.id, on_status=self._on_status,
                              on_fault=self._on_serial_fault)
            link.open(s.ready_timeout_s)
            link.config(sticks.failsafe_channels(spec.sticks))
            self.vehicles[spec.id] = Vehicle(spec, link, m.velocity_filter,
                                             max(0.1, 4 * m.timeout_s), m.timeout_s)
            print(f"ground-station: vehicle {spec.id} ({spec.name or spec.serial}) ready on "
                  f"{spec.serial}", file=self.log, flush=True)
        self._subs.append(self.session.declare_subscriber(
            self.keys.cmd_all(), zenoh.handlers.Callback(self._on_cmd, indirect=False)))
        self._subs.append(self.session.liveliness().declare_subscriber(
            self.keys.alive_role("agent"),
            zenoh.handlers.Callback(self._on_alive, indirect=False), history=True))
        self.mocap = NatNetClient(m, self._on_natnet, on_event=self.tele.event, log=self.log)
        self.mocap.start()
        self._token = self.session.liveliness().declare_token(self.keys.alive("gs", 0))

    # ---- Zenoh callbacks ------------------------------------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            gid = int(str(sample.key_expr).rsplit("/", 1)[1])
        except ValueError:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self.agents_alive.add(gid)
        else:
            self.agents_alive.discard(gid)

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        cmd = self.drops.decode_or_count("cmd", sample.payload.to_bytes())
        if cmd is None:
            return
        v = self.vehicles.get(cmd.id)
        if v is None or str(sample.key_expr) != self.keys.cmd(cmd.id):
            self.drops.count("wrong_id", "cmd", f"command of {cmd.id} on {sample.key_expr}")
            return
        with v.lock:
            v.cmd, v.cmd_rx = cmd, time.monotonic()
        if self.flight.phase is FlightPhase.MISSION and not self.opts.bypass_agents:
            self._command(v, cmd)

    def _on_status(self, vid: int, f, now: float) -> None:
        """Arduino status frames: telemetry when the flags or the drop count change, and for
        every 50th acknowledgement (one per frame would double the telemetry)."""
        key = (int(f.flags), f.arduino_drops)
        k = self._status_seen.get(vid, (None, 0))
        self._status_seen[vid] = (key, k[1] + 1)
        if key != k[0] or k[1] % 50 == 0:
            self.tele.tele("arduino", vid, -1, {
                "seq": f.seq, "flags": int(f.flags), "failsafe": bool(f.flags & 1),
                "armed": bool(f.flags & 2), "drops": f.arduino_drops,
                "rtt_ms": self.vehicles[vid].link.counts.rtt_ms_last
                if vid in self.vehicles else None})

    def _on_serial_fault(self, vid: int, fault: str, data: dict) -> None:
        """A link's fault (its own thread): an Event; the link restores itself."""
        self.c[f"serial_{fault}"] += 1
        self.tele.event("serial_fault", {"vid": vid, "fault": fault, **data})

    # ---- the command path -----------------------------------------------------------------------
    def send(self, v: Vehicle, channels, why: str, frame: int, tele: bool = True
              ) -> tuple[int, bytes, int] | None:
        """Write a channels frame (v.lock held): (seq, bytes, perf_counter_ns after the write).
        With `tele`, queue its "serial" telemetry (the command path queues its own)."""
        try:
            seq, raw, t_write = v.link.channels(channels)
        except LinkDown:  # reconnecting: its "unplugged" event said so
            self.c["serial_skipped_down"] += 1
            return None
        except LinkBusy as exc:  # the Arduino does not read: never wait for it
            self.c["serial_busy"] += 1
            if self._due(f"busy{v.spec.id}", 5.0):
                self.tele.event("serial_fault", {"vid": v.spec.id, "fault": "busy",
                                                 "error": str(exc)})
            return None
        except HardwareError as exc:
            self.c["serial_errors"] += 1
            self.tele.event("serial_error", {"vid": v.spec.id, "error": str(exc)})
            return None
        v.last_write, v.last_channels = time.monotonic(), tuple(channels)
        if tele:
            self.tele.serial(v.spec.id, frame, seq, raw, channels, why)
        return seq, raw, t_write

    def set_failsafe(self, v: Vehicle, reason: str | None) -> None:
        """(v.lock held) Enter or leave the host failsafe; an Event on every change."""
        if reason == v.failsafe:
            return
        was, v.failsafe = v.failsafe, reason
        self.c["failsafe_events"] += 1
        self.tele.event("failsafe", {"vid": v.spec.id, "on": reason is not None,
                                     "reason": reason or was})

    def fresh_pose(self, v: Vehicle, now: float) -> Pose | None:
        """v's pose if valid and younger than `mocap.timeout_s` at monotonic time `now`."""
        p = v.pose
        if p is None or not p.valid or now - v.pose_rx > self.vcfg.mocap.timeout_s:
            return None
        return p

    def _command(self, v: Vehicle, cmd: Command) -> None:
        now = time.monotonic()
        with v.lock:
            if not v.link.up:  # the watchdog holds it in failsafe "serial" until it is back
                return
            pose = self.fresh_pose(v, now)
            if pose is None:
                self.set_failsafe(v, "mocap")
                self.send(v, sticks.failsafe_channels(v.cfg), "failsafe:mocap", cmd.tick)
                return
            self.set_failsafe(v, None)
            dt = max(0.0, pose.t - v.alt_t) if v.alt_t is not None else 0.0
            st = sticks.mix(v.cfg, np.asarray(cmd.acc), pose.yaw, pose.z, pose.vz, v.alt, dt)
            v.alt, v.alt_t = st.alt, pose.t
            arrival = self.arrivals.get(cmd.tick)
            sent = self.send(v, st.channels, "command", cmd.tick, tele=False)
        if sent is None:
            return
        seq, raw, t_write = sent
        lat = None
        if arrival is not None:
            lat = t_write - arrival
            self.latencies_ns.append(lat)
            if len(self.latencies_ns) > 200_000:
                del self.latencies_ns[:100_000]
        self.tele.serial(v.spec.id, cmd.tick, seq, raw, st.channels, "command",
                         (cmd.acc, st.roll, st.pitch, lat))

    # ---- mocap frames ---------------------------------------------------------------------------
    def wire_time(self, now: float | None = None) -> float:
        """Mocap time at monotonic time `now` [s]: the latest frame's, plus the time since it
        (so it runs on while no frame comes); 0 before the first frame."""
        if not self.c["frames"]:
            return 0.0
        return self.t_now + ((time.monotonic() if now is None else now) - self.t_now_mono)

    def mission_time(self, now: float) -> float | None:
        """Mission time at monotonic time `now` [s] (None before the mission)."""
        t0 = self.flight.t0
        return None if t0 is None else self.wire_time(now) - t0

    def _on_natnet(self, frame: FrameOfData, t_arrival: int) -> None:
        """A frame from the client: the drill's faults, the stream's accounting, then poses."""
        now = time.monotonic()
        rx = self.mocap.rx_s if self.mocap else time.time()
        infos = (self.mocap.infos, self.mocap.info_changes) if self.mocap else (0, 0)
        new_info, changed = infos[0] != self._infos[0], infos[1] != self._infos[1]
        self._infos = infos
        frames = [(frame, False)]
        if self.drill is not None:
            live = self.flight.phase is FlightPhase.MISSION
            frames = self.drill.frames(frame, self.mission_time(now) if live else None)
        released_at = time.time()  # frames a burst held back: received now, all at once
        for f, released in frames:
            acc, faults = self.stream.accept(f.frame, f.timestamp, released_at if released
                                             else rx, now, new_info, changed)
            new_info = changed = False
            for d in faults:
                self.tele.event("natnet_fault", d)
            if acc is None:
                continue
            if acc.restart:
                self.arrivals.clear()  # keyed by tick: the new numbering starts over
                print(f"ground-station: Motive restarted (frame {faults[-1]['motive_frame']} "
                      f"after {faults[-1]['last_motive_frame']}): ticks continue at "
                      f"{acc.tick}, mocap time at {acc.t:.3f} s", file=self.log, flush=True)
            self._on_frame(f, t_arrival, acc, now)

    def _on_frame(self, frame: FrameOfData, t_arrival: int, acc: Accepted, now: float) -> None:
        tick, t = acc.tick, acc.t
        self.arrivals[tick] = t_arrival
        while len(self.arrivals) > 512:
            self.arrivals.popitem(last=False)
        self.t_now, self.t_now_mono = t, now
        if self._t_first_frame is None:
            self._t_first_frame = now
        m = self.vcfg.mocap
        seen = {}
        for rb in frame.rigid_bodies:
            spec = self.by_rb.get(rb.id)
            if spec is not None:
                seen[spec.id] = rb
        self.rb_last = tuple(sorted(rb.id for rb in frame.rigid_bodies))
        self.rb_seen.update(self.rb_last)
        ids, kinds, pos, vel, valid = [], [], [], [], []
        for gid, v in self.vehicles.items():
            rb = seen.get(gid)
            with v.lock:
                pose = self._track(v, rb, t, tick, now, m)
            if pose is None:
                continue
            ids.append(gid)
            kinds.append(int(Kind.GUARDIAN))
            pos.append(pose.pos)
            vel.append(pose.vel)
            valid.append(pose.valid)
        flight = self.flight
        phase, t0, referee = flight.phase, flight.t0, flight.referee
        mission_t = t - t0 if t0 is not None else None
        if phase is FlightPhase.MISSION and referee is not None:
            r_t, v_t = referee.intruders(mission_t)
            for j, iid in enumerate(referee.ids):
                ids.append(int(iid))
                kinds.append(int(Kind.INTRUDER))
                pos.append(tuple(r_t[j]))
                vel.append(tuple(v_t[j]))
                valid.append(True)
        self._publish_poses(tick, t, ids, kinds, pos, vel, valid)
        self.c["frames"] += 1
        if phase is FlightPhase.MISSION and self.opts.bypass_agents:
            for gid, v in self.vehicles.items():
                self._command(v, _zero_command(gid, tick, t))
        else:
            flight.hold_frame(phase, t, tick, now)
        if phase is FlightPhase.MISSION:
            self._referee(referee, mission_t, tick)
        info = self.mocap.server_info if self.mocap else None
        lat = frame.software_latency_s(info.clock_hz if info else 0)
        for gid, v in self.vehicles.items():
            p = v.pose
            if p is not None:
                self.tele.tele("natnet", gid, tick, {
                    "t": t, "pos": list(p.pos), "vel": list(p.vel), "z": p.z, "yaw": p.yaw,
                    "valid": p.valid, "rigid_body": v.spec.rigid_body,
                    "motive_frame": frame.frame,
                    "motive_latency_ms": None if lat is None else lat * 1e3})

    def _track(self, v: Vehicle, rb, t: float, tick: int, now: float, m) -> Pose | None:
        """(v.lock held) v's rigid body in this frame (or None) -> its pose; the body watch's
        changes become `mocap_fault` events. A repeated sample is no news: the pose is kept
        but not refreshed, so the vehicle goes stale after mocap.timeout_s like a lost one."""
        fresh, changes = v.watch.observe(t, rb)
        if fresh:
            xyz = to_world(rb.pos, m.axis, m.origin)
            yaw = yaw_of(rb.quat, m.axis, math.radians(v.spec.yaw_offset_deg))
            pose = v.tracker.update(t, tick, xyz, yaw, rb.valid)
            if pose.valid:
                v.pose_rx = now
        elif rb is not None and rb.valid and v.watch.fault is not BodyFault.FROZEN:
            pose = v.tracker.pose
        else:
            pose = v.tracker.missing()
        for fault, phase in changes:
            self.c[f"mocap_{fault.value}_{phase}"] += 1
            self.tele.event("mocap_fault", {"vid": v.spec.id, "rigid_body": v.spec.rigid_body,
                                            "fault": fault.value, "phase": phase,
                                            "frame": tick, "t": t})
        return pose

    def _publish_poses(self, tick, t, ids, kinds, pos, vel, valid) -> None:
        if not ids:
            return
        pos_a = np.asarray(pos, dtype=float).reshape(-1, 2)
        vel_a = np.asarray(vel, dtype=float).reshape(-1, 2)
        cells = cells_of(pos_a, self.scenario.cell_size)
        ids_a, kinds_a, valid_a = np.asarray(ids), np.asarray(kinds), np.asarray(valid)
        out = []
        for cx, cy in sorted({(int(a), int(b)) for a, b in cells}):
            idx = np.flatnonzero((cells[:, 0] == cx) & (cells[:, 1] == cy))
            idx = idx[np.argsort(ids_a[idx])]
            out.append(PoseCell.build("gs", tick, t, (cx, cy), ids_a[idx], kinds_a[idx],
                                      pos_a[idx], vel_a[idx], valid_a[idx]))
        live = [int(i) for i, ok in zip(ids, valid, strict=True) if ok and i < INTRUDER_ID]
        self.server.publish(tick, t, out, live)

    def _referee(self, ref, t: float, frame: int) -> None:
        """The swarm's statistics, and with intruders their referee (encounters, captures)."""
        pos = np.zeros((self.n, 2))
        vel = np.zeros((self.n, 2))
        valid = np.zeros(self.n, dtype=bool)
        k = ref.k if ref is not None else 0
        chasing = np.zeros((self.n, k), dtype=bool)  # [i, j]: i targets INTRUDER_ID + j
        for gid, v in self.vehicles.items():
            p, cmd = v.pose, v.cmd
            if p is not None:
                pos[gid], vel[gid], valid[gid] = p.pos, p.vel, p.valid
            if cmd is not None and cmd.phase == Phase.PURSUIT and cmd.target is not None \
                    and 0 <= cmd.target - INTRUDER_ID < k:
                chasing[gid, cmd.target - INTRUDER_ID] = True
        if ref is not None:
            for ev in ref.update(t, pos, vel, valid, chasing):
                self.tele.event(ev.kind, dict(ev.data, frame=frame))
        pursued = ref.pursued.any(axis=1) if ref is not None else np.zeros(self.n, dtype=bool)
        self.flight.stats.update(t, pos, vel, valid, pursued)

    # ---- what the flight sequencer drives -------------------------------------------------------
    def arm_all(self, armed: bool) -> None:
        """Arm or disarm every vehicle's Arduino (a serial error is counted)."""
        for v in self.vehicles.values():
            with v.lock:
                try:
                    v.link.arm(armed)
                except HardwareError:
                    self.c["serial_errors"] += 1

    def event(self, kind: str, data: dict) -> None:
        self.tele.event(kind, data)

    def land(self, reason: str) -> None:
        """End the mission (run_end stops the agents) and descend."""
        self.flight.land(reason)

    # ---- the loop -------------------------------------------------------------------------------
    def _watchdog(self, now: float) -> None:
        ph = self.flight.phase
        period = 1.0 / self.vcfg.serial.keepalive_hz
        for v in self.vehicles.values():
            with v.lock:
                if ph in (FlightPhase.WAITING, FlightPhase.DONE):
                    if now - v.last_write >= period:
                        self.send(v, sticks.failsafe_channels(v.cfg), ph.value, -1)
                    continue
                if not v.link.up:  # unplugged: only the Arduino's own failsafe, if powered
                    self.set_failsafe(v, "serial")
                    continue
                pose_ok = self.fresh_pose(v, now) is not None
                cmd_ok = now - v.cmd_rx <= self.vcfg.serial.command_timeout_s
                reason = None if pose_ok else "mocap"
                if ph is FlightPhase.MISSION and not self.opts.bypass_agents and not cmd_ok:
                    reason = reason or "command"
                if reason is not None:
                    self.set_failsafe(v, reason)
                    if now - v.last_write >= period or v.last_channels != \
                            sticks.failsafe_channels(v.cfg):
                        self.send(v, sticks.failsafe_channels(v.cfg), f"failsafe:{reason}", -1)
                elif now - v.last_write >= period:
                    self.send(v, v.last_channels, "repeat", -1)

    def run(self) -> dict[str, Any]:
        """Fly until DONE or `stop()`; returns the summary."""
        period = 1.0 / self.vcfg.serial.keepalive_hz
        t_phase = time.monotonic()
        done, landing = self.flight.done, False
        while not self._stop.is_set() and not done.is_set():
            if self._interrupts >= 2:
                break
            if self._interrupts and not landing:
                self.land("interrupted")
                landing = True
            now = time.monotonic()
            t_phase = self.flight.step(now, t_phase, self.agents_alive)
            if self.drill is not None:
                self.drill.step(self.mission_time(now), self.flight.phase is FlightPhase.MISSION)
            self._watchdog(now)
            self._reports(now)
            self._stop.wait(period / 2)
        return self.summary("done" if done.is_set() else "stopped")

    def stop(self) -> None:
        self._stop.set()

    def interrupt(self, *_signal) -> None:
        """The SIGINT/SIGTERM handler: it only counts (no lock, no I/O; `threading.Event.set`
        would take a lock the interrupted main thread may hold). `run` lands on the first and
        stops on the second."""
        self._interrupts += 1

    # ---- what the station says while it waits ---------------------------------------------------
    def _due(self, key: str, every_s: float) -> bool:
        """Rate limit: True at most once per `every_s` for `key`."""
        now = time.monotonic()
        if now - self._reported.get(key, -math.inf) < every_s:
            return False
        self._reported[key] = now
        return True

    def _reports(self, now: float) -> None:
        """Rigid bodies the vehicles file expects that Motive never streamed, IDS_AFTER_S after
        the first frame, then every REPORT_EVERY_S; in WAITING, what is still missing, every
        REPORT_EVERY_S / 3."""
        first = self._t_first_frame
        if first is not None and now - first >= IDS_AFTER_S:
            expected = sorted(self.by_rb)
            never = [rb for rb in expected if rb not in self.rb_seen]
            if never and self._due("ids", REPORT_EVERY_S):
                streaming = list(self.rb_last)
                print(f"ground-station: Motive streams rigid bodies {streaming or 'none'} but "
                      f"the vehicles file expects {expected}: {never} never seen. Check each "
                      "[[vehicle]] rigid_body against the Streaming ID in Motive's Assets "
                      "pane, and that Rigid Bodies streaming is on", file=self.log, flush=True)
                self.tele.event("mocap_ids", {"streaming": streaming, "expected": expected,
                                              "never_seen": never})
        if self.flight.phase is FlightPhase.WAITING and now - self._t_start >= IDS_AFTER_S \
                and self._due("waiting", REPORT_EVERY_S / 3):
            untracked = [g for g, v in self.vehicles.items() if self.fresh_pose(v, now) is None]
            down = [g for g, v in self.vehicles.items() if not v.link.up]
            agents = sorted(set(range(self.n)) - self.agents_alive) \
                if self.flight.wait_agents else []
            what = [f"{name} {ids}" for name, ids in (("vehicles not tracked", untracked),
                    ("serial links down", down), ("agents not up", agents)) if ids]
            if what:
                print(f"ground-station: waiting: {'; '.join(what)}", file=self.log, flush=True)

    # ---- summary --------------------------------------------------------------------------------
    def latency(self) -> dict:
        return latency_stats(self.latencies_ns)

    def summary(self, reason: str = "") -> dict[str, Any]:
        flight = self.flight
        out: dict[str, Any] = {"reason": reason, "phase": flight.phase.value,
                               "mission_started": flight.t0 is not None}
        if flight.t0 is not None:
            out.update(flight.stats.summary())
        if flight.referee is not None:
            out.update(flight.referee.summary())
        out["latency"] = self.latency()
        out["natnet"] = (dict(self.mocap.counts) if self.mocap else {}) | {
            k: n for k, n in self.stream.counts.items() if k != "frames"}
        if self.drill is not None:
            out.update(self.drill.summary())
        out["serial"] = {v.spec.id: dataclasses.asdict(v.link.counts)
                         for v in self.vehicles.values()}
        out["arduino_drops"] = {v.spec.id: v.link.last_status.arduino_drops
                                if v.link.last_status else None
                                for v in self.vehicles.values()}
        out["station"] = dict(self.c) | dict(self.tele.c)
        out["dropped"] = dict(self.drops.counts)
        out["published"] = dict(self.server.published)
        return out

    def close(self) -> None:
        self._stop.set()
        if self.mocap is not None:
            self.mocap.stop()
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        if self._token is not None:
            self._token.undeclare()
        self.tele.close()
        for v in self.vehicles.values():
            v.link.close()
        self.server.close()


def _zero_command(gid: int, tick: int, t: float) -> Command:
    return Command(id=gid, tick=tick, t=t, acc=(0.0, 0.0), phase=int(Phase.SWARMING),
                   target=None, inputs=(), known_in=(), target_in=None, param_seq=0, h_des=None)

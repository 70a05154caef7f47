"""`mosquito fake-motive`: NatNet 4.x frames over UDP from a simulated plant, as Motive sends them.

`FakeMotive` is the server side of NatNet: a command socket that answers NAT_CONNECT with
NAT_SERVERINFO (its NatNet version, a 10 MHz host clock, the data port, multicast or not),
registers unicast clients and keeps them while they send NAT_KEEPALIVE, and answers other
requests with NAT_UNRECOGNIZED_REQUEST; `send` packs a frame with `natnet.pack` (`frame`) and
sends it (`transmit`, which also sends held frames back to back) to the multicast group's data
port or every unicast client. Frame timestamps are Motive's: the
frame time [s], and the three host-clock stamps (mid-exposure, data received, transmit) that
give the latency figures.

The command streams one of two plants at `--rate` Hz, each vehicle as the rigid body the
vehicles file names, in its axis convention (Y-up or Z-up) and origin:

- with `--ppm-port P`: the HIL plant (`plant.Plant`), flown by the PPM datagrams of the fake
  Arduinos (`mosquito fake-arduino --ppm-udp 127.0.0.1:P`);
- without: a simulator run of the scenario (`simulator.model.WorldModel` stepped with
  `agent.controller.decide`, every guardian in-process), for trying a ground station alone.

Motive's measurement noise is on every sample (`--noise-m`, 0.1 mm on positions and a tenth
of that on the quaternion, seeded), so a pose repeats bit for bit only when a fault freezes it.
`--drop-body RB:T0:T1` reports rigid body RB as not tracked from T0 to T1 s (a dropout test).

Faults at the source (`mosquito hil --faults`): with `--swarm S --connect EP` it follows the
ground station's `event/fault` announcements (`inject.FaultFollower`) and applies the mocap
kinds from a "start" to its "end" (`inject.SourceFaults`): freeze (the body's streamed pose of the
first faulted frame, repeated), body_missing, body_untracked, frames_lost (the frames
`Fault.loses_frame` names never leave), frames_burst (frames held and sent `burst` at once);
motive_restart on its "start": nothing streamed and no request answered for down_s, unicast
clients forgotten, then frame numbers and frame times start over and a NAT_CONNECT is answered
with the server info again. Each start and end it applies is a JSON line {"event": "fault",
"fault", "phase", "index", "frame", "mono": time.monotonic()} (ends also say what was lost or
burst), so a test can time the station's detection from the source.

It prints {"event": "ready", "command_port", "data_port", "ppm_port", "version", "following"}
once serving (and following, with --swarm), and {"event": "end", "frames", "counts"} at the end.
"""

from __future__ import annotations

import json
import socket
import sys
import threading
import time
from collections import Counter

import numpy as np

from ground_station.hil.inject import SourceFaults
from ground_station.natnet import pack
from ground_station.natnet.parse import (
    NAT_CONNECT,
    NAT_DISCONNECT,
    NAT_KEEPALIVE,
    NAT_UNRECOGNIZED_REQUEST,
    FrameOfData,
    NatNetError,
    RigidBody,
    ServerInfo,
    check_version,
    parse,
)


class FakeMotive:
    """A NatNet server on UDP."""

    def __init__(self, *, version: tuple[int, int] = (4, 1), local: str = "127.0.0.1",
                 command_port: int = 1510, multicast: bool = True,
                 multicast_group: str = "239.255.42.99", data_port: int = 1511,
                 clock_hz: int = 10_000_000, client_timeout_s: float = 10.0) -> None:
        self.version = check_version(version)
        self.local, self.multicast = local, multicast
        self.group, self.data_port = multicast_group, data_port
        self.clock_hz, self.client_timeout_s = clock_hz, client_timeout_s
        self.cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self.cmd.bind((local, command_port))
        self.cmd.settimeout(0.2)
        self.command_port = self.cmd.getsockname()[1]
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        if multicast:
            self.out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(local))
            self.out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            self.out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL,
                                0 if local.startswith("127.") else 1)
        self.clients: dict[tuple[str, int], float] = {}
        self.counts: Counter[str] = Counter()
        self.down = False
        """restarting (motive_restart): nothing streamed, no request answered"""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True, name="motive-cmd")
        self._thread.start()

    def ticks(self) -> int:
        """The host's high-resolution clock [ticks of clock_hz]."""
        return time.perf_counter_ns() * self.clock_hz // 1_000_000_000

    def info(self) -> ServerInfo:
        return ServerInfo("Motive (mosquito fake-motive)", (3, 1, 0, 0), (*self.version, 0, 0),
                          self.clock_hz, self.data_port, self.multicast,
                          self.group if self.multicast else "0.0.0.0")

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.cmd.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if self.down:
                self.counts["requests_while_down"] += 1
                continue
            try:
                msg = parse(data, self.version)
            except NatNetError:
                self.counts["bad_requests"] += 1
                continue
            mid = getattr(msg, "id", None)
            now = time.monotonic()
            if mid == NAT_CONNECT:
                with self._lock:
                    self.clients[addr] = now
                self.counts["connects"] += 1
                self.cmd.sendto(pack.server_info(self.info()), addr)
            elif mid == NAT_KEEPALIVE:
                with self._lock:
                    if addr in self.clients:
                        self.clients[addr] = now
                self.counts["keepalives"] += 1
            elif mid == NAT_DISCONNECT:
                with self._lock:
                    self.clients.pop(addr, None)
            else:
                self.counts["other_requests"] += 1
                self.cmd.sendto(pack.packet(NAT_UNRECOGNIZED_REQUEST, b""), addr)

    def frame(self, frame_number: int, t: float, bodies: list[RigidBody],
              t_exposure_ticks: int | None = None) -> tuple[FrameOfData, bytes]:
        """One frame and its packet, stamped now (Motive's frame time `t` [s] and host clock)."""
        tx = self.ticks()
        mid = t_exposure_ticks if t_exposure_ticks is not None else tx - self.clock_hz // 200
        frame = FrameOfData(
            frame=int(frame_number), rigid_bodies=tuple(bodies), timestamp=float(t),
            stamp_mid_exposure=mid, stamp_data_received=mid + self.clock_hz // 500,
            stamp_transmit=tx, precision_s=int(t), precision_frac=int((t % 1.0) * 2**32))
        return frame, pack.frame_of_data(frame, self.version)

    def transmit(self, *raws: bytes) -> None:
        """Send frames' packets, back to back: multicast to the data port, or to each live
        unicast client."""
        now = time.monotonic()
        with self._lock:
            gone = [a for a, seen in self.clients.items() if now - seen > self.client_timeout_s]
            for a in gone:
                del self.clients[a]
                self.counts["clients_expired"] += 1
            clients = list(self.clients)
        sock, targets = ((self.out, [(self.group, self.data_port)]) if self.multicast
                         else (self.cmd, clients))
        for raw in raws:
            for addr in targets:
                try:
                    sock.sendto(raw, addr)
                except OSError:
                    self.counts["send_errors"] += 1
            self.counts["frames"] += 1

    def send(self, frame_number: int, t: float, bodies: list[RigidBody],
             t_exposure_ticks: int | None = None) -> FrameOfData:
        """Stream one frame: multicast to the data port and/or to each live unicast client."""
        frame, raw = self.frame(frame_number, t, bodies, t_exposure_ticks)
        self.transmit(raw)
        return frame

    def go_down(self) -> None:
        """Motive stops (motive_restart): no frames, no answers, its unicast clients forgotten."""
        with self._lock:
            self.down = True
            self.clients.clear()
        self.counts["restarts"] += 1

    def come_up(self) -> None:
        """Motive is back: it answers a NAT_CONNECT with its server info again."""
        self.down = False

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.cmd.close()
        self.out.close()

PPM_SILENCE_S = 0.5
"""a transmitter without PPM for this long has lost its trainer signal: motors off [s] (a
machine stall of the fake Arduino is shorter; its 22.5 ms frames normally never pause)"""

def noisy(body: RigidBody, rng: np.random.Generator, sigma_m: float) -> RigidBody:
    """A sample with Motive's measurement noise: gaussian, sigma_m [m] on the position and
    sigma_m / 10 on the (renormalised) quaternion; sigma_m = 0: exact."""
    if sigma_m <= 0.0:
        return body
    pos = np.asarray(body.pos) + rng.normal(0.0, sigma_m, 3)
    q = np.asarray(body.quat) + rng.normal(0.0, sigma_m / 10.0, 4)
    q /= np.linalg.norm(q)
    return RigidBody(body.id, tuple(pos.tolist()), tuple(q.tolist()), body.mean_error,
                     body.params)


# ---- the command ---------------------------------------------------------------------------


class _PpmInput:
    """PPM datagrams from the fake Arduinos -> the plant's channels; a transmitter silent for
    `PPM_SILENCE_S` (its Arduino unplugged or rebooting) is silenced in the plant."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.counts: Counter[str] = Counter()
        self.heard: dict[int, float] = {}
        """vid -> monotonic time of its latest datagram"""

    def drain(self, plant) -> None:
        now = time.monotonic()
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                break
            try:
                msg = json.loads(data)
                vid = int(msg["vid"])
                plant.set_channels(vid, [int(x) for x in msg["channels"]])
                self.heard[vid] = now
                self.counts["ppm"] += 1
            except (ValueError, KeyError, TypeError):
                self.counts["bad_ppm"] += 1
        for vid, t in list(self.heard.items()):
            if now - t > PPM_SILENCE_S:
                plant.silence(vid)
                del self.heard[vid]
                self.counts["ppm_silences"] += 1


class SimSource:
    """A simulator run of the scenario, every guardian in-process (no PPM input)."""

    def __init__(self, scenario, seed: int) -> None:
        from agent.control import law_params
        from agent.controller import MemoryState
        from simulator.model import WorldModel

        self.model = WorldModel(scenario, seed)
        self.memory = [MemoryState() for _ in range(scenario.swarm.n)]
        self.params = law_params(scenario)
        self.scenario = scenario
        self.t = 0.0

    def step(self) -> None:
        from agent.controller import Bodies, decide

        m = self.model
        pos, vel = m.bodies()
        n = m.n
        bodies = Bodies(m.ids, m.kinds, pos, vel)
        cmds = {}
        for i in range(n):
            d = decide(i, bodies, self.memory[i], self.scenario, self.params)
            cmds[i], self.memory[i] = d.acc, d.state
        m.step(cmds)
        self.t = m.t

    def poses(self):
        import numpy as np

        return [(np.array([*self.model.vehicles.pos[i], 1.0]), 0.0) for i in range(self.model.n)]


def main(args) -> int:
    import signal

    from agent.config import load_scenario
    from ground_station.hil.plant import Plant, PlantConfig
    from ground_station.poses import from_world, yaw_quat
    from ground_station.vehicles import MocapTransport, load_vehicles

    vcfg = load_vehicles(args.vehicles)
    m = vcfg.mocap
    scenario = load_scenario(args.scenario or vcfg.scenario or "testbed",
                             {"seed": args.seed} if args.seed is not None else {})
    seed = scenario.seed
    multicast = m.transport is MocapTransport.MULTICAST
    if args.unicast or args.multicast:
        multicast = bool(args.multicast)
    rate = args.rate or 1.0 / scenario.timing.dt
    drops = []
    for spec in args.drop_body:
        rb, t0, t1 = spec.split(":")
        drops.append((int(rb), float(t0), float(t1)))
    server = FakeMotive(version=tuple(int(x) for x in args.version.split(".")),
                        local=args.local, command_port=args.command_port, multicast=multicast,
                        multicast_group=m.multicast_group,
                        data_port=args.data_port or m.data_port)
    ppm = _PpmInput(args.ppm_port) if args.ppm_port is not None else None
    if ppm is not None:
        source = Plant(scenario, seed, [v.sticks for v in vcfg.vehicles], PlantConfig(rate_hz=rate))
    else:
        if scenario.swarm.n != len(vcfg.vehicles):
            from agent.config import with_overrides
            scenario = with_overrides(scenario, {"swarm.n": len(vcfg.vehicles)})
        source = SimSource(scenario, seed)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    out_lock = threading.Lock()

    def emit(obj: dict) -> None:
        with out_lock:
            print(json.dumps(obj), flush=True)

    faults = SourceFaults({v.id: v.rigid_body for v in vcfg.vehicles}, emit)
    follower = None
    if args.swarm:
        from ground_station.hil.inject import FaultFollower

        follower = FaultFollower(args, faults.on_fault)
    noise = np.random.default_rng([seed, 0x4E01])
    emit({"event": "ready", "command_port": server.command_port,
          "data_port": server.data_port, "ppm_port": ppm.port if ppm else None,
          "version": args.version, "multicast": multicast, "rate_hz": rate,
          "following": follower is not None})
    k, frame_no, t0, up_at, restarting = 0, 0, time.monotonic(), None, None
    try:
        while not stop.is_set():
            if ppm is not None:
                ppm.drain(source)
            source.step()
            k += 1
            t_plant = k / rate
            restart, flushed = faults.apply(frame_no + 1)
            server.transmit(*flushed)
            if restart is not None and up_at is None:
                server.go_down()
                restarting, up_at = restart, time.monotonic() + restart.down_s
                faults.say(restart, "start", frame_no)
            if up_at is not None and time.monotonic() >= up_at:
                server.come_up()
                up_at, frame_no = None, 0  # a new Motive: frame numbers and times start over
                faults.say(restarting, "end", 0)
            if up_at is None:
                frame_no += 1
                bodies = []
                for v, (xyz, yaw) in zip(vcfg.vehicles, source.poses(), strict=True):
                    tracked = not any(rb == v.rigid_body and a <= t_plant < b
                                      for rb, a, b in drops)
                    bodies.append(noisy(RigidBody(
                        v.rigid_body, from_world(xyz, m.axis, m.origin), yaw_quat(yaw, m.axis),
                        0.0003, 1 if tracked else 0), noise, args.noise_m))
                _, raw = server.frame(frame_no, frame_no / rate, faults.bodies(bodies))
                server.transmit(*faults.release(frame_no, raw))
            if args.duration and t_plant >= args.duration:
                break
            delay = t0 + k / rate - time.monotonic()
            if delay > 0:
                stop.wait(delay)
    finally:
        if follower is not None:
            follower.close()
        server.close()
    counts = dict(server.counts) | dict(faults.counts)
    if ppm is not None:
        counts.update(ppm.counts)
    emit({"event": "end", "frames": server.counts["frames"], "ticks": k, "counts": counts})
    return 0


def add_args(parser) -> None:
    parser.add_argument("--vehicles", default="testbed", metavar="FILE",
                        help="vehicles file (rigid bodies, axis, origin, sticks)")
    parser.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                        help="scenario of the plant's initial state (default: the vehicles "
                        "file's, else testbed)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="frame rate (default 1 / timing.dt)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--multicast", action="store_true", help="stream to the multicast group")
    mode.add_argument("--unicast", action="store_true", help="stream to connected clients")
    parser.add_argument("--local", default="127.0.0.1", help="interface to serve on")
    parser.add_argument("--command-port", type=int, default=1510, help="0: any free port")
    parser.add_argument("--data-port", type=int, default=None,
                        help="multicast data port (default: the vehicles file's)")
    parser.add_argument("--version", default="4.1", choices=["3.0", "3.1", "4.0", "4.1"])
    parser.add_argument("--ppm-port", type=int, default=None, metavar="P",
                        help="fly the HIL plant from PPM datagrams on this UDP port (0: any)")
    parser.add_argument("--drop-body", action="append", default=[], metavar="RB:T0:T1",
                        help="report rigid body RB untracked from T0 to T1 s (repeatable)")
    parser.add_argument("--duration", type=float, default=None, metavar="T",
                        help="stop after T s of frames")
    parser.add_argument("--noise-m", type=float, default=1e-4, metavar="SIGMA",
                        help="Motive's measurement noise on positions [m] (default 1e-4; 0: "
                        "exact samples, which repeat bit for bit when nothing moves)")
    from ground_station.hil.inject import add_fault_args

    add_fault_args(parser)


if __name__ == "__main__":
    from agent.cli import module_main

    sys.exit(module_main("python -m ground_station.hil.fake_motive", __doc__.split("\n")[0],
                         add_args, main, "fake-motive"))

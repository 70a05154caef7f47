"""`mosquito hil --scenario NAME --seed K --duration T [--json]`: the whole chain, no hardware.

    plant (simulator.dynamics + the sticks' inverse, the vehicle's delay) -> fake Motive (NatNet
    4.1 over UDP on loopback) -> ground station -> Zenoh -> guardians (`python -m agent`) ->
    ground station -> serial (one pty per vehicle) -> fake Arduino -> PPM datagram -> plant

Every box is its own OS process and every link the real one: NatNet bytes on UDP, Zenoh
sessions, pseudo-terminals opened with `serial.serial_for_url`. Order (each step waits for a
line or a liveliness token, never a sleep): host a Zenoh router on a free loopback port; start
the plant and fake Motive, read its ports from its "ready" line; start one fake Arduino per
vehicle (`--port pty`), read the pty paths; write a vehicles file for N vehicles from the
template's [sticks] and start the ground station on those ptys, wait for `alive/gs/0`; start the
N agents and wait for their tokens. Each fake Arduino's pty is named by a stable symlink in a
directory of the runner's (the vehicle's `serial` path, as /dev/serial/by-id/... on a lab PC).
The ground station waits for tracking and agents, arms, takes off, hovers, flies the mission,
lands and exits with its summary; then everything is torn down (SIGINT, grace, SIGKILL of each
process group: `simulator.supervise`) and the summary printed.

`--faults FILE` (`agent.faults`, context "hil") is validated before anything starts; its
schedule goes into the run metadata. The station gets `--faults FILE --faults-at-source`: it
announces each fault as an `event/fault` at its mission time and injects nothing itself; the
fake Motive and the fake Arduinos (`--swarm S --connect EP`, following those announcements
through `inject.FaultFollower`) inject at the source, and each fake Arduino prints every frame it
decodes (`--print`): what each vehicle got, for the logs.

A progress bar (`--progress`, or by default on a terminal without --json: `agent.progress`)
shows the mission's seconds: the station's clock (mocap time) since its run_start event, read
from two ring channels declared only for the bar and polled at most every
`simulator.launcher.PROGRESS_S`.
"""

from __future__ import annotations

import json
import socket
import sys
import tempfile
import time
import tomllib
import uuid
from pathlib import Path
from typing import Any

from agent.config import load_scenario, scenario_toml, toml_text
from agent.errors import RunError
from agent.intruders import intruder_overrides
from agent.keys import Keys
from agent.progress import bar as progress_bar
from agent.progress import wanted
from simulator.launcher import PROGRESS_S, SIM_S_BAR
from simulator.supervise import Child, Tokens, stop_all, wait_until

STARTUP_S = 60.0


def vehicles_toml(template: str | Path, n: int, mocap: dict, scenario_file: str) -> str:
    """A vehicles file for N vehicles: the template's [mocap], [serial], [flight], [sticks],
    with mocap overrides, vehicle i = rigid body i + 1 (its serial URL comes from --serial)."""
    from ground_station.vehicles import vehicles_path

    data = tomllib.loads(vehicles_path(template).read_text())
    data["mocap"] = {**data.get("mocap", {}), **mocap}
    out: dict[str, Any] = {"scenario": scenario_file}
    for section in ("mocap", "serial", "flight", "sticks"):
        if section in data:
            out[section] = data[section]
    out["vehicle"] = [{"id": i, "rigid_body": i + 1, "name": f"hil-{i}",
                       "serial": f"set-by-hil-{i}"} for i in range(n)]
    return toml_text(out)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MissionBar:
    """The mission's seconds on a progress bar (see the module docstring): `poll()` it while
    waiting; it declares its two subscribers only if the bar shows, and reads them at most every
    PROGRESS_S."""

    def __init__(self, session, keys: Keys, duration_s: float, enabled: bool | None) -> None:
        self.bar = progress_bar(duration_s, "hil", "sim s", enabled=enabled, leave=False,
                                bar_format=SIM_S_BAR)
        self.total = duration_s
        self.t0: float | None = None
        """the mission's start [s, mocap time], from the station's run_start event"""
        self._subs: tuple = ()
        self._shown = 0.0
        if wanted(enabled):
            import zenoh

            ring = zenoh.handlers.RingChannel
            self._subs = (session.declare_subscriber(keys.clock(), ring(1)),  # the newest only
                          session.declare_subscriber(keys.event("run_start"), ring(4)))
            self.bar.set_postfix_str("take-off")

    def poll(self) -> None:
        now = time.monotonic()
        if not self._subs or now - self._shown < PROGRESS_S:
            return
        self._shown = now
        from agent.messages import DropCounter

        clock, events = self._subs
        while (s := events.try_recv()) is not None:
            ev = DropCounter().decode_or_count("event", s.payload.to_bytes())
            if ev is not None:
                self.t0 = float(ev.data.get("t0", ev.t))
        s = clock.try_recv()
        c = None if s is None else DropCounter().decode_or_count("clock", s.payload.to_bytes())
        if c is not None and self.t0 is not None:
            mission_s = min(c.t - self.t0, self.total)
            self.bar.set_postfix_str("mission" if mission_s < self.total else "landing",
                                     refresh=False)
            self.bar.update(max(0.0, mission_s - self.bar.n))

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = ()
        self.bar.close()


class Hil:
    def __init__(self, args, log=sys.stderr) -> None:
        self.args, self.log = args, log
        overrides: dict[str, Any] = {}
        if args.seed is not None:
            overrides["seed"] = args.seed
        if args.duration is not None:
            overrides["timing.duration_s"] = args.duration
        overrides.update(intruder_overrides(getattr(args, "intruders", None),
                                            getattr(args, "intruder_strategy", None),
                                            getattr(args, "assignment", None)))
        self.scenario = load_scenario(args.scenario, overrides)  # refused before anything starts
        self.n = self.scenario.swarm.n
        self.faults = None
        if getattr(args, "faults", None):
            from agent.faults import HIL, load_faults

            self.faults = load_faults(args.faults, self.scenario, context=HIL)
        self.swarm = f"hil-{uuid.uuid4().hex[:8]}"
        self.keys = Keys(self.swarm)
        self.children: list[Child] = []
        self.tokens: Tokens | None = None
        self._ttys = tempfile.TemporaryDirectory(prefix="mosquito-hil-tty-")
        """where the stable serial paths (symlinks to the fake Arduinos' ptys) live"""

    def _open(self) -> None:
        from agent.transport import free_tcp_port, make_config, open_session

        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.session = open_session(make_config("router", [], [self.endpoint]))
        self.tokens = Tokens(self.session, self.keys, 4096)

    def _start(self, name: str, args: list[str]) -> Child:
        child = Child(name, args, self.log_dir)
        self.children.append(child)
        return child

    def _wait(self, what: str, done, watch: list[Child], timeout: float = STARTUP_S,
              also=None):
        """`done()`'s value once truthy (RunError if a watched child exits first); `also()`
        is polled with the tokens."""
        def poll() -> None:
            self.tokens.drain()
            if also is not None:
                also()
        return wait_until(done, what, timeout, watch, poll=poll, prefix="hil: ")

    def _record(self, path: Path, scenario_file: Path) -> Child:
        """Start `logs.recorder` on the swarm and wait for its token."""
        import socket as _socket

        from agent import __version__

        if path.exists():
            raise RunError(f"--record {path} exists; give a new file name")
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = self.log_dir / "metadata.json"
        meta.write_text(json.dumps({
            "scenario": self.scenario.to_dict(), "seed": self.scenario.seed, "swarm": self.swarm,
            "agents": self.n, "mode": "hil", "package_version": __version__,
            "host": _socket.gethostname(), "endpoint": self.endpoint, "command": sys.argv,
            "started_unix_s": time.time(),
            "faults": self.faults.describe() if self.faults else []}, indent=1))
        rec = self._start("recorder", ["-m", "logs.recorder", "--swarm", self.swarm, "--out",
                                       str(path), "--metadata-json", str(meta), "--connect",
                                       self.endpoint])
        self._wait("the recorder", lambda: self.keys.alive("recorder", 0) in self.tokens, [rec])
        return rec

    @staticmethod
    def _line(child: Child, event: str) -> dict | None:
        return next((x for x in child.json_lines() if x.get("event") == event), None)

    def run(self) -> dict[str, Any]:
        a, s = self.args, self.scenario
        t_start = time.monotonic()
        scenario_file = self.log_dir / "scenario.toml"
        scenario_file.write_text(scenario_toml(s))
        self._open()
        recorder = None
        if a.record is not None:
            recorder = self._record(Path(a.record), scenario_file)
        data_port = _free_udp_port()
        transport = "multicast" if a.multicast else "unicast"
        rate = a.rate or 1.0 / s.timing.dt
        mocap = {"server": "127.0.0.1", "local": "127.0.0.1", "transport": transport,
                 "data_port": data_port, "command_port": 1510, "velocity_filter": 1.0}
        vehicles = self.log_dir / "vehicles.toml"
        vehicles.write_text(vehicles_toml(a.vehicles, self.n, mocap, str(scenario_file)))
        follow = ["--swarm", self.swarm, "--connect", self.endpoint] if self.faults else []
        plant = self._start("plant", [
            "-m", "ground_station.hil.fake_motive", "--vehicles", str(vehicles), "--scenario",
            str(scenario_file), "--seed", str(s.seed), "--rate", str(rate), "--ppm-port", "0",
            "--command-port", "0", "--data-port", str(data_port), f"--{transport}",
            "--local", "127.0.0.1", *follow])
        ready = self._wait("the plant's ready line", lambda: self._line(plant, "ready"), [plant])
        boards = [self._start(f"arduino{i}", [
            "-m", "ground_station.hil.fake_arduino", "--port", "pty", "--link",
            str(Path(self._ttys.name) / f"arduino{i}"), "--ppm-udp",
            f"127.0.0.1:{ready['ppm_port']}", "--vid", str(i),
            *(["--print", *follow] if self.faults else [])]) for i in range(self.n)]
        ptys = [self._wait(f"fake Arduino {i}'s pty", lambda b=b: self._line(b, "listening"),
                           [plant, b])["port"] for i, b in enumerate(boards)]
        gs_args = ["-m", "agent.cli", "ground-station", "--vehicles", str(vehicles), "--swarm",
                   self.swarm, "--scenario", str(scenario_file), "--seed", str(s.seed),
                   "--command-port", str(ready["command_port"]), "--duration",
                   str(s.timing.duration_s), "--json", "--connect", self.endpoint]
        for p in ptys:
            gs_args += ["--serial", p]
        if a.no_intruder:
            gs_args.append("--no-intruder")
        if self.faults:
            gs_args += ["--faults", str(Path(a.faults).resolve()), "--faults-at-source"]
        bypass = getattr(a, "bypass_agents", False)
        if bypass:
            gs_args.append("--bypass-agents")
        gs = self._start("ground_station", gs_args)
        self._wait("the ground station", lambda: self.keys.alive("gs", 0) in self.tokens,
                   [plant, gs, *boards])
        for i in range(0 if bypass else self.n):
            self._start(f"agent{i}", ["-m", "agent", "--id", str(i), "--swarm", self.swarm,
                                      "--config", str(scenario_file), "--connect",
                                      self.endpoint])
        self._wait(f"{self.n} agents", lambda: bypass or all(
            self.keys.alive("agent", i) in self.tokens for i in range(self.n)), self.children)
        startup_s = time.monotonic() - t_start
        print(f"hil: {self.n} vehicles, plant at {rate:g} Hz, NatNet {transport}, up in "
              f"{startup_s:.1f} s; flying {s.timing.duration_s:g} s of {s.name} (swarm "
              f"{self.swarm})", file=self.log, flush=True)
        limit = 30.0 + s.timing.duration_s + 30.0  # takeoff, mission, landing
        # an API caller's Namespace may lack the flags: no bar then
        progress = wanted(getattr(a, "progress", False), json=getattr(a, "json", False))
        mission = MissionBar(self.session, self.keys, s.timing.duration_s, progress)
        try:
            self._wait("the ground station to land and exit", lambda: not gs.alive(),
                       [plant, *boards], timeout=limit, also=mission.poll)
        finally:
            mission.close()
        summary = (gs.json_lines() or [{}])[-1]
        if not summary:
            raise RunError(f"hil: the ground station printed no summary:\n{gs.stderr_tail()}")
        others = [c for c in self.children if c is not recorder]
        codes = stop_all(others)
        if recorder is not None:  # last, so it has everything
            codes.append(stop_all([recorder])[0])
            others.append(recorder)
            summary["record"] = (recorder.json_lines() or [{}])[-1]
        summary["hil"] = {"startup_s": startup_s, "wall_s": time.monotonic() - t_start,
                          "rate_hz": rate, "transport": transport, "swarm": self.swarm,
                          "faults": len(self.faults.faults) if self.faults else 0,
                          "exit_codes": {c.name: code for c, code in
                                         zip(others, codes, strict=True)},
                          "plant": (self._line(plant, "end") or {}).get("counts", {})}
        return summary

    def close(self) -> None:
        stop_all(self.children)
        if self.tokens is not None:
            self.tokens.undeclare()
        if getattr(self, "session", None) is not None:
            self.session.close()
        self._ttys.cleanup()


def format_summary(s: dict[str, Any]) -> str:
    h = s["hil"]
    lat = s.get("latency", {})
    lines = [
        f"hil: {h['transport']} NatNet at {h['rate_hz']:g} Hz, up in {h['startup_s']:.1f} s, "
        f"{h['wall_s']:.1f} s in all",
        f"  mission: {s.get('sim_time_s', 0):.1f} s; captured {s.get('captured')} by "
        f"{s.get('capturer')} at {s.get('t_capture_s')} s (closest approach "
        f"{s.get('closest_approach_m')} m)",
        f"  swarm: mean speed {s.get('mean_speed_mps', 0):.2f} m/s, max radius "
        f"{s.get('max_radius_m', 0):.2f} m",
        f"  NatNet -> serial latency: p50 {lat.get('p50_ms')} ms, p99 {lat.get('p99_ms')} ms",
        f"  failsafe events: {s.get('station', {}).get('failsafe_events', 0)}",
    ]
    return "\n".join(lines)


def main(args) -> int:
    import signal

    def on_term(*_):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)  # tear down the children on SIGTERM too
    hil = Hil(args)
    tmp = None
    if args.logs:
        hil.log_dir = Path(args.logs)
        hil.log_dir.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="mosquito-hil-")
        hil.log_dir = Path(tmp.name)
    try:
        summary = hil.run()
    finally:
        hil.close()
        if tmp is not None:
            tmp.cleanup()
    print(json.dumps(summary) if args.json else format_summary(summary), flush=True)
    return 0 if summary.get("mission_started") else 1

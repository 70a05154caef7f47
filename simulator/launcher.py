"""`mosquito run`: one command that hosts the router, starts the world, the recorder and N agents,
runs the scenario, prints a summary and leaves no process behind.

Order (each step waits on a liveliness token, never on a sleep):

1. validate the scenario and the overrides (`--agents` sets swarm.n, `--duration`
   timing.duration_s, `--seed` the seed), and `--record`'s prerequisites: nothing starts if
   anything is wrong;
2. host a router-mode Zenoh session on a free loopback port (or `--port`), or with `--connect`
   join an external router; the endpoint is printed so `mosquito param` can reach the swarm;
3. start the world (`python -m simulator`) and wait for `alive/world/0`;
4. with `--record PATH`: start `python -m logs.recorder --swarm S --out PATH --connect EP
   --metadata-json FILE` and wait for `alive/recorder/0`; the file holds what only the launcher
   knows (scenario, seed, mode, faults, ...), the recorder adds the rest of the run metadata;
5. start agents 0..N-1 (`python -m agent`) and wait for every `alive/agent/<i>`; the world
   starts ticking once it has seen them all;
6. wait for the world's `run_end` event (or its exit); an agent that dies is the world's
   business (declared lost, failsafe); the world or the recorder dying ends the run;
7. tear down: agents first, then the world, the recorder last (so it records everything);
   each gets SIGINT, a grace period, then SIGKILL of its process group. Ctrl-C and SIGTERM at any
   point run the same teardown, except that during the run the world stops first: it ends the
   run while every agent still answers, so the summary says `interrupted` (and by which
   `signal`) and lists only the agents lost before the interruption.

Every child has this process as its lifeline parent (`agent.lifeline`): if the launcher dies
without a teardown (kill -9, an OOM kill), each child ends by itself within seconds, the
recorder finishing its file (docs/runtime.md, "Who ends with whom").

Every child runs in its own session (process group, `simulator.supervise`) with its
stdout/stderr in a log directory (`--logs DIR`, else a temporary one that is removed after a
clean run).

`--secure`: fresh per-process credentials and the router's access-control rules
(`agent.security.write_profile`, in the log directory) before anything starts; the hosted router
loads the rules, each child gets its own credentials through $MOSQUITO_ZENOH_CREDENTIALS. With
`--connect` (an external router) `--credentials DIR` names the profile that router was started
with. `--faults FILE` (`agent.faults`) is validated against the scenario before anything
starts and handed to the world and every agent; its schedule goes into the run metadata.

The router session runs no Python callback: the launcher watches tokens and events through
ring channels it drains. With a progress bar (`--progress`, or by default on a terminal without
--json: `agent.progress`) the simulated seconds come from the agents' statuses it drains anyway
(every `timing.status_every` ticks): nothing more is subscribed or published, and the bar is
redrawn at most every `PROGRESS_S`.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from agent.config import Scenario, load_scenario, scenario_toml
from agent.errors import RunError
from agent.intruders import intruder_overrides
from agent.keys import Keys
from agent.messages import DropCounter
from agent.progress import bar as progress_bar
from agent.progress import wanted
from simulator.supervise import GRACE_S, Child, Tokens, kill_group, stop_all

#: the shortest time between two redraws of the progress bar [s]
PROGRESS_S = 0.1
#: a progress bar of simulated seconds (tqdm's bar_format)
SIM_S_BAR = ("{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:g} sim s "
             "[{elapsed}<{remaining}{postfix}]")
#: the counters of each agent's final status repeated per agent in the summary
PER_AGENT = ("ticks", "published", "dropped", "out_of_range_samples", "cells_fetched",
             "resubscribes", "hidden_identities")


@dataclass
class RunOptions:
    """What `mosquito run` was asked to do (the CLI flags, typed)."""

    scenario: str
    agents: int | None = None
    seed: int | None = None
    duration: float | None = None
    realtime: bool = False
    record: Path | None = None
    swarm: str | None = None
    port: int | None = None
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    zenoh_config: Path | None = None
    logs: Path | None = None
    start_timeout_s: float | None = None
    """how long to wait for every token (default: 30 s + 1.5 s per agent)"""
    foxglove: int | None = None
    """serve the run live to Foxglove on this WebSocket port (simulator.viewer), or None"""
    secure: bool = False
    """authenticated sessions and access control (agent.security)"""
    credentials: Path | None = None
    """an existing secure profile directory (implies secure; needed with `connect`)"""
    faults: Path | None = None
    """a faults TOML file (agent.faults), handed to the world and the agents"""
    progress: bool | None = False
    """a bar of the simulated seconds on stderr (`agent.progress.bar`): True forces it, None
    shows it only on a terminal, False (the API's default) never"""
    intruders: int | None = None
    """how many intruders (the scenario's intruder.count, `--intruders`)"""
    intruder_strategy: str | None = None
    """the intruders' strategy (`--intruder-strategy`)"""
    assignment: str | None = None
    """perception.assignment (`--assignment`)"""
    agent_program: tuple[str, ...] = ("-m", "agent")
    """what the agents run, after the Python interpreter (a profiler or a benchmark's variant
    can wrap `agent.__main__.main`); it gets the `python -m agent` arguments"""


def resolve_scenario(opts: RunOptions) -> Scenario:
    """The validated scenario with the command-line overrides (raises ConfigError)."""
    overrides: dict[str, Any] = {}
    if opts.agents is not None:
        overrides["swarm.n"] = opts.agents
    if opts.duration is not None:
        overrides["timing.duration_s"] = opts.duration
    if opts.seed is not None:
        overrides["seed"] = opts.seed
    overrides.update(intruder_overrides(opts.intruders, opts.intruder_strategy, opts.assignment))
    return load_scenario(opts.scenario, overrides)


class Launcher:
    """The supervisor of one run (see the module docstring)."""

    def __init__(self, opts: RunOptions, log: TextIO | None = None):
        self.opts = opts
        self.log = sys.stderr if log is None else log  # bound at call time (not import)
        self.scenario = resolve_scenario(opts)  # before anything starts
        self.n = self.scenario.swarm.n
        if opts.record is not None and Path(opts.record).exists():
            raise RunError(f"--record {opts.record} exists; give a new file name")
        self.faults = None
        if opts.faults is not None:
            from agent.faults import load_faults

            self.faults = load_faults(opts.faults, self.scenario)
        self.profile = None
        if opts.credentials is not None:
            from agent.security import load_profile

            self.profile = load_profile(opts.credentials)
            if opts.swarm is not None and opts.swarm != self.profile.swarm:
                raise RunError(f"--credentials {opts.credentials} are for swarm "
                               f"{self.profile.swarm!r}, not {opts.swarm!r}")
            if self.profile.guardians < self.n:
                raise RunError(f"--credentials {opts.credentials} hold {self.profile.guardians} "
                               f"agents' credentials; this run has {self.n}")
        elif opts.secure and opts.connect:
            raise RunError("--secure with --connect needs --credentials DIR: the profile the "
                           "external router was started with (mosquito credentials)")
        self.secure = opts.secure or self.profile is not None
        self.swarm = (self.profile.swarm if self.profile is not None and opts.swarm is None
                      else opts.swarm) or f"run-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.keys = Keys(self.swarm)
        self.children: dict[str, Child] = {}
        self.agents: list[Child] = []
        self.tokens: Tokens | None = None
        self.statuses: dict[int, dict] = {}
        self.run_end: dict | None = None
        self.lost_seen: list[int] = []
        self.last_tick = -1
        """the newest tick any agent's status reported (the run's progress)"""
        self._bar: Any = None
        self._tmp: tempfile.TemporaryDirectory | None = None

    # ---- Zenoh ------------------------------------------------------------------------------
    def _open(self) -> None:
        from agent.transport import free_tcp_port, make_config, open_session

        o = self.opts
        creds = None
        if self.profile is not None:
            creds = self.profile.config("launcher") if o.connect else self.profile.router
        if o.connect:
            self.endpoints = list(o.connect)
            conf = make_config("client", o.connect, [], o.zenoh_config, credentials=creds)
        else:
            port = o.port or free_tcp_port()
            self.endpoints = [f"tcp/127.0.0.1:{port}"]
            extra = None
            if o.foxglove is not None:  # a frozen viewer must not back-pressure the swarm
                from agent.transport import viewer_qos, viewer_zid

                extra = viewer_qos([viewer_zid(self.swarm, o.foxglove)])
            conf = make_config("router", [], self.endpoints + list(o.listen), o.zenoh_config,
                               extra, credentials=creds)
        self.session = open_session(conf)
        import zenoh

        ring = zenoh.handlers.RingChannel
        self.tokens = Tokens(self.session, self.keys, 4096)
        self._events = self.session.declare_subscriber(self.keys.event_all(), ring(4096))
        self._status = self.session.declare_subscriber(self.keys.status_all(), ring(8192))

    def _drain(self) -> None:
        self.tokens.drain()
        while (s := self._events.try_recv()) is not None:
            ev = DropCounter().decode_or_count("event", s.payload.to_bytes())
            if ev is None:
                continue
            if ev.kind == "run_end":
                self.run_end = ev.data
            elif ev.kind == "agent_lost":
                self.lost_seen.append(ev.data.get("guardian"))
                self._say(f"mosquito run: t = {ev.t:.2f} s: agent {ev.data.get('guardian')} "
                          f"lost ({ev.data.get('reason')}), failsafe applied")
        while (s := self._status.try_recv()) is not None:
            st = DropCounter().decode_or_count("status", s.payload.to_bytes())
            if st is not None:
                self.statuses[st.id] = st.counters
                self.last_tick = max(self.last_tick, st.tick)

    def _say(self, line: str) -> None:
        """A line on the log; above the progress bar if one shows (tqdm.write keeps it whole)."""
        write = getattr(self._bar, "write", None)
        if write is None:
            print(line, file=self.log, flush=True)
        else:
            write(line, file=self.log)

    def _wait_tokens(self, keys: list[str], what: str, timeout: float,
                     watch: list[Child]) -> None:
        self.tokens.wait(keys, what, timeout, watch, poll=self._drain)

    # ---- the run ------------------------------------------------------------------------------
    def _start(self, name: str, args: list[str], user: str | None = None) -> Child:
        """Start a child; in the secure profile `user` names its credentials."""
        env = None
        if self.profile is not None:
            from agent.transport import CREDENTIALS_ENV

            env = {CREDENTIALS_ENV: str(self.profile.config(user or name).resolve())}
        child = Child(name, args, self.log_dir, env)
        self.children[name] = child
        return child

    def _transport_args(self) -> list[str]:
        args = []
        for ep in self.endpoints:
            args += ["--connect", ep]
        if self.opts.zenoh_config:
            args += ["--zenoh-config", str(self.opts.zenoh_config)]
        return args

    def run(self) -> dict[str, Any]:
        o, s = self.opts, self.scenario
        if o.logs:
            self.log_dir = Path(o.logs)
            self.log_dir.mkdir(parents=True, exist_ok=True)
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="mosquito-run-")
            self.log_dir = Path(self._tmp.name)
        config = self.log_dir / "scenario.toml"
        config.write_text(scenario_toml(s))
        if self.secure and self.profile is None:
            from agent.security import write_profile

            self.profile = write_profile(self.log_dir / "secure", self.swarm, self.n)
        self._open()
        ep = self.endpoints[0]
        creds = ""
        if self.profile is not None:
            from agent.transport import CREDENTIALS_ENV

            creds = f"{CREDENTIALS_ENV}={self.profile.config('operator').resolve()} "
        print(f"mosquito run: swarm {self.swarm} on {ep}; live parameters: {creds}mosquito "
              f"param --swarm {self.swarm} --connect {ep} h_des 0.8", file=self.log, flush=True)
        faults = ["--faults", str(Path(o.faults).resolve())] if self.faults else []
        timeout = o.start_timeout_s or 30.0 + 1.5 * self.n
        t0 = time.monotonic()
        world = self._start("world", ["-m", "simulator", "--swarm", self.swarm, "--config",
                                      str(config), "--seed", str(s.seed),
                                      *(["--realtime"] if o.realtime else []), *faults,
                                      *self._transport_args()])
        self._wait_tokens([self.keys.alive("world", 0)], "the world", timeout, [world])
        if o.record is not None:
            meta = self.log_dir / "metadata.json"
            meta.write_text(json.dumps(self.metadata(), indent=1))
            Path(o.record).parent.mkdir(parents=True, exist_ok=True)
            rec = self._start("recorder", ["-m", "logs.recorder", "--swarm", self.swarm,
                                           "--out", str(o.record), "--metadata-json", str(meta),
                                           *self._transport_args()])
            self._wait_tokens([self.keys.alive("recorder", 0)], "the recorder", timeout,
                              [world, rec])
        if o.foxglove is not None:
            from simulator.viewer import viewer_command

            viewer = self._start("viewer", viewer_command(self.swarm, self.endpoints,
                                                          o.foxglove, scenario=s)[1:])
            self._wait_tokens([self.keys.alive("viewer", 0)], "the Foxglove viewer", timeout,
                              [world, viewer])
            print(f"mosquito run: Foxglove live view on ws://127.0.0.1:{o.foxglove}",
                  file=self.log, flush=True)
        for i in range(self.n):
            self.agents.append(self._start(f"agent{i}", [
                *o.agent_program, "--id", str(i), "--swarm", self.swarm, "--config", str(config),
                *faults, *self._transport_args()], user=f"agent-{i}"))
        self._wait_tokens([self.keys.alive("agent", i) for i in range(self.n)],
                          f"{self.n} agents", timeout, [world, *self.children.values()])
        startup_s = time.monotonic() - t0
        try:  # the line is inside: a Ctrl-C right after it still gets the summary
            print(f"mosquito run: {self.n} agents up in {startup_s:.1f} s; running "
                  f"{s.timing.duration_s:g} s of {s.name} "
                  f"({'real time' if o.realtime else 'lockstep'})", file=self.log, flush=True)
            self._supervise(world)
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM during the run: report what ran
            sig = signal_name(exc)
            print(f"mosquito run: interrupted ({sig}), tearing down", file=self.log, flush=True)
            counters = self.teardown(world_first=True)
            return self.finish(self._world_summary(world), startup_s, counters, sig)
        return self.finish(self._world_summary(world), startup_s)

    def _supervise(self, world: Child) -> None:
        """Until run_end: report dead agents (the world handles them), fail on world/recorder;
        advance the progress bar."""
        reported: set[str] = set()
        timing = self.scenario.timing
        with progress_bar(timing.duration_s, "run", "sim s", enabled=self.opts.progress,
                          leave=False, bar_format=SIM_S_BAR) as bar:
            self._bar, shown, since = bar, 0.0, (time.monotonic(), self.last_tick)
            try:
                while self.run_end is None and world.alive():
                    self._drain()
                    for child in self.children.values():
                        if child.name in reported or child.alive() or child is world:
                            continue
                        reported.add(child.name)
                        if child.name == "recorder":
                            raise RunError(f"the recorder exited (code "
                                           f"{child.proc.returncode}):\n{child.stderr_tail()}")
                        self._say(f"mosquito run: {child.name} exited (code "
                                  f"{child.proc.returncode})")
                    now = time.monotonic()
                    if now - shown >= PROGRESS_S:
                        shown = now
                        _advance(bar, self.last_tick * timing.dt, since, self.last_tick, now)
                    time.sleep(0.05)  # supervision period
                if self.run_end is not None:  # the last state, drawn once more
                    _advance(bar, float(self.run_end.get("sim_time_s", bar.n)), since,
                             int(self.run_end.get("ticks", self.last_tick)), time.monotonic(),
                             redraw=True)
            finally:
                self._bar = None

    def _world_summary(self, world: Child) -> dict:
        try:
            world.proc.wait(timeout=GRACE_S * 2)
        except subprocess.TimeoutExpired:
            pass
        lines = [d for d in world.json_lines() if "ticks" in d]
        if lines:
            return lines[-1]
        if self.run_end is not None:
            return dict(self.run_end)
        raise RunError(f"the world exited (code {world.proc.returncode}) without a summary:\n"
                       f"{world.stderr_tail()}")

    def finish(self, world: dict, startup_s: float, counters: dict[int, dict] | None = None,
               interrupted_by: str | None = None) -> dict[str, Any]:
        """The run's summary: the world's, plus what the launcher knows (docs/runtime.md).

        `interrupted_by`: the signal that interrupted the run ("SIGINT", "SIGTERM"); the summary
        then also says `signal` and `stop_reason`. Its `agents_lost` is the world's, which
        stopped before any agent (`teardown(world_first=True)`): the agents lost before the
        interruption, not those the teardown ended."""
        if counters is None:
            counters = self.teardown()
        totals: dict[str, int] = {}
        for c in counters.values():
            for k, v in c.items():
                totals[k] = totals.get(k, 0) + int(v)
        agents_dropped = totals.get("dropped", 0)
        summary = dict(world)
        summary.update({
            "swarm": self.swarm,
            "scenario": self.scenario.name,
            "endpoint": self.endpoints[0],
            "agents": self.n,
            "seed": self.scenario.seed,
            "samples_dropped": int(world.get("samples_dropped", 0)) + agents_dropped,
            "dropped_by": {"world": int(world.get("samples_dropped", 0)),
                           "agents": agents_dropped},
            "agent_totals": totals,
            "per_agent": {str(i): {k: int(c.get(k, 0)) for k in PER_AGENT}
                          for i, c in sorted(counters.items())},
            "startup_s": startup_s,
            "interrupted": interrupted_by is not None or bool(world.get("interrupted")),
            "secure": self.secure,
            "faults": len(self.faults.faults) if self.faults else 0,
        })
        if interrupted_by is not None:
            summary["signal"] = interrupted_by
            summary["stop_reason"] = (f"interrupted by {interrupted_by} at tick "
                                      f"{world.get('ticks', '?')} of {self.scenario.ticks}")
        if self.opts.record is not None:
            rec = self.children.get("recorder")
            info = rec.json_lines()[-1] if rec and rec.json_lines() else {}
            summary["record"] = {"path": str(self.opts.record), **info}
        return summary

    def teardown(self, world_first: bool = False) -> dict[int, dict]:
        """Agents, then the world, then the recorder; each SIGINT, grace, SIGKILL.

        `world_first` (an interrupted run): the world stops before the agents, so it ends its
        run (run_end, its summary) while every agent still answers, and declares none lost
        for the teardown; the agents then end on run_end or SIGINT."""
        counters: dict[int, dict] = {}
        try:
            world = self.children.get("world")
            if world_first and world is not None:
                world.stop()
            stop_all(self.agents)
            if world is not None and not world_first:
                world.stop()
            rec = self.children.get("recorder")
            if rec is not None:
                rec.stop(grace=GRACE_S * 2)
        except KeyboardInterrupt:  # a second Ctrl-C: no more grace
            for child in self.children.values():
                kill_group(child.pid, signal.SIGKILL)
            raise
        finally:
            for child in self.children.values():
                if child.alive():
                    child.stop(grace=0.0)
        for i, child in enumerate(self.agents):
            for d in child.json_lines():
                if "counters" in d:
                    counters[i] = d["counters"]
            if i not in counters and i in self.statuses:  # killed: its last status
                counters[i] = self.statuses[i]
        return counters

    def metadata(self) -> dict[str, Any]:
        """What the recorder cannot know of this run; it adds swarm, package version, git
        revision, host and start time itself (`logs.layout.run_metadata`)."""
        return {"scenario": self.scenario.to_dict(), "seed": self.scenario.seed,
                "agents": self.n, "mode": "realtime" if self.opts.realtime else "lockstep",
                "endpoint": self.endpoints[0], "command": sys.argv,
                "started_unix_s": time.time(), "secure": self.secure,
                "faults": self.faults.describe() if self.faults else []}

    def close(self) -> None:
        for child in self.children.values():
            if child.alive():
                child.stop(grace=1.0)
        session = getattr(self, "session", None)
        if session is not None:
            session.close()
        if self._tmp is not None:
            self._tmp.cleanup()


def _advance(bar: Any, sim_s: float, since: tuple[float, int], tick: int, now: float,
             redraw: bool = False) -> None:
    """Show `sim_s` simulated seconds done, and the ticks per second since `since` (a
    (monotonic time, tick) pair); tqdm redraws on an update at most every 0.1 s, `redraw`
    at once."""
    t0, k0 = since
    rate = f"{(tick - k0) / (now - t0):.0f} ticks/s" if now > t0 and tick > k0 else ""
    bar.set_postfix_str(rate, refresh=False)
    if sim_s > bar.n:
        bar.update(sim_s - bar.n)
    if redraw:
        bar.set_postfix_str(rate)


def run(opts: RunOptions, log: TextIO | None = None) -> dict[str, Any]:
    """Run one swarm; the summary dict (``interrupted: true`` and ``signal`` after Ctrl-C or
    SIGTERM during the run).

    Raises ConfigError (before anything starts), RunError or TransportError; every child is
    gone when it returns or raises, and a failed run's child logs are kept and named.
    """
    launcher = Launcher(opts, log)
    try:
        return launcher.run()
    except BaseException:
        launcher.teardown()
        if launcher._tmp is not None:
            kept = Path(tempfile.mkdtemp(prefix="mosquito-run-failed-"))
            for p in Path(launcher._tmp.name).glob("*"):
                try:
                    (kept / p.name).write_bytes(p.read_bytes())
                except OSError:
                    pass
            print(f"mosquito run: child logs kept in {kept}", file=launcher.log)
        raise
    finally:
        launcher.close()


def format_summary(s: dict[str, Any]) -> str:
    """The human-readable summary."""
    lines = [
        f"{s['scenario']}: {s['agents']} agents, seed {s['seed']}, {s['ticks']} ticks "
        f"({s['sim_time_s']:g} s simulated, {s['mode']})",
    ]
    per = s.get("intruders") or []
    if len(per) > 1:
        lines.append(f"{s.get('captured_count', 0)} of {len(per)} intruders captured")
        for o in per:
            how = (f"captured by guardian {o['capturer']} at t = {o['t_capture_s']:.2f} s"
                   if o["captured"] else "not captured")
            lines.append(f"  intruder {o['id']} ({o['strategy']}): {how}; closest approach "
                         f"{o['closest_approach_m']:.3f} m")
    else:
        if s.get("captured"):
            lines.append(f"captured by guardian {s['capturer']} at t = {s['t_capture_s']:.2f} s")
        else:
            lines.append("not captured")
        lines.append(f"closest approach to a guardian {s['closest_approach_m']:.3f} m, to O "
                     f"{s['closest_to_origin_m']:.3f} m")
    lost = s.get("agents_lost") or []
    before = " before the interruption" if s.get("interrupted") else ""
    lines.append(f"agents lost{before}: {', '.join(map(str, lost)) if lost else 'none'}; "
                 f"samples dropped: {s['samples_dropped']}")
    if s.get("ticks_per_s"):
        lines.append(f"{s['ticks_per_s']:.0f} ticks/s over {s['wall_s']:.1f} s "
                     f"(start-up {s['startup_s']:.1f} s)")
    if "record" in s:
        r = s["record"]
        lines.append(f"recorded {r.get('path')} ({r.get('written', '?')} messages written)")
    if s.get("interrupted"):
        lines.append(s.get("stop_reason") or "interrupted")
    return "\n".join(lines)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the launcher runs so that it tears down as after a Ctrl-C."""

    signal = "SIGTERM"


def signal_name(exc: KeyboardInterrupt) -> str:
    """The signal behind an interrupt: SIGTERM (`Terminated`), else SIGINT (a Ctrl-C)."""
    return getattr(exc, "signal", "SIGINT")


def _interrupt(*_args) -> None:
    raise Terminated  # SIGTERM tears down like Ctrl-C


def run_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito run`: run, print the summary (text or `--json`)."""
    signal.signal(signal.SIGTERM, _interrupt)
    opts = RunOptions(scenario=args.scenario, agents=args.agents, seed=args.seed,
                      duration=args.duration, realtime=args.realtime, record=args.record,
                      swarm=args.swarm, port=args.port, connect=args.connect,
                      listen=args.listen, zenoh_config=args.zenoh_config, logs=args.logs,
                      foxglove=args.foxglove, secure=args.secure, credentials=args.credentials,
                      faults=args.faults, intruders=args.intruders,
                      intruder_strategy=args.intruder_strategy, assignment=args.assignment,
                      progress=wanted(args.progress, json=args.json))
    summary = run(opts)
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print(format_summary(summary), flush=True)
    return 130 if summary.get("interrupted") else 0


def main(argv: list[str] | None = None) -> int:
    """`mosquito run ARGS...` as a function (tests and the README call it)."""
    from agent.cli import main as cli_main

    return cli_main(["run", *(sys.argv[1:] if argv is None else argv)])

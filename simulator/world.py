"""The world process: integrates the vehicles from the agents' commands and publishes poses.

It publishes poses exactly as the ground station publishes mocap (one `PoseCell` per occupied
cell, then a `Clock`, through `agent.pose_server.PoseServer`), owns the clock, and publishes the
ground truth (`Keys.event(kind)`): encounter, pursuit_start, escape, capture, agent_lost,
agent_rejoined, closest_approach and run_end (with the run's summary).

Lockstep (default): for each tick k, publish the cells of state k, then the clock listing the
occupied cells and the live guardians; wait for every live guardian's command for tick k; step.
The run is then a deterministic function of (scenario, seed, code), whatever the scheduling.
A guardian whose liveliness token disappears, or that has not answered for
`timing.agent_timeout_s`, is declared lost (event agent_lost): from then on it gets zero
acceleration (failsafe) and the world stops waiting for it. It rejoins from the next tick
(event agent_rejoined) once it shows life again: its token comes back (a restarted agent, a
client that reconnected after a cut link) or a command arrives from it. A token that merely
stayed up (a stalled process, a link cut for less than the Zenoh lease) is not enough. A world
that is stopping (SIGINT, SIGTERM) declares nobody lost: the agents' teardown is not a loss.

Faults (`--faults FILE`, `agent.faults`): the world publishes every fault as `event/fault` at
the tick it starts and ends, declares partitioned agents lost at once (reason "fault:
partition") and rejoins them when the window ends, and publishes frozen bodies at their held
pose (`agent.faults.freeze_cells`); the truth (dynamics, capture) moves on.

Real time (`--realtime`): the same messages at wall-clock pace dt; each tick uses the latest
command of each guardian; an agent silent for `agent_timeout_s` is lost.

Threads: Zenoh callbacks (indirect=False) decode commands and liveliness changes into state
guarded by one condition variable; the main thread waits on it once per tick.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections import Counter
from typing import Any, TextIO

import zenoh

from agent.config import Scenario
from agent.errors import WireError
from agent.faults import FaultPlan, freeze_cells, held_poses
from agent.keys import Keys
from agent.messages import Command, DropCounter, Event, encode
from agent.perception import Phase
from agent.pose_server import PoseServer
from simulator.model import TruthEvent, WorldModel

BLOCK = zenoh.CongestionControl.BLOCK


class World:
    """One simulated swarm's world on one Zenoh session."""

    def __init__(self, session: zenoh.Session, keys: Keys, scenario: Scenario, seed: int,
                 *, realtime: bool = False, log: TextIO | None = None,
                 faults: FaultPlan | None = None):
        self.session, self.keys, self.scenario = session, keys, scenario
        self.seed, self.realtime = int(seed), realtime
        self.log = sys.stderr if log is None else log  # bound at call time (not import)
        self.model = WorldModel(scenario, seed)
        self.n = scenario.swarm.n
        self.timeout = scenario.timing.agent_timeout_s
        self.drops = DropCounter()
        self.c: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.cond = threading.Condition()
        self.tokens: set[int] = set()
        self.live: set[int] = set(range(self.n))
        self.lost: dict[int, int] = {}
        """guardian id -> tick it was declared lost (currently lost)"""
        self.ever_lost: set[int] = set()
        self.rejoined: set[int] = set()
        self.heard: set[int] = set()
        """lost guardians that showed life since (a new token, or a command)"""
        self.faults = faults or FaultPlan()
        self.held_out: set[int] = set()
        """guardians a partition fault holds out at the current tick"""
        self._held: dict[int, tuple] = {}
        """frozen body -> (pos, vel) it keeps showing"""
        self.waiting_tick = -1
        self.cmds: dict[int, Command] = {}
        self.latest: dict[int, tuple[Command, float]] = {}
        self.stopping = False
        self.t_start = time.monotonic()
        self._event_pubs: dict[str, zenoh.Publisher] = {}
        self.server = PoseServer(session, keys, "world")
        self._subs = [
            session.declare_subscriber(keys.cmd_all(),
                                       zenoh.handlers.Callback(self._on_cmd, indirect=False)),
            session.liveliness().declare_subscriber(
                keys.alive_role("agent"), zenoh.handlers.Callback(self._on_alive, indirect=False),
                history=True),
        ]
        self.token = session.liveliness().declare_token(keys.alive("world", 0))

    # ---- Zenoh thread -------------------------------------------------------------------------
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        cmd = self.drops.decode_or_count("cmd", sample.payload.to_bytes())
        if cmd is None:
            return
        key = str(sample.key_expr)
        if key != self.keys.cmd(cmd.id):
            self.drops.count("wrong_id", "cmd", f"command of {cmd.id} on {key}")
            return
        with self.cond:
            self.latest[cmd.id] = (cmd, time.monotonic())
            if cmd.id in self.lost and cmd.tick >= self.lost[cmd.id]:
                self.heard.add(cmd.id)
            if cmd.tick == self.waiting_tick:
                self.cmds[cmd.id] = cmd
                if self.live <= self.cmds.keys():
                    self.cond.notify()
            elif cmd.tick < self.waiting_tick:
                self.c["late_commands"] += 1

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            _, (_, ident) = self.keys.parse(str(sample.key_expr))
            gid = int(ident)
        except (WireError, ValueError):
            return
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.tokens.add(gid)
                if gid in self.lost:
                    self.heard.add(gid)
            else:
                self.tokens.discard(gid)
            self.cond.notify()

    def stop(self, *_args) -> None:
        """Signal handler: finish the current tick, then end the run (run_end is published)."""
        self.stopping = True
        # notify without blocking inside a signal handler: a helper thread takes the lock
        threading.Thread(target=self._wake, daemon=True).start()

    def _wake(self) -> None:
        with self.cond:
            self.cond.notify_all()

    # ---- publishing ---------------------------------------------------------------------------
    def publish_event(self, ev: TruthEvent) -> None:
        pub = self._event_pubs.get(ev.kind)
        if pub is None:
            pub = self.session.declare_publisher(self.keys.event(ev.kind),
                                                 congestion_control=BLOCK)
            self._event_pubs[ev.kind] = pub
        pub.put(encode(Event(kind=ev.kind, tick=ev.tick, t=ev.t, src="world",
                                       data=ev.data)))
        self.published["event"] += 1
        if ev.kind in ("capture", "agent_lost", "agent_rejoined"):
            print(f"world: t = {ev.t:.2f} s: {ev.kind} {ev.data}", file=self.log)

    # ---- the run ------------------------------------------------------------------------------
    def wait_for_agents(self, timeout_s: float | None = None) -> bool:
        """Block until every guardian's liveliness token is up (False if stopped/timed out)."""
        want = set(range(self.n))
        print(f"world: waiting for {self.n} agents on {self.keys.alive_role('agent')}",
              file=self.log)
        deadline = None if not timeout_s else time.monotonic() + timeout_s
        with self.cond:
            while not want <= self.tokens and not self.stopping:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self.cond.wait(left if left is not None else 1.0)
        return not self.stopping

    def _mark_lost(self, ids: set[int], reason: str) -> list[TruthEvent]:
        out = []
        for gid in sorted(ids):
            self.live.discard(gid)
            self.heard.discard(gid)
            self.lost[gid] = self.model.tick
            self.ever_lost.add(gid)
            out.append(TruthEvent("agent_lost", self.model.tick, self.model.t,
                                  {"guardian": gid, "reason": reason}))
        return out

    def _rejoin(self) -> list[TruthEvent]:
        out = []
        back = set(self.lost) & self.tokens & (self.heard | self._partition_ended())
        for gid in sorted(back - self.held_out):
            del self.lost[gid]
            self.heard.discard(gid)
            self.live.add(gid)
            self.rejoined.add(gid)
            out.append(TruthEvent("agent_rejoined", self.model.tick, self.model.t,
                                  {"guardian": gid}))
        return out

    def _partition_ended(self) -> set[int]:
        """Guardians whose partition fault ended at the current tick."""
        k = self.model.tick
        return {a for a in self.faults.held_out(k - 1) if a not in self.held_out} if k else set()

    def _fault_tick(self) -> list[TruthEvent]:
        """(cond held) The faults due at this tick: events, partitions (lost/held out)."""
        m = self.model
        events = [TruthEvent("fault", m.tick, m.t, d) for d in self.faults.events_at(m.tick)]
        self.held_out = self.faults.held_out(m.tick)
        cut = (self.held_out & self.live)
        if cut:
            events += self._mark_lost(cut, "fault: partition")
        return events

    def _cells(self) -> list:
        """The pose cells to publish for this tick: the truth, with frozen bodies held."""
        cells = self.model.cells()
        if not self.faults:
            return cells
        frozen = self.faults.frozen(self.model.tick)
        for b in [b for b in self._held if b not in frozen]:
            del self._held[b]
        new = {b for b in frozen if b not in self._held}
        if new:
            self._held.update(held_poses(cells, new))
        return freeze_cells(cells, self._held, self.scenario.cell_size)

    def _collect_lockstep(self) -> tuple[dict[int, Command], list[TruthEvent]]:
        """Wait until every live guardian answered the current tick (or was declared lost)."""
        events: list[TruthEvent] = []
        deadline = time.monotonic() + self.timeout
        with self.cond:
            while not self.stopping:
                missing = self.live - self.cmds.keys()
                if not missing:
                    break
                gone = missing - self.tokens
                if gone:
                    events += self._mark_lost(gone, "liveliness token gone")
                    continue
                left = deadline - time.monotonic()
                if left <= 0:
                    events += self._mark_lost(missing, f"silent for {self.timeout} s")
                    break
                self.cond.wait(left)
            cmds = {i: c for i, c in self.cmds.items() if i in self.live}
        return cmds, events

    def _collect_realtime(self, until: float) -> tuple[dict[int, Command], list[TruthEvent]]:
        """Sleep to the next tick's wall-clock time; the latest command of each live guardian."""
        events: list[TruthEvent] = []
        with self.cond:
            while not self.stopping:
                left = until - time.monotonic()
                if left <= 0:
                    break
                self.cond.wait(left)
            now = time.monotonic()
            if not self.stopping:  # interrupted: the agents' teardown is not a loss
                gone = self.live - self.tokens
                if gone:
                    events += self._mark_lost(gone, "liveliness token gone")
                silent = {i for i in self.live
                          if now - self.latest.get(i, (None, self.t_start))[1] > self.timeout}
                if silent:
                    events += self._mark_lost(silent, f"silent for {self.timeout} s")
            cmds = {i: self.latest[i][0] for i in self.live if i in self.latest}
        self.c["stale_commands"] += sum(1 for c in cmds.values()
                                        if c.tick < self.model.tick)
        return cmds, events

    def run(self, start_timeout_s: float | None = None) -> dict[str, Any]:
        """Wait for the agents, run every tick of the scenario, publish run_end; the summary."""
        m = self.model
        self.server.serve(m.tick, m.t, m.cells())  # agents locate themselves in tick 0
        if not self.wait_for_agents(start_timeout_s):
            return self.finish(0.0, started=False)
        self.publish_event(TruthEvent("run_start", m.tick, m.t, {
            "agents": self.n, "seed": self.seed, "ticks": self.scenario.ticks,
            "realtime": self.realtime}))
        for ev in m.events:  # encounters at t = 0
            self.publish_event(ev)
        self.t_start = time.monotonic()
        for k in range(self.scenario.ticks):
            if self.stopping:
                break
            with self.cond:
                events = self._fault_tick() if self.faults else []
                events += self._rejoin()
                self.waiting_tick, self.cmds = k, {}
                live = sorted(self.live)
            self.server.publish(k, m.t, self._cells(), live)
            if self.realtime:
                cmds, lost = self._collect_realtime(self.t_start + (k + 1) * m.dt)
            else:
                cmds, lost = self._collect_lockstep()
            if self.stopping:  # interrupted: do not step on a partial set of commands
                for ev in events + lost:
                    self.publish_event(ev)
                break
            pursuit = {i: c.target for i, c in cmds.items() if c.phase == Phase.PURSUIT}
            events += lost
            events += m.step({i: c.acc for i, c in cmds.items()}, pursuit)
            for ev in events:
                self.publish_event(ev)
        return self.finish(time.monotonic() - self.t_start)

    def finish(self, wall_s: float, started: bool = True) -> dict[str, Any]:
        """Publish closest_approach and run_end; return the summary."""
        m = self.model
        if started:
            self.publish_event(m.closest_approach())
        published = dict(self.published)
        published.update(self.server.published)
        published["event"] = published.get("event", 0) + 1  # run_end itself
        summary = m.summary()
        summary.update({
            "started": started,
            "interrupted": self.stopping,
            "mode": "realtime" if self.realtime else "lockstep",
            "seed": self.seed,
            "agents": self.n,
            "agents_lost": sorted(self.ever_lost),
            "agents_rejoined": sorted(self.rejoined),
            "samples_dropped": self.drops.total,
            "dropped": dict(self.drops.counts),
            "late_commands": self.c["late_commands"],
            "stale_commands": self.c["stale_commands"],
            "fetches": dict(self.server.fetches),
            "published": published,
            "wall_s": wall_s,
            "ticks_per_s": m.tick / wall_s if wall_s > 0 else None,
        })
        self.publish_event(TruthEvent("run_end", m.tick, m.t, summary))
        return summary

    def close(self) -> None:
        self.token.undeclare()
        for sub in self._subs:
            sub.undeclare()
        self.server.close()


def main(args) -> int:
    """`python -m simulator` / `mosquito world` with parsed arguments."""
    from agent.config import load_scenario
    from agent.transport import session_from_args

    overrides: dict[str, Any] = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.agents is not None:
        overrides["swarm.n"] = args.agents
    if args.duration is not None:
        overrides["timing.duration_s"] = args.duration
    scenario = load_scenario(args.config, overrides)
    faults = None
    if getattr(args, "faults", None):
        from agent.faults import load_faults

        faults = load_faults(args.faults, scenario)
    keys = Keys(args.swarm)
    session = session_from_args(args)
    world = None
    summary: dict[str, Any] = {}
    try:
        world = World(session, keys, scenario, scenario.seed, realtime=args.realtime,
                      faults=faults)
        signal.signal(signal.SIGINT, world.stop)
        signal.signal(signal.SIGTERM, world.stop)
        summary = world.run(args.start_timeout)
        print(json.dumps(summary), flush=True)
    finally:
        if world is not None:
            world.close()
        session.close()
    return 0 if summary.get("started") else 1

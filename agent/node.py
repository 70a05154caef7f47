"""The guardian agent process: range-limited subscriptions -> perception -> eq. (13) -> command.

One process per guardian; it shares state with nobody except through Zenoh, and imports only
`agent.*`, so it runs unchanged on a vehicle's onboard computer. Per tick k (a world tick in
simulation, a mocap frame on hardware; the same code path):

1. Pose cells arrive only from the 3 x 3 block of cells around the cell the guardian occupied
   at its last tick (`neighbourhood`): the transport never delivers a body it could not
   perceive. A sample from any other cell is counted (`out_of_range_samples`, must stay 0).
2. The clock message of tick k lists the occupied cells. The tick is complete once every
   occupied subscribed cell has arrived (cells may arrive after the clock).
3. If the sense disk around its own position needs a cell it is not subscribed to (a jump of
   more than (cell_margin - 1) * sense_range in one tick), or its own cell is not among them, it
   fetches those cells of tick k from the pose source's queryable and counts them
   (`cells_fetched`); it never proceeds silently without them.
4. `agent.controller.decide` applies (A1), (A2) and eq. (13); the command goes out with its
   provenance: the (cx, cy, tick) of every cell used, the (A2) memory before the tick, the live
   parameters in force.
5. It re-declares its subscriptions around its new cell (`resubscribes`).

Threads: the pose and clock callbacks (indirect=False, on Zenoh's thread) decode each sample and
file it into the tick assembly under a lock. The callback that completes a tick acts on it there
and then (steps 4 and 1's counting), when the tick needs nothing that blocks: its own pose and
every cell its sense disk needs have arrived, its clock is fresh (under half a tick old: an
agent that falls behind acts on the newest tick and skips older ones), no re-subscription is
pending, no parameter or `run_end` sample waits on the queue, no fault plan is loaded.
Otherwise, and for everything that blocks (fetches, re-declaring subscriptions, injected
stalls), it wakes the processing thread (the main thread) through a queue; parameter and
`run_end` samples go on that queue raw. Either way exactly one thread acts on a tick, under the
lock, and the decision is the same function of the same inputs (docs/runtime.md, "The hot path":
acting on Zenoh's thread saves the hand-off of every tick to another thread). A readiness
liveliness token `alive/agent/<id>` is declared after the subscribers. Status goes out every
`timing.status_every` ticks, on every phase change and at exit (SIGINT, SIGTERM, the world's
`run_end` event).

Faults (`--faults FILE`, `agent.faults`): the agent applies its own part of the schedule, keyed
on ticks: pose samples dropped (the tick completes without them and they are never fetched:
the command names only the inputs it got), pose and clock samples delayed, every sample of a
partition window withheld, a stall (sleep) before deciding, a kill (SIGKILL of itself) when the
tick arrives. Counted in `fault_dropped`, `fault_delayed`, `fault_partitioned`.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from typing import NamedTuple, TextIO

import numpy as np
import zenoh

from agent.assembly import TickAssembler, usable_bodies
from agent.cells import Cell, cell_of, cells_for_disk, neighbourhood
from agent.config import Scenario
from agent.controller import MemoryState, decide, fail_safe
from agent.errors import ConfigError
from agent.faults import FaultPlan
from agent.keys import Keys, fetch_parameters
from agent.live import LiveParams
from agent.messages import Clock, Command, DropCounter, PoseCell, Status, encode
from agent.perception import Phase

READY, PARAM, END, STOP, RESUBSCRIBE = range(5)

#: every counter a status carries (always present), besides dropped_<reason|topic>, param_seq
#: (the last live parameter applied) and param_refused_seq (the last one refused)
COUNTERS = (
    "received",  # pose samples delivered by the cell subscriptions
    "clocks",  # clock messages received
    "out_of_range_samples",  # pose samples from a cell outside the 3 x 3 block: must stay 0
    "stale_samples", "stale_clocks",  # of a tick already acted on (dropped)
    "hidden_identities",  # sum over ticks of bodies perceived whose identity (A2) was withheld
    "resubscribes",  # border crossings that re-declared the cell subscriptions
    "cells_fetched",  # cells fetched from the pose source after a jump (or to find itself)
    "cells_late",  # subscribed cells fetched because they had not arrived late_after_s after
    "fetch_failed", "own_pose_missing", "ticks_dropped",  # faults: inputs that never came
    "untracked_bodies", "own_pose_untracked",  # mocap valid flag False: left out / fail safe
    "published", "ticks", "ticks_skipped",  # commands out; ticks acted on; older ticks skipped
    "params_applied", "params_rejected",  # live parameters
    "dropped",  # samples dropped as malformed, from a future schema or inconsistent
    "fault_dropped", "fault_delayed", "fault_partitioned",  # injected faults (agent.faults)
)
BLOCK = zenoh.CongestionControl.BLOCK


class _Plan(NamedTuple):
    """What one tick needs (`AgentNode._plan`)."""

    cells: dict[Cell, PoseCell]
    """the tick's cells at hand (fetched ones are added to it)"""
    own: PoseCell | None
    """the cell holding the guardian's own pose, None if not among them"""
    pos: np.ndarray | None
    """its own position [m]"""
    needed: frozenset[Cell]
    """occupied cells its sense disk reaches, less dropped ones, plus its own"""
    missing: frozenset[Cell]
    """needed cells not at hand"""


class AgentNode:
    """One guardian on one Zenoh session."""

    def __init__(self, session: zenoh.Session, keys: Keys, gid: int, scenario: Scenario,
                 *, fetch_timeout_s: float = 2.0, late_after_s: float = 0.3,
                 log: TextIO | None = None, faults: FaultPlan | None = None):
        self.session, self.keys, self.gid, self.scenario = session, keys, int(gid), scenario
        self.fetch_timeout_s = fetch_timeout_s
        self.late_after_s = late_after_s
        self.log = sys.stderr if log is None else log  # bound at call time (not import)
        self.cell_size = scenario.cell_size
        self.sense_range = scenario.sense_range
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.lock = threading.RLock()
        """guards what the Zenoh callbacks touch (asm, drops, rx, subscribed, _accepting) and
        acting on a tick (memory, counters, live parameters); reentrant: a tick acted on in a
        callback publishes its status, which reads the counters"""
        self.drops = DropCounter()
        self.rx: Counter[str] = Counter()
        """counters kept by the Zenoh callbacks (under the lock)"""
        self.c: Counter[str] = Counter()
        """counters kept by the processing thread"""
        self._woken = False
        """a READY is queued for the main thread (or it is acting): no tick is acted on inline"""
        self._resubscribing = False
        """a RESUBSCRIBE is queued: ticks wait for the main thread until it is done"""
        self._closed = False
        """the processing loop has ended: no more ticks are acted on"""
        self._queued = 0
        """parameter and run_end samples queued, not yet handled: a tick completed meanwhile
        waits its turn on the queue (items are handled in arrival order, as ever)"""
        self.fresh_ns = int(scenario.timing.dt * 1e9 / 2)
        """a tick is acted on in the callback only while its clock is younger than this (half
        a tick): an agent that falls behind (real time, overloaded) leaves its ticks to the
        processing thread, so that the callbacks keep filing newer samples meanwhile and it
        acts on the newest tick, skipping older ones, as it always did"""
        self.asm = TickAssembler()
        self.memory = MemoryState()
        self.live = LiveParams.of(scenario)
        self.law = self.live.law(scenario)
        self._gains: dict[str, float] = {}
        self.refused_seq = 0
        self.phase = Phase.SWARMING
        self.tick = -1
        self.subscribed: frozenset[Cell] = frozenset()
        self._cell: Cell | None = None
        self._accepting: frozenset[Cell] = frozenset()
        self._subs: dict[Cell, zenoh.Subscriber] = {}
        self._fixed: list = []
        self.end_reason = ""
        self._router_up = True
        """whether the session had a router at the last idle check (`_watch_router`)"""
        self.faults = faults or FaultPlan()
        self._fault_dropped: dict[int, set[Cell]] = {}
        """tick -> cells whose sample a drop fault took (under the lock)"""
        self._stalls = list(self.faults.stalls(self.gid))
        self._kill_tick = self.faults.kill_tick(self.gid)

    # ---- Zenoh thread: decode and assemble under the lock, wake the main thread once a tick --
    def _on_pose(self, sample: zenoh.Sample) -> None:
        self.pose_in(self.keys.pose_cell(str(sample.key_expr)), sample.payload.to_bytes())

    def pose_in(self, cell: Cell, payload: bytes) -> None:
        """A pose sample of `cell` (from its subscription): decode, file, maybe act."""
        with self.lock:
            self.rx["received"] += 1
            if cell not in self._accepting:
                self.rx["out_of_range_samples"] += 1
                return
            pc = self.drops.decode_or_count("pose", payload)
            if pc is None:
                return
            if pc.cell != cell:
                self.drops.count("wrong_cell", "pose",
                                 f"pose key cell {cell} carries cell {pc.cell}")
                return
            if self.faults and self._fault_pose(pc):
                return
            self._file_pose(pc)

    def _file_pose(self, pc: PoseCell) -> None:
        """(lock held) A decoded pose sample reaches the tick assembly."""
        if not self.asm.add_cell(pc):
            self.rx["stale_samples"] += 1
        else:
            self._signal_if_ready()

    def _fault_pose(self, pc: PoseCell) -> bool:
        """(lock held) Apply partition, drop and delay faults; True if the sample is taken."""
        f, tick = self.faults, pc.tick
        if f.partitioned(self.gid, tick):
            self.rx["fault_partitioned"] += 1
            return True
        if f.drops(self.gid, tick, pc.cell):
            self.rx["fault_dropped"] += 1
            if tick > self.asm.last:  # the tick completes without it, and it is not fetched
                self._fault_dropped.setdefault(tick, set()).add(pc.cell)
                self._file_pose(pc)
            return True
        late = f.delay(self.gid, tick, pc.cell)
        if late > 0:
            self.rx["fault_delayed"] += 1
            self._later(late, self._file_pose, pc)
            return True
        return False

    def _later(self, seconds: float, fn, item) -> None:
        def run() -> None:
            with self.lock:
                fn(item)
        timer = threading.Timer(seconds, run)
        timer.daemon = True
        timer.start()

    def _on_clock(self, sample: zenoh.Sample) -> None:
        self.clock_in(sample.payload.to_bytes())

    def clock_in(self, payload: bytes) -> None:
        """A clock sample: decode, file, maybe act."""
        with self.lock:
            clock = self.drops.decode_or_count("clock", payload)
            if clock is None:
                return
            self.rx["clocks"] += 1
            if self.faults:
                if self.faults.partitioned(self.gid, clock.tick):
                    self.rx["fault_partitioned"] += 1
                    return
                late = self.faults.delay(self.gid, clock.tick, None)
                if late > 0:
                    self.rx["fault_delayed"] += 1
                    self._later(late, self._file_clock, clock)
                    return
            self._file_clock(clock)

    def _file_clock(self, clock: Clock) -> None:
        """(lock held) A decoded clock reaches the tick assembly."""
        if not self.asm.add_clock(clock, time.monotonic()):
            self.rx["stale_clocks"] += 1
        else:
            self._signal_if_ready()

    def _signal_if_ready(self) -> None:
        """(lock held) Act on a complete tick now if nothing about it blocks; otherwise wake the
        processing thread (once)."""
        if not self.subscribed or self._woken or self._closed:
            return
        clock = self.asm.ready(self.subscribed)
        if clock is None:
            return
        if (not self.faults and not self._resubscribing and not self._queued
                and time.time_ns() - clock.stamp < self.fresh_ns):
            plan = self._plan(clock, self.asm.frames.get(clock.tick, {}))
            if plan.own is not None and not plan.missing:
                self._take(clock)
                cell, status_due = self._finish(clock, plan)
                if cell is not None:  # declaring subscribers is for the processing thread,
                    self._resubscribing = True  # and the status tells the new block
                    self.q.put((RESUBSCRIBE, (cell, status_due)))
                elif status_due:
                    self.publish_status()
                return
        self._woken = True
        self.q.put((READY, b""))

    def _on(self, kind: int):
        def cb(sample: zenoh.Sample) -> None:
            with self.lock:
                self._queued += 1
                self.q.put((kind, sample.payload.to_bytes()))
        return zenoh.handlers.Callback(cb, indirect=False)

    def stop(self, *_args) -> None:
        """Signal-safe: ask the processing loop to finish (final status, clean exit)."""
        self.q.put((STOP, b""))

    # ---- set-up -------------------------------------------------------------------------------
    def _declare_fixed(self) -> None:
        s, k = self.session, self.keys
        self._cmd_pub = s.declare_publisher(k.cmd(self.gid), congestion_control=BLOCK)
        self._status_pub = s.declare_publisher(k.status(self.gid), congestion_control=BLOCK)
        self._fixed = [
            s.declare_subscriber(k.clock(),
                                 zenoh.handlers.Callback(self._on_clock, indirect=False)),
            s.declare_subscriber(k.param_all(), self._on(PARAM)),
            s.declare_subscriber(k.event("run_end"), self._on(END)),
        ]

    def locate(self) -> Cell | None:
        """Find the own cell by a fetch (the pose source may not be up yet: retry)."""
        said = False
        while True:
            cells = self.fetch(None, body=self.gid, count=False)
            for pc in cells:
                if self.gid in pc.ids:
                    return pc.cell
            if not said:
                print(f"agent {self.gid}: waiting for a pose source on {self.keys.pose_all()}",
                      file=self.log)
                said = True
            try:
                item = self.q.get(timeout=0.2)
            except queue.Empty:
                continue
            if not self._handle(item):
                return None

    def resubscribe(self, cell: Cell) -> None:
        """Subscribe to the 3 x 3 cells around `cell` (declare new ones, then drop old ones)."""
        if cell == self._cell:
            return
        self._cell = cell
        new = neighbourhood(cell)
        if new == self.subscribed:
            return
        old = self.subscribed
        with self.lock:
            self._accepting = old | new
        for c in sorted(new - old):  # never call Zenoh with the lock held
            self._subs[c] = self.session.declare_subscriber(
                self.keys.pose(*c), zenoh.handlers.Callback(self._on_pose, indirect=False))
        for c in sorted(old - new):
            self._subs.pop(c).undeclare()
        with self.lock:
            self._accepting = new
            self.subscribed = new
        if old:
            self.c["resubscribes"] += 1

    # ---- processing thread --------------------------------------------------------------------
    def _handle(self, item: tuple) -> bool:
        """One queued item; False when the loop must end."""
        kind, payload = item
        if kind == READY:
            with self.lock:  # _woken stays True while this thread acts: no tick is acted on inline
                clock = self.asm.ready(self.subscribed)
                if clock is None:
                    self._woken = False
                    return True
                cells = self._take(clock)
                dropped = self._fault_dropped.pop(clock.tick, set())
                for k in [k for k in self._fault_dropped if k < clock.tick]:
                    del self._fault_dropped[k]
            if self._kill_tick is not None and clock.tick >= self._kill_tick:
                print(f"agent {self.gid}: fault: killed at tick {clock.tick}", file=self.log,
                      flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
            for c in dropped:
                cells.pop(c, None)
            self.act(clock, cells, frozenset(dropped))
            with self.lock:
                self._woken = False
                self._signal_if_ready()
        elif kind == RESUBSCRIBE:
            cell, status_due = payload
            self.resubscribe(cell)
            if status_due:
                self.publish_status()
            with self.lock:
                self._resubscribing = False
                self._signal_if_ready()
        elif kind == PARAM:
            with self.lock:  # never between a tick's decision and its command
                self._apply_param(payload)
                self._queued -= 1
                self._signal_if_ready()
        elif kind == END:
            with self.lock:
                self._queued -= 1
                ev = self.drops.decode_or_count("event", payload)
            if ev is not None:
                self.end_reason = "run_end"
                return False
        elif kind == STOP:
            self.end_reason = self.end_reason or "signal"
            return False
        return True

    def _apply_param(self, payload: bytes) -> None:
        """(lock held) A live parameter sample: apply it or refuse it."""
        p = self.drops.decode_or_count("param", payload)
        if p is None:
            return
        try:
            self.live = self.live.applied(self.scenario, p.name, p.value, p.seq)
        except ConfigError as exc:
            self.c["params_rejected"] += 1
            self.refused_seq = p.seq
            print(f"agent {self.gid}: live parameter refused: {exc}", file=self.log)
            self.publish_status()  # tells `mosquito param` at once
            return
        self.law = self.live.law(self.scenario)
        self._gains = dict(self.live.gains)
        self.c["params_applied"] += 1
        self.publish_status()  # tells `mosquito param` it arrived

    def fetch(self, tick: int | None, cells=None, body: int | None = None,
              count: bool = True) -> list[PoseCell]:
        """Cells of `tick` from the pose source's queryable (blocking this thread only)."""
        params = fetch_parameters(tick, cells, body)
        out = []
        try:
            replies = self.session.get(f"{self.keys.pose_all()}?{params}",
                                       timeout=self.fetch_timeout_s)
            for reply in replies:
                if reply.ok is None:
                    continue
                key_cell = self.keys.pose_cell(str(reply.ok.key_expr))
                payload = reply.ok.payload.to_bytes()
                with self.lock:
                    pc = self.drops.decode_or_count("pose", payload)
                if pc is not None and pc.cell == key_cell and (tick is None or pc.tick == tick):
                    out.append(pc)
        except zenoh.ZError as exc:
            print(f"agent {self.gid}: fetch {params} failed: {exc}", file=self.log)
        if count:
            self.c["cells_fetched"] += len(out)
        return out

    def _take(self, clock: Clock) -> dict[Cell, PoseCell]:
        """(lock held) The cells of tick `clock.tick`, out of the assembly (older ticks skipped)."""
        skipped = self.asm.skipped
        cells = dict(self.asm.take(clock.tick))
        self.c["ticks_skipped"] += self.asm.skipped - skipped
        return cells

    def _plan(self, clock: Clock, cells: dict[Cell, PoseCell],
              dropped: frozenset[Cell] = frozenset()) -> _Plan:
        """Which cells tick `clock.tick` needs and which of them are missing (no fetch)."""
        own = next((pc for pc in cells.values() if self.gid in pc.ids), None)
        if own is None:
            return _Plan(cells, None, None, frozenset(), frozenset())
        pos = own.positions[own.ids.index(self.gid)]
        needed = set(cells_for_disk(pos, self.sense_range, self.cell_size))
        needed = ((needed & set(clock.cells)) - dropped) | {own.cell}
        return _Plan(cells, own, pos, frozenset(needed), frozenset(needed - cells.keys()))

    def act(self, clock: Clock, cells: dict[Cell, PoseCell],
            dropped: frozenset[Cell] = frozenset()) -> None:
        """Decide and publish tick `clock.tick` from its assembled (and fetched) cells; cells
        a fault `dropped` are neither used nor fetched (only the own cell is looked for).
        (processing thread: it may fetch, stall and re-subscribe)"""
        while self._stalls and clock.tick >= self._stalls[0][0]:
            _, seconds = self._stalls.pop(0)
            print(f"agent {self.gid}: fault: stalled {seconds:g} s at tick {clock.tick}",
                  file=self.log, flush=True)
            time.sleep(seconds)  # the injected fault itself
        plan = self._plan(clock, cells, dropped)
        if plan.own is None:  # jumped beyond the subscribed block: find itself
            for pc in self.fetch(clock.tick, body=self.gid):
                cells[pc.cell] = pc
            plan = self._plan(clock, cells, dropped)
        if plan.own is None:
            self.c["own_pose_missing"] += 1
        elif plan.missing:
            for pc in self.fetch(clock.tick, sorted(plan.missing)):
                cells[pc.cell] = pc
            if plan.needed - cells.keys():
                self.c["fetch_failed"] += 1
        with self.lock:
            cell, status_due = self._finish(clock, plan)
        if cell is not None:
            self.resubscribe(cell)
        if status_due:
            self.publish_status()

    def _finish(self, clock: Clock, plan: _Plan) -> tuple[Cell | None, bool]:
        """(lock held) Decide tick `clock.tick` from the planned cells and publish the command;
        return the cell to re-subscribe around if the guardian left its cell (else None) and
        whether a status is due. The caller re-subscribes, then publishes the status (so that
        it shows the new block, as `mosquito verify` re-derives it): the processing thread
        (`act`) itself, the callback that completed the tick (`_signal_if_ready`) through the
        processing thread when there is a re-subscription, else at once."""
        cells = plan.cells
        used = [cells[c] for c in sorted(plan.needed) if c in cells]
        before = self.memory
        bodies, untracked = usable_bodies(used)
        if untracked:
            self.c["untracked_bodies"] += len(untracked)
        if self.gid in untracked:  # mocap lost this vehicle: fail safe (zero acceleration)
            self.c["own_pose_untracked"] += 1
            d = fail_safe(before)
        else:
            d = decide(self.gid, bodies, before, self.scenario, self.law)
        cmd = Command(
            id=self.gid, tick=clock.tick, t=clock.t, acc=(float(d.acc[0]), float(d.acc[1])),
            phase=int(d.phase), target=d.state.target,
            inputs=tuple((pc.cell[0], pc.cell[1], pc.tick) for pc in used),
            known_in=tuple(sorted(before.known)), target_in=before.target,
            param_seq=self.live.seq, h_des=self.live.h_des, gains=self._gains)
        self._cmd_pub.put(encode(cmd))
        self.c["published"] += 1
        self.c["ticks"] += 1
        self.c["hidden_identities"] += d.hidden
        self.memory, self.tick = d.state, clock.tick
        # a status on every phase change, and on a switch of target (several intruders)
        changed = d.phase != self.phase or d.state.target != before.target
        self.phase = d.phase
        status_due = changed or clock.tick % self.scenario.timing.status_every == 0
        cell = None if plan.pos is None else cell_of(plan.pos, self.cell_size)
        return (None if cell == self._cell else cell), status_due

    def counters(self) -> dict[str, int]:
        out = dict.fromkeys(COUNTERS, 0)
        with self.lock:
            out.update(self.rx)
            out.update(self.drops.counts)
            out["dropped"] = self.drops.total
        out.update(self.c)
        out["param_seq"] = self.live.seq
        out["param_refused_seq"] = self.refused_seq
        return {k: int(v) for k, v in out.items()}

    def publish_status(self) -> Status:
        counters = self.counters()
        st = Status(id=self.gid, tick=self.tick, phase=int(self.phase),
                         target=self.memory.target, cells=tuple(sorted(self.subscribed)),
                         counters=counters)
        self._status_pub.put(encode(st))
        return st

    def _late_cells(self) -> float | None:
        """Fetch cells of a tick that waited too long; return seconds until the next check."""
        with self.lock:
            waiting = self.asm.oldest_waiting()
            if waiting is None:
                return None
            clock, since = waiting
            left = since + self.late_after_s - time.monotonic()
            if left > 0:
                return left
            missing = self.asm.missing(clock.tick, self.subscribed)
        fetched = self.fetch(clock.tick, sorted(missing), count=False)
        with self.lock:
            for pc in fetched:
                self.asm.add_cell(pc)
            self.c["cells_late"] += len(fetched)
            if self.asm.missing(clock.tick, self.subscribed):  # the source lost it: give up
                self.asm.take(clock.tick)
                self.c["ticks_dropped"] += 1
            self._signal_if_ready()
        return None

    def _watch_router(self) -> None:
        """(idle: no tick for a second) Say when the router is lost and when it is back.

        Zenoh reconnects a client by itself and re-declares its subscribers and token
        (`agent.transport.CLIENT_RETRY`); meanwhile no tick arrives, so no command goes out,
        and the pose source's side holds this vehicle's failsafe (docs/runtime.md, "Who ends
        with whom")."""
        up = bool(self.session.info.routers_zid())
        if up == self._router_up:
            return
        self._router_up = up
        if up:
            print(f"agent {self.gid}: router back, answering ticks again", file=self.log,
                  flush=True)
        else:
            print(f"agent {self.gid}: router lost: no ticks, no commands (failsafe on the pose "
                  f"source's side); reconnecting", file=self.log, flush=True)

    def run(self) -> dict[str, int]:
        """Locate, subscribe, announce readiness, then act on every tick until stopped."""
        self._declare_fixed()
        cell = self.locate()
        if cell is None:
            return self.counters()
        self.resubscribe(cell)
        token = self.session.liveliness().declare_token(self.keys.alive("agent", self.gid))
        print(f"agent {self.gid}: ready in cell {cell}, subscribed to "
              f"{len(self.subscribed)} cells", file=self.log)
        try:
            running = True
            while running:
                try:
                    item = self.q.get(timeout=self._late_cells() or 1.0)
                except queue.Empty:
                    self._watch_router()
                    continue
                running = self._handle(item)
                if not self._router_up:  # ticks again: say so once
                    self._watch_router()
        finally:
            with self.lock:
                self._closed = True
                self.publish_status()
            token.undeclare()
        return self.counters()


def main(args) -> int:
    """`python -m agent` / `mosquito agent` with parsed arguments (see agent/__main__.py)."""
    from agent.config import load_scenario
    from agent.transport import session_from_args

    overrides = {"seed": args.seed} if args.seed is not None else {}
    scenario = load_scenario(args.config, overrides)
    keys = Keys(args.swarm)
    faults = None
    if getattr(args, "faults", None):
        from agent.faults import load_faults

        faults = load_faults(args.faults, scenario)
    session = session_from_args(args)
    try:
        node = AgentNode(session, keys, args.id, scenario, faults=faults)
        signal.signal(signal.SIGINT, node.stop)
        signal.signal(signal.SIGTERM, node.stop)
        counters = node.run()
        print(json.dumps({"agent": args.id, "end": node.end_reason or "no pose source",
                          "tick": node.tick, "counters": counters}), flush=True)
    finally:
        session.close()
    return 0


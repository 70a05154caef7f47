"""Part 2 of `logs.verify`: each guardian's run again, command by command, then its statuses.

`_Guardian` follows the agent's own code path tick by tick: the cells it needed, the live
parameters in force, the (A2) memory chain, `agent.controller.decide`, and each status it
published. `check_guardians` runs several at once; `AgentChecks` runs them all, in forked
workers while the caller goes on with the frames and the world.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Any

from agent.assembly import usable_bodies
from agent.cells import Cell, cell_of, cells_for_disk, neighbourhood
from agent.controller import MemoryState, decide, fail_safe
from agent.errors import ConfigError
from agent.live import LiveParams
from agent.messages import Command, Status
from agent.perception import Phase
from logs.run import Run, Sample
from logs.verify.index import Frames, _last_int, _statuses_by_guardian, commands_by_key, frames_of
from logs.verify.report import _bits, _feq, _mismatch


def _fold(scenario, live, params: list, upto: int):
    """`live` with every recorded parameter of seq in (live.seq, upto] applied in receive
    order, as an agent applies them (`agent.live.LiveParams.applied`; a refused one is
    skipped); and how many were applied."""
    n = 0
    for p in params:
        if live.seq < p.seq <= upto:
            try:
                live = live.applied(scenario, p.name, p.value, p.seq)
            except ConfigError:
                continue
            n += 1
    return live, n


def _same_gains(a: dict, b) -> bool:
    return a.keys() == b.keys() and all(_bits(float(a[k])) == _bits(float(b[k])) for k in a)


def _cmd_tick(cmd: Command, fr: Frames) -> int:
    """The tick a command was computed for: its `tick`, unless both its time and its inputs
    (or one of them, the other silent) name another."""
    k = cmd.tick
    if (k * fr.dt if fr.world else fr.time(k)) == cmd.t:  # the time agrees: the tick is right
        return k
    witnesses = []
    j = fr.tick_of(cmd.t)
    if j is not None:
        witnesses.append(j)
    ticks = {i[2] for i in cmd.inputs}
    if len(ticks) == 1:
        witnesses.append(next(iter(ticks)))
    if witnesses and k not in witnesses and len(set(witnesses)) == 1:
        return witnesses[0]
    return k


@dataclass(slots=True)
class _Step:
    """What one command left behind, for the statuses after it."""

    tick: int
    phase: int
    target: int | None
    cell: Cell | None
    hidden: int | None
    resubscribes: int
    untracked: int
    own_untracked: int
    live: Any
    applied: int
    param_seq: int


class _Guardian:
    """Guardian `gid`'s run again, command by command, then its statuses."""

    def __init__(self, gid: int, fr: Frames, scenario) -> None:
        self.gid, self.fr, self.scenario = gid, fr, scenario
        self.bodies = fr.bodies
        self.sense_range, self.cell_size = scenario.sense_range, scenario.cell_size  # as the agent
        self.live = LiveParams.of(scenario)  # as agent.node.AgentNode starts
        self.law = self.live.law(scenario)
        self.applied = 0
        self.mem: Any = MemoryState()
        """the (A2) memory before the next command (None: unknown, after an unverifiable one)"""
        self.prev_tick = -1
        self.cell: Cell | None = None
        """the cell of its last own position: its subscribed block is the 3 x 3 around it"""
        self.first_cell: Cell | None = None
        self.hidden: int | None = 0
        self.resubscribes = self.untracked = self.own_untracked = 0
        self.steps: list[_Step] = []
        self.tentative: list[tuple[int, str, dict]] = []
        """commands short of cells they needed (a failed fetch, or the own pose not found),
        accepted if the statuses count as many (fetch_failed, own_pose_missing)"""
        self.checked = self.unverifiable = 0
        self.mismatches: list[dict] = []
        self.recomputed: dict[tuple[int, int], tuple] = {}
        self.statuses_checked = self.statuses_unverifiable = 0

    def _miss(self, key, tick, fld, recorded, recomputed, inputs=(), kind="command",
              extra: tuple = ()) -> dict:
        m = _mismatch(kind, key, tick, fld, recorded, recomputed, inputs,
                      self._deps(extra) if kind == "command" else frozenset())
        self.mismatches.append(m)
        return m

    def _deps(self, extra: tuple = ()) -> frozenset:
        """What the current command was computed from: the pose cells it names and those it
        needed, and its tick's clock (attribution)."""
        cmd, k = self._cur
        return frozenset(cmd.inputs) | frozenset(extra) | {("clock", k)}

    # ---- one command ----------------------------------------------------------------------
    def command(self, key: str, cmd: Command) -> None:
        fr, gid = self.fr, self.gid
        k = _cmd_tick(cmd, fr)
        self._cur = (cmd, k)
        if _last_int(key) != cmd.id:
            self._miss(key, k, "id", cmd.id, gid)
        if k != cmd.tick:
            self._miss(key, k, "tick", cmd.tick, k)
        elif k <= self.prev_tick:
            self._miss(key, k, "tick", cmd.tick, f"after {self.prev_tick}")
        if fr.gaps and k > self.prev_tick + 1:
            self.mem = None  # its commands in between may be in the lost part
        self.prev_tick = max(self.prev_tick, k)
        t = k * fr.dt if fr.world else fr.time(k)  # Frames.time, inline (hot)
        if t is not None and not _feq(t, cmd.t):
            self._miss(key, k, "t", cmd.t, t)
        self._params(key, k, cmd)
        before = self._memory(key, k, cmd)
        used = self._inputs(key, k, cmd)
        self._decide(key, k, cmd, used, before)

    def _params(self, key: str, k: int, cmd: Command) -> None:
        s = cmd.param_seq
        if s > self.live.seq:
            live, n = _fold(self.scenario, self.live, self.fr.params, s)
            if live.seq != s:
                self._miss(key, k, "param_seq", s, live.seq)
            if live is not self.live:
                self.live, self.law = live, live.law(self.scenario)
                self.applied += n
        elif s < self.live.seq:
            self._miss(key, k, "param_seq", s, self.live.seq)
        h = self.live.h_des
        if (h is None) != (cmd.h_des is None) or (h is not None and not _feq(h, cmd.h_des)):
            self._miss(key, k, "h_des", cmd.h_des, h)
        if (cmd.gains or self.live.gains) and not _same_gains(cmd.gains, self.live.gains):
            self._miss(key, k, "gains", cmd.gains, dict(self.live.gains))

    def _memory(self, key: str, k: int, cmd: Command):
        if self.mem is None:  # after an unverifiable or mismatched decision: as it names it
            return MemoryState(frozenset(cmd.known_in), cmd.target_in)
        known = tuple(sorted(self.mem.known))
        if cmd.known_in != known:
            self._miss(key, k, "known_in", list(cmd.known_in), list(known))
        if cmd.target_in != self.mem.target:
            self._miss(key, k, "target_in", cmd.target_in, self.mem.target)
        return self.mem

    def _own(self, k: int) -> tuple[Cell | None, Any]:
        """The cell and position [m] the pose source gave this guardian at tick k."""
        at = self.fr.where.get((k, self.gid))
        if at is None:
            return None, None
        return at[0], self.bodies[at[1]].pos[at[2]]

    def _expected(self, k: int, own: Cell | None, pos) -> tuple | None:
        """The inputs the agent names at tick k (agent.node.AgentNode.act): the occupied cells
        of its sense disk around its own position, without those a drop fault took from its
        subscribed block, with its own cell; None if the log cannot tell (no clock)."""
        clock = self.fr.clock_at.get(k)
        if clock is None:
            return None
        if own is None:
            return ()  # the source does not hold it: the agent cannot find itself
        occupied = self.fr.occupied(k, clock)
        needed = cells_for_disk(pos, self.sense_range, self.cell_size)
        needed = needed & occupied
        if self.fr.faults:
            needed = needed - self._dropped(k, occupied, own, block=True)
        needed |= {own}
        return tuple([(cx, cy, k) for cx, cy in sorted(needed)])

    def _dropped(self, k: int, occupied: set, own: Cell, block: bool) -> set:
        plan = self.fr.faults
        if not plan:
            return set()
        cells = occupied
        if block:
            cells = occupied & neighbourhood(self.cell if self.cell is not None else own)
        return {c for c in cells if plan.drops(self.gid, k, c)}

    def _inputs(self, key: str, k: int, cmd: Command) -> tuple:
        """Compare the named inputs with the ones recomputed; the inputs to decide on. Then
        the subscribed block moves to the own cell (`AgentNode.resubscribe`)."""
        own, pos = self._own(k)
        expected = self._expected(k, own, pos)
        used = rec = cmd.inputs
        if expected is not None and rec != expected:
            m = _mismatch("command", key, k, "inputs", [list(i) for i in rec],
                          [list(i) for i in expected], deps=self._deps(expected))
            why = self._explain(k, rec, expected, own)
            if why is None:
                self.mismatches.append(m)
                used = expected
            elif why != "ok":
                self.tentative.append((k, why, m))
        if own is not None and (own[0], own[1], k) in used:
            cell = cell_of(pos, self.cell_size)
            if self.first_cell is None:
                self.first_cell = cell
            elif cell != self.cell:
                self.resubscribes += 1
            self.cell = cell
        return used

    def _explain(self, k: int, rec: tuple, expected: tuple, own: Cell | None) -> str | None:
        """Why named inputs may differ from the recomputed ones in a genuine run: "ok" (a drop
        fault's cell that arrived during a re-subscription or by a late fetch), "fetch" (a fetch
        that failed), "own" (its own pose not found); None: they may not."""
        r, e = set(rec), set(expected)
        if any(i[2] != k for i in rec) or list(rec) != sorted(r):
            return None
        if own is not None and self.fr.faults and (own[0], own[1], k) in r:
            occupied = set(self.fr.clock_at[k].cells) - {own}
            drops = {(cx, cy, k) for cx, cy in self._dropped(k, occupied, own, block=False)}
            if (e - r) <= drops and (r - e) <= drops:
                return "ok"
        if not rec and expected:
            return "own"
        if r < e and own is not None and (own[0], own[1], k) in r:
            block = neighbourhood(self.cell if self.cell is not None else own)
            if all((cx, cy) not in block for cx, cy, _ in e - r):
                return "fetch"
        return None

    def _decide(self, key: str, k: int, cmd: Command, used: tuple, before) -> None:
        fr, gid = self.fr, self.gid
        bodies = self.bodies
        cells, missing = [], False
        for cx, cy, tick in used:
            hit = bodies.get((cx, cy, tick))
            if hit is not None:
                cells.append(hit)
            elif (clock := fr.clock_at.get(tick)) is None or (cx, cy) in clock.cells:
                missing = True  # a named input the log does not hold
        trace_phase, trace_target, hidden = cmd.phase, cmd.target, None
        if missing:
            self.unverifiable += 1
            self.mem = None
        else:
            if fr.untracked and any(u in fr.untracked for u in used):  # mocap valid flags
                merged, untracked = usable_bodies([fr.cell_at[u] for u in used])
            else:
                merged, untracked = fr.merged(k, used, cells), frozenset()
            self.untracked += len(untracked)
            if gid in untracked:  # AgentNode.act: its own pose untracked, fail safe
                self.own_untracked += 1
                d = fail_safe(before)
            else:
                d = decide(gid, merged, before, self.scenario, self.law)
            self.checked += 1
            ax, ay = float(d.acc[0]), float(d.acc[1])
            bad = False
            if not (_feq(ax, cmd.acc[0]) and _feq(ay, cmd.acc[1])):
                self._miss(key, k, "acc", list(cmd.acc), [ax, ay], used, extra=used)
                bad = True
            if int(d.phase) != cmd.phase:
                self._miss(key, k, "phase", cmd.phase, int(d.phase), used, extra=used)
                bad = True
            if d.state.target != cmd.target:
                self._miss(key, k, "target", cmd.target, d.state.target, used, extra=used)
                bad = True
            if bad:  # the memory it leaves is in doubt too: the next command's is taken
                self.recomputed[(gid, k)] = ((ax, ay), int(d.phase), d.state.target)
            self.mem = None if bad else d.state
            trace_phase, trace_target, hidden = int(d.phase), d.state.target, d.hidden
        self.hidden = None if self.hidden is None or hidden is None else self.hidden + hidden
        self.steps.append(_Step(k, trace_phase, trace_target, self.cell, self.hidden,
                                self.resubscribes, self.untracked, self.own_untracked,
                                self.live, self.applied, self.live.seq))

    # ---- its statuses ---------------------------------------------------------------------
    def statuses(self, samples: list[Sample]) -> None:
        """Check each status against the commands before it (agent.node.AgentNode.
        publish_status: the state after its last command, and its counters)."""
        steps = self.steps
        ticks = [s.tick for s in steps]
        seqs = {p.seq for p in self.fr.params}
        top = max(seqs, default=0)
        used = {"fetch": 0, "own": 0}
        counted = {"fetch": "fetch_failed", "own": "own_pose_missing"}
        unexplained: set[int] = set()
        for key, _, st in samples:
            c = st.counters
            pub, n_ticks = c.get("published"), c.get("ticks")
            if pub is None or n_ticks is None or self.fr.gaps:  # cannot be placed
                self.statuses_unverifiable += 1
                continue
            self.statuses_checked += 1
            if _last_int(key) != st.id:
                self._miss(key, st.tick, "id", st.id, self.gid, kind="status")
            if pub == n_ticks and 0 <= pub <= len(steps):
                i = pub  # it follows its pub-th command
                want = steps[i - 1].tick if i else -1
                if st.tick != want:
                    self._miss(key, want, "tick", st.tick, want, kind="status")
            else:
                i = bisect.bisect_right(ticks, st.tick)
                for name, v in (("published", pub), ("ticks", n_ticks)):
                    if v != i:
                        self._miss(key, st.tick, f"counters.{name}", v, i, kind="status")
            step = steps[i - 1] if i else None
            tick = step.tick if step else st.tick
            self._status_state(key, tick, st, step)
            self._status_counters(key, tick, st, i, step, seqs, top)
            for why, name in counted.items():
                mine = [n for n, (kt, w, _) in enumerate(self.tentative) if w == why and kt <= tick]
                have = c.get(name)
                if have is None:
                    continue
                if have < len(mine):
                    unexplained.update(mine[have:])
                elif have > len(mine):
                    self._miss(key, tick, f"counters.{name}", have, len(mine), kind="status")
                used[why] = max(used[why], min(have, len(mine)))
        for n, (_, why, m) in enumerate(self.tentative):
            later = [x for x, (_, w, _) in enumerate(self.tentative) if w == why].index(n)
            if n in unexplained or later >= used[why]:
                self.mismatches.append(m)

    def _status_state(self, key: str, tick: int, st: Status, step: _Step | None) -> None:
        phase = step.phase if step else int(Phase.SWARMING)
        target = step.target if step else None
        if st.phase != phase:
            self._miss(key, tick, "phase", st.phase, phase, kind="status")
        if st.target != target:
            self._miss(key, tick, "target", st.target, target, kind="status")
        cell = step.cell if step and step.cell is not None else self.first_cell
        if cell is not None:
            cells = tuple(sorted(neighbourhood(cell)))
            if st.cells != cells:
                self._miss(key, tick, "cells", [list(x) for x in st.cells],
                           [list(x) for x in cells], kind="status")

    def _status_counters(self, key: str, tick: int, st: Status, i: int, step: _Step | None,
                         seqs: set, top: int) -> None:
        c = st.counters
        want = {"resubscribes": step.resubscribes if step else 0,
                "untracked_bodies": step.untracked if step else 0,
                "own_pose_untracked": step.own_untracked if step else 0}
        hidden = step.hidden if step else 0
        if hidden is not None:
            want["hidden_identities"] = hidden
        for name, v in want.items():
            if name in c and c[name] != v:
                self._miss(key, tick, f"counters.{name}", c[name], v, kind="status")
        sp = c.get("param_seq")
        if sp is not None:
            lo = step.param_seq if step else 0
            hi = self.steps[i].param_seq if i < len(self.steps) else max(top, lo)
            if not lo <= sp <= hi or (sp and sp not in seqs):
                self._miss(key, tick, "counters.param_seq", sp, lo, kind="status")
            elif "params_applied" in c:
                base = step.live if step else None
                applied = step.applied if step else 0
                if sp != lo:
                    live = base if base is not None else LiveParams.of(self.scenario)
                    applied += _fold(self.scenario, live, self.fr.params, sp)[1]
                if c["params_applied"] != applied:
                    self._miss(key, tick, "counters.params_applied", c["params_applied"],
                               applied, kind="status")
        refused = c.get("param_refused_seq")
        if refused and refused not in seqs:
            self._miss(key, tick, "counters.param_refused_seq", refused, 0, kind="status")

    def result(self) -> dict[str, Any]:
        return {"checked": self.checked, "unverifiable": self.unverifiable,
                "mismatches": self.mismatches, "recomputed": self.recomputed,
                "statuses_checked": self.statuses_checked,
                "statuses_unverifiable": self.statuses_unverifiable}


_STATE: dict[str, Any] = {}


def check_guardians(gids: list[int], run: Run, scenario) -> dict[int, dict[str, Any]]:
    """Re-run guardians `gids`: every command, then every status; their commands taken in
    receive order (each guardian's in its own order), so those of one tick share their merged
    inputs. Per guardian: counts, mismatches and, for each command whose decision differs,
    what decide gives ((acc, phase, target): the world check may need it)."""
    fr = frames_of(run, scenario)
    mine = {g: _Guardian(g, fr, scenario) for g in gids}
    for key, _, cmd in run.samples("cmd"):
        gid = _last_int(key)
        g = mine.get(cmd.id if gid is None else gid)
        if g is not None:
            g.command(key, cmd)
    statuses = _statuses_by_guardian(run)
    for gid, g in mine.items():
        g.statuses(statuses.get(gid, []))
    return {gid: g.result() for gid, g in mine.items()}


def _agent_job(gids: list[int]) -> dict[int, dict]:
    return check_guardians(gids, _STATE["run"], _STATE["scenario"])


class AgentChecks:
    """`check_guardians` for every guardian of a run, started by the constructor and collected
    by `results()`: with jobs > 1 in that many forked workers, so the caller checks the frames
    and the world meanwhile; with one job, in this process, when `results()` is called. Use it
    as a context manager: leaving it stops the workers."""

    def __init__(self, run: Run, scenario, jobs: int) -> None:
        self.run, self.scenario = run, scenario
        self.gids = sorted(set(commands_by_key(run)) | set(_statuses_by_guardian(run)))
        self.parallel = jobs > 1 and len(self.gids) >= 2
        self._pool = self._pending = None
        if self.parallel:
            import multiprocessing as mp

            _STATE.update(run=run, scenario=scenario)  # inherited by the forked workers
            try:
                self._pool = mp.get_context("fork").Pool(jobs)
            finally:
                _STATE.clear()
            self._pending = self._pool.map_async(
                _agent_job, [self.gids[i::jobs] for i in range(jobs)])

    def results(self) -> list[dict]:
        """Each guardian's `check_guardians` result, in the order of `gids`."""
        if self._pending is None:
            _ = frames_of(self.run, self.scenario).bodies
            by_gid = check_guardians(self.gids, self.run, self.scenario)
        else:
            by_gid = {g: r for part in self._pending.get() for g, r in part.items()}
        return [by_gid[g] for g in self.gids]

    def __enter__(self) -> AgentChecks:
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()

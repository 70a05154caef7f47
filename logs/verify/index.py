"""What a recorded run holds, indexed once for every check of `logs.verify`.

The pose cells and clocks by the tick each belongs to (`Frames`, built once per `Run` by
`frames_of`), the fault schedule, the guardians the world waited for at each tick
(`_live_sets`), and the commands and statuses by guardian.
"""

from __future__ import annotations

import json
import weakref
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.cells import Cell
from agent.controller import Bodies
from agent.faults import Fault, FaultPlan
from agent.messages import Clock, PoseCell
from logs.reader import McapLog
from logs.run import Run, Sample

_KEY_INTS: dict[str, int | None] = {}


def _last_int(key: str) -> int | None:
    """The id at the end of a key (`.../cmd/3` -> 3), or None."""
    try:
        return _KEY_INTS[key]
    except KeyError:
        pass
    try:
        out = int(key.rsplit("/", 1)[1])
    except (ValueError, IndexError):
        out = None
    if len(_KEY_INTS) < 100_000:
        _KEY_INTS[key] = out
    return out


def _fault_plan(run: Run) -> FaultPlan:
    """The run's fault schedule: the launcher's `faults` metadata, else the recorded fault
    events (older logs), read back by `agent.faults.Fault.from_event_data`."""
    raw = run.info.raw.get("faults")
    items: list = []
    if raw:
        try:
            items = json.loads(raw)
        except json.JSONDecodeError:
            items = []
    if not items:
        items = [e.data for e in run.events if e.kind == "fault" and e.data.get("phase") == "start"]
    out = []
    for d in items if isinstance(items, list) else []:
        try:
            out.append(Fault.from_event_data(d))
        except (ValueError, AttributeError):
            continue
    return FaultPlan(tuple(out))


@dataclass
class Frames:
    """The recorded pose cells and clocks, indexed by the tick each belongs to.

    A sample's tick is its `tick` field unless its time says otherwise: for the world, state k
    is at t = k dt, so a sample whose t is exactly another tick's time belongs to that tick (its
    `tick` field is the one that is wrong, and `check_frames` says so)."""

    scenario: Any
    mode: str | None
    src: str | None
    """the pose source: "world" (lockstep, realtime), "gs" (motion capture)"""
    poses: list[tuple[str, Cell, int, PoseCell]]
    """every pose sample in receive order: key, the key's cell, its tick, the message"""
    clocks: list[tuple[str, int, Clock]]
    """every clock in receive order: key, its tick, the message"""
    cell_at: dict[tuple[int, int, int], PoseCell]
    """(cx, cy, tick) -> the pose cell recorded last for it (cx, cy: the key's cell)"""
    clock_at: dict[int, Clock]
    where: dict[tuple[int, int], tuple[Cell, tuple[int, int, int], int]]
    """(tick, body id) -> the cell, (cx, cy, tick) and row of the sample that holds it"""
    untracked: set[tuple[int, int, int]]
    """cells with a body whose mocap valid flag is False"""
    faults: FaultPlan
    params: list
    """the recorded live parameters (`Param`), in receive order"""
    swarm: str
    world: bool = False
    """the pose source is the world: state k is at t = k dt"""
    gaps: bool = False
    """the log lost messages before its end (a corrupt chunk skipped): what is missing is not
    reported, a guardian's statuses are not checked (they count commands the log may lack)"""
    dt: float = 0.0
    _times: dict[int, float] = field(default_factory=dict)
    """(motion capture) tick -> its time: what most of its clock and pose cells say"""
    _t2k: dict[float, int] = field(default_factory=dict)
    _bodies: dict | None = None
    _occupied: dict = field(default_factory=dict)
    _merged: dict = field(default_factory=dict)
    _merged_tick: int = -1

    def time(self, k: int) -> float | None:
        """The time of tick k: the world's state k is at k dt (`WorldModel.t`); a mocap frame's
        is the one its clock and pose cells agree on (the pose cells' on a tie)."""
        if self.world:
            return k * self.dt
        return self._times.get(k)

    def tick_of(self, t: float) -> int | None:
        """The tick whose time is exactly t, if there is one."""
        if self.world:
            j = round(t / self.dt)
            return j if j * self.dt == t else None
        return self._t2k.get(t)

    def corrected(self, tick: int, t: float) -> int:
        """The tick a sample stamped (tick, t) belongs to: `tick`, unless t is exactly the time
        of another tick and not of this one."""
        want = self.time(tick)
        if want is not None and want == t:
            return tick
        j = self.tick_of(t)
        return tick if j is None else j

    @property
    def bodies(self) -> dict:
        """(cx, cy, tick) -> the cell as `agent.controller.Bodies`, converted once (a cell feeds
        ~9 agents)."""
        if self._bodies is None:
            self._bodies = _bodies_of(self.cell_at)
        return self._bodies

    def merged(self, k: int, used: tuple, cells: list):
        """`_merge(cells)` (the `Bodies` of `used`), shared by the guardians that name the
        same cells at tick k (kept for the current tick only)."""
        if k != self._merged_tick:
            self._merged.clear()
            self._merged_tick = k
        got = self._merged.get(used)
        if got is None:
            got = self._merged[used] = _merge(cells)
        return got

    def occupied(self, k: int, clock: Clock) -> frozenset[Cell]:
        """The cells tick k's clock lists, as a set (shared by the guardians)."""
        got = self._occupied.get(k)
        if got is None or got[0] is not clock:
            got = self._occupied[k] = (clock, frozenset(clock.cells))
        return got[1]

    def pose_key(self, cell: Cell) -> str:
        return f"mosquito/{self.swarm}/pose/{cell[0]}/{cell[1]}"


_FRAMES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def frames_of(run: Run, scenario, mode: str | None = None) -> Frames:
    """The `Frames` of a run (built once per `Run`)."""
    fr = _FRAMES.get(run)
    if fr is None:
        fr = _build_frames(run, scenario, mode if mode is not None else run.info.mode)
        _FRAMES[run] = fr
    return fr


def _build_frames(run: Run, scenario, mode: str | None) -> Frames:
    clocks_raw = run.samples("clock")
    src = {"lockstep": "world", "realtime": "world", "hil": "gs"}.get(mode or "")
    if src is None and clocks_raw:
        src = clocks_raw[0].msg.src
    fr = Frames(scenario, mode, src, [], [], {}, {}, {}, set(), _fault_plan(run),
                [s.msg for s in run.samples("param")], run.info.swarm, world=src == "world",
                dt=scenario.timing.dt, gaps=lost_midway(run.log))
    if not fr.world:
        fr._times = _frame_times(clocks_raw, run.samples("pose"))
        fr._t2k = {t: k for k, t in fr._times.items()}
    for key, _, c in clocks_raw:
        k = fr.corrected(c.tick, c.t)
        fr.clocks.append((key, k, c))
        fr.clock_at[k] = c
    cell_of_key: dict[str, Cell | None] = {}
    for key, _, pc in run.samples("pose"):
        cell = cell_of_key.get(key, ())
        if cell == ():
            cx, cy = key.rsplit("/", 2)[-2:]
            try:
                cell = cell_of_key[key] = (int(cx), int(cy))
            except ValueError:
                cell = cell_of_key[key] = None
        if cell is None:
            continue
        k = fr.corrected(pc.tick, pc.t)
        fr.poses.append((key, cell, k, pc))
        fr.cell_at[(cell[0], cell[1], k)] = pc
        at = (cell[0], cell[1], k)
        for j, i in enumerate(pc.ids):
            fr.where[(k, i)] = (cell, at, j)
        if pc.valid and not all(pc.valid):
            fr.untracked.add((cell[0], cell[1], k))
    return fr


def lost_midway(log: McapLog) -> bool:
    """Whether the log holds fewer messages than the recorder wrote (a chunk was skipped)."""
    try:
        written = int(log.metadata.get("mosquito.recorder", {}).get("written", ""))
    except ValueError:
        return False
    return log.message_count < written


def _frame_times(clocks: list[Sample], poses: list[Sample]) -> dict[int, float]:
    """Motion capture: frame number -> its time, the one most of its clock and pose cells
    carry (a cell's on a tie of one clock and one cell). A frame number that comes with two
    times both carried by a clock and a cell (Motive restarted: numbers start over) has none:
    its times are not checked."""
    by_clock: dict[int, Counter] = defaultdict(Counter)
    by_cell: dict[int, Counter] = defaultdict(Counter)
    for s in clocks:
        by_clock[s.msg.tick][s.msg.t] += 1
    for s in poses:
        by_cell[s.msg.tick][s.msg.t] += 1
    out = {}
    for k in by_clock.keys() | by_cell.keys():
        c, p = by_clock.get(k, Counter()), by_cell.get(k, Counter())
        if sum(1 for t in c if t in p) > 1:
            continue
        votes = {t: 2 * c[t] + 3 * p[t] for t in c.keys() | p.keys()}
        out[k] = max(votes, key=lambda t: (votes[t], t in p))
    return out


def _bodies_of(cells: dict[tuple[int, int, int], PoseCell]) -> dict:
    """key -> `Bodies.merge([cell])` of every cell, the same values and dtypes: one merge of all
    the cells (four numpy calls in all, not four per cell), each cell's Bodies a view of its
    rows."""
    pcs = list(cells.values())
    try:
        whole = Bodies.merge(pcs)
    except OverflowError:  # an id beyond int64: fail as Bodies.merge does, on the same cell
        return {k: Bodies.merge([pc]) for k, pc in cells.items()}
    out, a = {}, 0
    for key, pc in zip(cells, pcs, strict=True):
        b = a + len(pc.ids)
        out[key] = Bodies(whole.ids[a:b], whole.kinds[a:b], whole.pos[a:b], whole.vel[a:b])
        a = b
    return out


def _merge(parts: list):
    """`Bodies.merge` of the cells, from their converted arrays (the same values, in order)."""
    if len(parts) == 1:
        return parts[0]
    if not parts:
        return Bodies.merge([])
    return Bodies(np.concatenate([b.ids for b in parts]), np.concatenate([b.kinds for b in parts]),
                  np.concatenate([b.pos for b in parts]), np.concatenate([b.vel for b in parts]))


def _live_sets(run: Run, fr: Frames, n: int, last: int) -> tuple[dict, dict]:
    """tick -> the guardians the world waits for (`World.live`, from the recorded agent_lost
    and agent_rejoined events), and tick -> those it declared lost while waiting for tick k.

    A partition fault takes an agent out before the tick is published, any other loss while
    the world waits for the tick's commands; a rejoin counts from the tick it is announced."""
    gone_before: dict[int, set] = defaultdict(set)
    gone_during: dict[int, set] = defaultdict(set)
    back: dict[int, set] = defaultdict(set)
    for e in run.events:
        g = e.data.get("guardian")
        if e.src != "world" or not isinstance(g, int):
            continue
        k = fr.corrected(e.tick, e.t)
        if e.kind == "agent_lost":
            (gone_before if e.data.get("reason") == "fault: partition" else gone_during)[k].add(g)
        elif e.kind == "agent_rejoined":
            back[k].add(g)
    live_at, live = {}, set(range(n))
    for k in range(last + 1):
        live = ((live - gone_during.get(k - 1, set())) - gone_before.get(k, set())) | back.get(
            k, set())
        live_at[k] = frozenset(live)
    return live_at, gone_during


def _statuses_by_guardian(run: Run) -> dict[int, list[Sample]]:
    out: dict[int, list[Sample]] = defaultdict(list)
    for s in run.samples("status"):
        gid = _last_int(s.key)
        out[s.msg.id if gid is None else gid].append(s)
    return out


def commands_by_key(run: Run) -> dict[int, list[Sample]]:
    """guardian id (of the key, as the world reads it) -> its command samples, receive order"""
    out: dict[int, list[Sample]] = defaultdict(list)
    for s in run.samples("cmd"):
        gid = _last_int(s.key)
        out[s.msg.id if gid is None else gid].append(s)
    return dict(out)

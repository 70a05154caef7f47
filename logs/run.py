"""A recorded run, decoded once: the model verify, analyze, plot, the export and animate share.

`Run(log)` (or `Run.open(path)`) holds the run's metadata (`info`) and scenario. A topic's
samples are decoded the first time a reader asks for them (`load` decodes all the topics it is
given in one pass over the file) and kept: `poses`, `clocks`, `events`, `statuses`, `params`,
`commands_by_guardian`, ... `tracks` gives the bodies as dense arrays (one row per tick or mocap
frame, one column per body: the guardians, then every intruder), `commanded` what the guardians'
commands say per tick (phase, target, ...). A view that needs every topic in receive order
streams them (`stream`), keeping nothing. Payloads that do not decode are counted in `drops`,
never raised.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from agent.config import Scenario, scenario_from_dict
from agent.errors import ConfigError
from agent.messages import Clock, DropCounter, Event, Param, PoseCell, Status
from agent.perception import Kind
from logs.reader import McapLog, open_log


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """No cyclic garbage collection inside: decoding a run creates ~10^6 objects that all
    live on (no garbage, no cycles), and each full collection on the way would walk all those
    made so far (~40% of the decoding time of a 60 s run); a forked worker that collects
    writes to every object it walks, copying the parent's memory. Restored on the way out."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class Sample(NamedTuple):
    """One decoded sample of a recording."""

    key: str
    """the Zenoh key it was recorded on"""
    log_time: int
    """receive time at the recorder [ns since the epoch]"""
    msg: Any
    """the decoded message (agent.messages)"""


@dataclass
class Tracks:
    """Bodies over time as dense arrays: one row per tick (or mocap frame), one column per body."""

    ticks: np.ndarray
    """(T,) tick (lockstep, world) or mocap frame numbers, ascending"""
    t: np.ndarray
    """(T,) simulation or mocap time [s]"""
    ids: np.ndarray
    """(B,) body ids, ascending"""
    kinds: np.ndarray
    """(B,) perception.Kind of each body"""
    pos: np.ndarray
    """(T, B, 2) positions [m, world frame], NaN where a body is absent from the row"""
    vel: np.ndarray
    """(T, B, 2) velocities [m/s, world frame], NaN where absent"""
    phase: np.ndarray | None = None
    """(T, B) the phase a view shows (from frames, `from_frames`), -1 for intruders and absent"""
    target: np.ndarray | None = None
    """(T, B) the body id each pursuer chases in the view (from frames), -1 for none"""

    @classmethod
    def from_cells(cls, cells: Iterable[PoseCell]) -> Tracks:
        """One row per tick of the cells (in the order given: a later cell overwrites)."""
        cells = list(cells)
        ticks = np.array(sorted({p.tick for p in cells}), dtype=np.int64)
        ids = np.array(sorted({i for p in cells for i in p.ids}), dtype=np.int64)
        row = {int(k): i for i, k in enumerate(ticks)}
        col = {int(b): j for j, b in enumerate(ids)}
        kinds = np.full(ids.size, int(Kind.UNKNOWN), dtype=np.int64)
        t = np.full(ticks.size, np.nan)
        pos = np.full((ticks.size, ids.size, 2), np.nan)
        vel = np.full_like(pos, np.nan)
        for p in cells:
            i = row[p.tick]
            t[i] = p.t
            js = [col[b] for b in p.ids]
            pos[i, js] = p.positions
            vel[i, js] = p.velocities
            kinds[js] = p.kinds
        return cls(ticks, t, ids, kinds, pos, vel)

    @classmethod
    def from_frames(cls, frames: Sequence[Any]) -> Tracks:
        """One row per `logs.frames.Frame`, with the phase each frame shows."""
        ids = np.array(sorted({int(i) for f in frames for i in f.ids.tolist()}), dtype=np.int64)
        col = {int(i): j for j, i in enumerate(ids)}
        k, b = len(frames), ids.size
        pos = np.full((k, b, 2), np.nan)
        vel = np.full_like(pos, np.nan)
        phase = np.full((k, b), -1, dtype=np.int64)
        target = np.full_like(phase, -1)
        kinds = np.full(b, int(Kind.UNKNOWN), dtype=np.int64)
        for n, f in enumerate(frames):
            cols = [col[int(i)] for i in f.ids.tolist()]
            pos[n, cols] = f.pos
            vel[n, cols] = f.vel
            phase[n, cols] = f.phase
            target[n, cols] = f.target
            kinds[cols] = f.kinds
        ticks = np.array([f.tick for f in frames], dtype=np.int64)
        return cls(ticks, np.array([f.t for f in frames]), ids, kinds, pos, vel, phase, target)

    @property
    def guardians(self) -> np.ndarray:
        """column indices (into ids) of the guardians"""
        return np.flatnonzero(self.kinds == Kind.GUARDIAN)

    @property
    def intruder(self) -> int | None:
        """column index of the (first) intruder, or None"""
        idx = np.flatnonzero(self.kinds == Kind.INTRUDER)
        return int(idx[0]) if idx.size else None

    @property
    def intruders(self) -> np.ndarray:
        """column indices (into ids) of every intruder, by id"""
        return np.flatnonzero(self.kinds == Kind.INTRUDER)

    @property
    def is_intruder(self) -> np.ndarray:
        """(B,) True for the intruders' columns"""
        return self.kinds == Kind.INTRUDER

    def column(self, body_id: int) -> int | None:
        idx = np.flatnonzero(self.ids == body_id)
        return int(idx[0]) if idx.size else None

    def distance(self, a: int, b: int) -> np.ndarray:
        """(T,) distance between the bodies of columns a and b [m]."""
        d = self.pos[:, a] - self.pos[:, b]
        return np.sqrt(np.sum(d * d, axis=-1))


@dataclass
class Commanded:
    """What the guardians' commands say, per row of `Run.tracks`."""

    guardian_ids: np.ndarray
    """(G,) the guardians' ids (columns of phase and target)"""
    phase: np.ndarray
    """(T, G) commanded phase per guardian (perception.Phase), -1 without a command"""
    target: np.ndarray
    """(T, G) commanded target id, -1 for none"""
    h_des: np.ndarray
    """(T,) h_des in force (from the commands) [m^2/s], NaN where none"""
    acc: np.ndarray
    """(T, G, 2) commanded acceleration [m/s^2, world frame] (eq. 13, before the vehicle's
    saturation), NaN without a command"""


class Run:
    """One recorded run: its metadata and scenario, its samples decoded as they are needed."""

    def __init__(self, log: McapLog) -> None:
        self.log = log
        self.info = log.require_run()  # foreign MCAP, future schema: LogError
        self.scenario: Scenario | None = None
        self.scenario_error: str | None = None
        """why the recorded scenario does not load here (ConfigError), if it does not"""
        if self.info.scenario is not None:
            try:
                self.scenario = scenario_from_dict(self.info.scenario)
            except ConfigError as exc:
                self.scenario_error = str(exc)
        self.drops = DropCounter()
        self._samples: dict[str, list[Sample]] = {}

    @classmethod
    def open(cls, path: str | Path) -> Run:
        return cls(open_log(path))

    @property
    def path(self) -> Path:
        return self.log.path

    # ---- decoding ---------------------------------------------------------------------------
    def load(self, *topics: str) -> None:
        """Decode every sample of the topics not decoded yet, in one pass over the file."""
        todo = [t for t in topics if t not in self._samples]
        if not todo:
            return
        out: dict[str, list[Sample]] = {t: [] for t in todo}
        decode = self.drops.decode_or_count
        with collector_paused():
            for topic, _args, m in self.log.wire_messages(todo):
                msg = decode(topic, m.data)
                if msg is not None:
                    out[topic].append(Sample(m.topic, m.log_time, msg))
        self._samples.update(out)

    def samples(self, topic: str) -> list[Sample]:
        """The decoded samples of one wire topic, in receive order."""
        self.load(topic)
        return self._samples[topic]

    def undecodable(self, topics: Iterable[str]) -> int:
        """Samples of these topics that did not decode (of the topics decoded so far)."""
        return sum(self.drops.counts.get(f"dropped_{t}", 0) for t in topics)

    def stream(self, topics: Iterable[str], keep: Callable[[str], bool] | None = None
               ) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time [ns], message) of these topics in receive order, decoded on the way
        and kept nowhere; a sample whose topic `keep` refuses is not decoded. Bad payloads are
        counted in `drops` (again on every pass)."""
        decode = self.drops.decode_or_count
        for topic, _args, m in self.log.wire_messages(topics=topics):
            if keep is not None and not keep(topic):
                continue
            msg = decode(topic, m.data)
            if msg is not None:
                yield topic, m.log_time, msg

    # ---- decoded messages and indexes -------------------------------------------------------
    @cached_property
    def poses(self) -> list[PoseCell]:
        return [s.msg for s in self.samples("pose")]

    @cached_property
    def pose_cells(self) -> dict[tuple[int, int, int], Sample]:
        """(cx, cy, tick) -> the pose cell sample recorded last for it"""
        return {(s.msg.cell[0], s.msg.cell[1], s.msg.tick): s for s in self.samples("pose")}

    @cached_property
    def clocks(self) -> dict[int, Clock]:
        """tick -> the clock recorded last for it"""
        return {s.msg.tick: s.msg for s in self.samples("clock")}

    @cached_property
    def commands_by_guardian(self) -> dict[int, list[Sample]]:
        """guardian id -> its command samples, in receive order"""
        out: dict[int, list[Sample]] = {}
        for s in self.samples("cmd"):
            out.setdefault(s.msg.id, []).append(s)
        return out

    @cached_property
    def events(self) -> list[Event]:
        return [s.msg for s in self.samples("event")]

    @cached_property
    def statuses(self) -> dict[int, Status]:
        """the last status of each guardian"""
        return {s.msg.id: s.msg for s in self.samples("status")}

    @cached_property
    def params(self) -> list[Param]:
        return [s.msg for s in self.samples("param")]

    # ---- arrays -----------------------------------------------------------------------------
    @cached_property
    def tracks(self) -> Tracks:
        """Every recorded pose cell as arrays (every source, one row per tick)."""
        return Tracks.from_cells(self.poses)

    @cached_property
    def commanded(self) -> Commanded:
        """Phase, target, acceleration and h_des of the commands, on the rows of `tracks`; the
        guardians are those that sent commands and those the poses label as guardians."""
        tr = self.tracks
        cmds = [s.msg for s in self.samples("cmd")]
        row = {int(k): i for i, k in enumerate(tr.ticks)}
        g_ids = np.array(sorted({c.id for c in cmds} | set(tr.ids[tr.kinds == Kind.GUARDIAN]
                                                            .tolist())), dtype=np.int64)
        gcol = {int(g): j for j, g in enumerate(g_ids)}
        phase = np.full((tr.ticks.size, g_ids.size), -1, dtype=np.int64)
        target = np.full_like(phase, -1)
        h_des = np.full(tr.ticks.size, np.nan)
        acc = np.full((tr.ticks.size, g_ids.size, 2), np.nan)
        for c in cmds:
            i = row.get(c.tick)
            if i is None:
                continue
            phase[i, gcol[c.id]] = c.phase
            acc[i, gcol[c.id]] = c.acc
            target[i, gcol[c.id]] = -1 if c.target is None else c.target
            if c.h_des is not None:
                h_des[i] = c.h_des
        return Commanded(g_ids, phase, target, h_des, acc)

    @property
    def dt(self) -> float:
        """The tick [s]: the scenario's, else the median step of the pose times."""
        if self.scenario is not None:
            return self.scenario.timing.dt
        t = self.tracks.t
        return float(np.median(np.diff(t))) if t.size > 1 else 0.0

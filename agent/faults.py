"""Fault injection: a schedule of faults on simulated time, loaded from TOML. Pure (numpy, stdlib).

`mosquito run --faults FILE` hands the same file to the world and to every agent; each applies
its own part, keyed on the tick (simulated time), never on the wall clock, so a lockstep run
with faults is still a deterministic function of (scenario, seed, faults, code) and
`mosquito verify` re-executes it bit for bit: a command names the inputs it actually got.

    [[fault]]
    kind = "drop"        # the agents lose a fraction of the pose samples they receive
    agents = [1]
    at_s = 1.0           # window [at_s, until_s) in simulated seconds
    until_s = 3.0
    fraction = 0.5       # of the (tick, cell) samples, chosen by a hash of (seed, agent,
    seed = 0             #  tick, cell): the same samples every run

    [[fault]]
    kind = "delay"       # pose and clock samples reach the agents delay_s later
    agents = [2]
    at_s = 0.5
    until_s = 1.0
    fraction = 1.0
    delay_s = 0.05

    [[fault]]
    kind = "partition"   # the agents hear nothing and are not heard; the world declares them
    agents = [0, 2]      #  lost at at_s (failsafe) and lets them rejoin at until_s
    at_s = 2.0
    until_s = 3.0

    [[fault]]
    kind = "stall"       # the agent's process stops for stall_s wall seconds at at_s
    agents = [1]
    at_s = 1.5
    stall_s = 0.5

    [[fault]]
    kind = "kill"        # the agent's process dies (SIGKILL) when tick at_s arrives
    agents = [3]
    at_s = 2.5

    [[fault]]
    kind = "freeze"      # the pose source keeps publishing these bodies' pose of at_s
    bodies = [0, 1000]   #  (a stuck mocap body) until until_s; the truth moves on
    at_s = 1.0
    until_s = 1.5

Who applies what: agents apply drop, delay, partition (samples of the window never reach
perception), stall and kill (on themselves); the world applies partition (agent_lost with
reason "fault: partition", no waiting, zero acceleration, agent_rejoined at until_s) and freeze,
and publishes every fault as an `event/fault` (data: fault, phase "start" or "end", index,
agents, bodies, and the fault's parameters) at the tick it starts and ends, so the MCAP holds
them. A stall longer than `timing.agent_timeout_s` makes the world declare the agent lost after
that wall time: the run stays verifiable from the log but is no longer seed-for-seed repeatable.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.cells import Cell, cells_of
from agent.config import Scenario
from agent.errors import ConfigError
from agent.messages import INTRUDER_ID, PoseCell

KINDS = ("drop", "delay", "partition", "stall", "kill", "freeze")
_WINDOWED = ("drop", "delay", "partition", "freeze")
_FIELDS = {
    "drop": {"fraction", "seed", "agents"},
    "delay": {"fraction", "seed", "agents", "delay_s"},
    "partition": {"agents"},
    "stall": {"agents", "stall_s"},
    "kill": {"agents"},
    "freeze": {"bodies"},
}


@dataclass(frozen=True)
class Fault:
    """One scheduled fault; ticks are world ticks (or mocap frames), window [start, end)."""

    index: int
    kind: str
    start: int
    end: int
    agents: tuple[int, ...] = ()
    bodies: tuple[int, ...] = ()
    fraction: float = 1.0
    seed: int = 0
    delay_s: float = 0.0
    stall_s: float = 0.0

    def active(self, tick: int) -> bool:
        return self.start <= tick < self.end

    def event_data(self, phase: str) -> dict[str, Any]:
        """The data of the `event/fault` that announces this fault's start or end."""
        d: dict[str, Any] = {"fault": self.kind, "phase": phase, "index": self.index,
                             "agents": list(self.agents), "bodies": list(self.bodies),
                             "start_tick": self.start, "end_tick": self.end}
        if self.kind in ("drop", "delay"):
            d.update(fraction=self.fraction, seed=self.seed)
        if self.kind == "delay":
            d["delay_s"] = self.delay_s
        if self.kind == "stall":
            d["stall_s"] = self.stall_s
        return d


def _hash_unit(*parts: int) -> float:
    """A uniform number in [0, 1) from integers: the same on every machine and run."""
    h = hashlib.blake2b(b",".join(str(p).encode() for p in parts), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


@dataclass(frozen=True)
class FaultPlan:
    """Every fault of a run; the queries each process asks per sample or tick."""

    faults: tuple[Fault, ...] = ()
    _by_agent: dict[int, tuple[Fault, ...]] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        by: dict[int, list[Fault]] = {}
        for f in self.faults:
            for a in f.agents:
                by.setdefault(a, []).append(f)
        object.__setattr__(self, "_by_agent", {a: tuple(v) for a, v in by.items()})

    def __bool__(self) -> bool:
        return bool(self.faults)

    def _mine(self, gid: int, kind: str, tick: int) -> list[Fault]:
        return [f for f in self._by_agent.get(gid, ()) if f.kind == kind and f.active(tick)]

    # ---- agents -------------------------------------------------------------------------------
    def partitioned(self, gid: int, tick: int) -> bool:
        """Agent `gid` is cut off during `tick`: it neither hears nor is heard."""
        return bool(self._mine(gid, "partition", tick))

    def drops(self, gid: int, tick: int, cell: Cell) -> bool:
        """Agent `gid` loses the pose sample of `cell` at `tick`."""
        return any(_hash_unit(f.seed, f.index, gid, tick, cell[0], cell[1]) < f.fraction
                   for f in self._mine(gid, "drop", tick))

    def delay(self, gid: int, tick: int, cell: Cell | None) -> float:
        """Seconds agent `gid` receives the sample of `cell` (None: the clock) late."""
        c = (1 << 40, 0) if cell is None else cell
        late = [f.delay_s for f in self._mine(gid, "delay", tick)
                if _hash_unit(f.seed, f.index, gid, tick, c[0], c[1]) < f.fraction]
        return max(late, default=0.0)

    def kill_tick(self, gid: int) -> int | None:
        """The tick whose arrival kills agent `gid`, or None."""
        ticks = [f.start for f in self._by_agent.get(gid, ()) if f.kind == "kill"]
        return min(ticks) if ticks else None

    def stalls(self, gid: int) -> tuple[tuple[int, float], ...]:
        """(tick, seconds) of agent `gid`'s stalls, in order."""
        return tuple(sorted((f.start, f.stall_s) for f in self._by_agent.get(gid, ())
                            if f.kind == "stall"))

    # ---- the world ----------------------------------------------------------------------------
    def held_out(self, tick: int) -> set[int]:
        """Agents partitioned at `tick` (the world neither waits for nor rejoins them)."""
        return {a for f in self.faults if f.kind == "partition" and f.active(tick)
                for a in f.agents}

    def frozen(self, tick: int) -> dict[int, int]:
        """Body id -> the tick whose pose it keeps showing, for bodies frozen at `tick`."""
        out: dict[int, int] = {}
        for f in self.faults:
            if f.kind == "freeze" and f.active(tick):
                for b in f.bodies:
                    out.setdefault(b, f.start)
        return out

    def events_at(self, tick: int) -> list[dict[str, Any]]:
        """The `event/fault` data due at `tick` (starts, and ends of windows)."""
        out = []
        for f in self.faults:
            if f.start == tick:
                out.append(f.event_data("start"))
            if f.kind in _WINDOWED and f.end == tick:
                out.append(f.event_data("end"))
        return out

    def describe(self) -> list[dict[str, Any]]:
        """The schedule as plain data (run metadata)."""
        return [f.event_data("schedule") for f in self.faults]


# ---- loading ----------------------------------------------------------------------------------


def _num(i: int, name: str, v: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"fault {i}: {name} = {v!r} must be a number")
    if v < lo or v > hi or (lo_open and v == lo):
        left = "(" if lo_open else "["
        raise ConfigError(f"fault {i}: {name} = {v!r} must be in {left}{lo:g}, {hi:g}]")
    return float(v)


def _ids(i: int, name: str, v: Any, allowed: set[int], what: str) -> tuple[int, ...]:
    if not isinstance(v, list) or not v or not all(type(x) is int for x in v):
        raise ConfigError(f"fault {i}: {name} = {v!r} must be a non-empty list of ids")
    bad = sorted(set(v) - allowed)
    if bad:
        raise ConfigError(f"fault {i}: {name} {bad} are not {what}")
    return tuple(sorted(set(v)))


def plan_from_dict(data: dict[str, Any], scenario: Scenario) -> FaultPlan:
    """Validate a parsed faults file against the scenario (ConfigError names field and rule)."""
    unknown = set(data) - {"fault"}
    if unknown:
        raise ConfigError(f"faults file: unknown table(s) {sorted(unknown)}; write "
                          "[[fault]] entries")
    entries = data.get("fault", [])
    if not isinstance(entries, list):
        raise ConfigError("faults file: write each fault as a [[fault]] table")
    dt, n = scenario.timing.dt, scenario.swarm.n
    horizon = scenario.timing.duration_s
    out = []
    for i, e in enumerate(entries):
        kind = e.get("kind")
        if kind not in KINDS:
            raise ConfigError(f"fault {i}: kind = {kind!r} must be one of {', '.join(KINDS)}")
        allowed = {"kind", "at_s"} | _FIELDS[kind] | ({"until_s"} if kind in _WINDOWED else set())
        extra = set(e) - allowed
        if extra:
            raise ConfigError(f"fault {i} ({kind}): unknown field(s) {sorted(extra)}; "
                              f"allowed: {sorted(allowed)}")
        if "at_s" not in e:
            raise ConfigError(f"fault {i} ({kind}): at_s is missing")
        at = _num(i, "at_s", e["at_s"], 0.0, horizon)
        start = round(at / dt)
        end = start + 1
        if kind in _WINDOWED:
            if "until_s" not in e:
                raise ConfigError(f"fault {i} ({kind}): until_s is missing")
            until = _num(i, "until_s", e["until_s"], 0.0, math.inf)
            end = round(until / dt)
            if end <= start:
                raise ConfigError(f"fault {i} ({kind}): until_s = {until:g} must be after "
                                  f"at_s = {at:g} by at least one tick ({dt:g} s)")
        kw: dict[str, Any] = {}
        if kind == "freeze":
            kw["bodies"] = _ids(i, "bodies", e.get("bodies"), set(range(n)) | {INTRUDER_ID},
                                f"bodies of this swarm (0..{n - 1}, {INTRUDER_ID})")
        else:
            kw["agents"] = _ids(i, "agents", e.get("agents"), set(range(n)),
                                f"guardians of this swarm (0..{n - 1})")
        if kind in ("drop", "delay"):
            kw["fraction"] = _num(i, "fraction", e.get("fraction", 1.0), 0.0, 1.0, True)
            seed = e.get("seed", 0)
            if type(seed) is not int or seed < 0:
                raise ConfigError(f"fault {i}: seed = {seed!r} must be an integer >= 0")
            kw["seed"] = seed
        if kind == "delay":
            kw["delay_s"] = _num(i, "delay_s", e.get("delay_s"), 0.0, 5.0, True)
        if kind == "stall":
            kw["stall_s"] = _num(i, "stall_s", e.get("stall_s"), 0.0, 60.0, True)
        out.append(Fault(index=i, kind=kind, start=start, end=end, **kw))
    return FaultPlan(tuple(out))


def load_faults(path: Path | str, scenario: Scenario) -> FaultPlan:
    """Read and validate a faults TOML file (raise ConfigError before anything starts)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read the faults file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"faults file {path} is not TOML: {exc}") from None
    try:
        return plan_from_dict(data, scenario)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


# ---- a frozen mocap body ----------------------------------------------------------------------


def freeze_cells(cells: list[PoseCell], held: dict[int, tuple[np.ndarray, np.ndarray]],
                 cell_size: float) -> list[PoseCell]:
    """The cells a pose source publishes while bodies are frozen: each held body shows its held
    position [m] and velocity [m/s], in the cell of the held position; cells regrouped as
    `simulator.model.WorldModel.cells` groups them (sorted by cell, then by id). The world and
    `mosquito verify` both use this."""
    if not held or not cells:
        return cells
    src, tick, t = cells[0].src, cells[0].tick, cells[0].t
    ids = np.concatenate([np.asarray(c.ids, dtype=np.int64) for c in cells])
    kinds = np.concatenate([np.asarray(c.kinds, dtype=np.int64) for c in cells])
    pos = np.concatenate([c.positions for c in cells])
    vel = np.concatenate([c.velocities for c in cells])
    for k, i in enumerate(ids.tolist()):
        if i in held:
            pos[k], vel[k] = held[i]
    cell = cells_of(pos, cell_size)
    order = np.lexsort((ids, cell[:, 1], cell[:, 0]))
    cell, ids, kinds, pos, vel = cell[order], ids[order], kinds[order], pos[order], vel[order]
    cuts = np.flatnonzero(np.any(cell[1:] != cell[:-1], axis=1)) + 1
    out = []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(ids)], strict=True):
        out.append(PoseCell.build(src, tick, t, (int(cell[a, 0]), int(cell[a, 1])),
                                  ids[a:b].tolist(), kinds[a:b].tolist(), pos[a:b], vel[a:b]))
    return out


def held_poses(cells: list[PoseCell], bodies: set[int]
               ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The pose and velocity of `bodies` in these cells (what a freeze holds)."""
    out = {}
    for c in cells:
        for k, i in enumerate(c.ids):
            if i in bodies:
                out[i] = (c.positions[k].copy(), c.velocities[k].copy())
    return out

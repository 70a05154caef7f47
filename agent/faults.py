"""Fault injection: a schedule of faults on mission time, loaded from TOML. Pure (numpy, stdlib).

One file format for `mosquito run`, `mosquito ground-station` and `mosquito hil --faults FILE`:
a list of `[[fault]]` tables, each with a `kind` and `at_s` (mission seconds: tick 0 of a
simulated run, the ground station's `run_start` on hardware and in HIL); windows are
`[at_s, until_s)`. The context a file is loaded for says who applies it, and a kind that
context cannot apply is refused before anything starts, naming where it can be used:

- "run" (`mosquito run`, the world and the agents): drop, delay, partition, stall, kill,
  freeze, keyed on the tick (simulated time), never on the wall clock, so a lockstep run with
  faults is still a deterministic function of (scenario, seed, faults, code) and `mosquito
  verify` re-executes it bit for bit;
- "ground-station" (a drill on real hardware, the station injects): freeze, body_missing,
  body_untracked, frames_lost, frames_burst, serial_unplug, arduino_reset;
- "hil" (`mosquito hil`, the fake Motive and fake Arduinos inject at the source): those, and
  motive_restart.

    [[fault]]
    kind = "drop"        # the agents lose a fraction of the pose samples they receive
    agents = [1]
    at_s = 1.0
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
    at_s = 1.0           #  (on the ground station: guardian ids only, the intruder is virtual)
    until_s = 1.5

    [[fault]]
    kind = "body_missing"    # the rigid bodies of these guardians are absent from the frames
    bodies = [2]             #  ("body_untracked": present, marked not tracked)
    at_s = 1.0
    until_s = 2.0

    [[fault]]
    kind = "frames_lost"     # whole NatNet frames lost: a fraction, by a hash of (seed, fault,
    fraction = 1.0           #  frame number)
    seed = 0
    at_s = 3.0
    until_s = 3.5

    [[fault]]
    kind = "frames_burst"    # frames held back and sent `burst` at once
    burst = 5
    at_s = 4.0
    until_s = 5.0

    [[fault]]
    kind = "motive_restart"  # Motive stops for down_s, then a new server info; frame numbers
    at_s = 6.0               #  and timestamps start over (only the fake Motive can do this)
    down_s = 1.0

    [[fault]]
    kind = "serial_unplug"   # the vehicles' serial devices vanish and come back at until_s
    vehicles = [1]
    at_s = 2.0
    until_s = 3.0

    [[fault]]
    kind = "arduino_reset"   # the Arduinos reboot: READY again, disarmed, failsafe values back
    vehicles = [1]           #  to the firmware's defaults
    at_s = 5.0

Who applies what in a run: agents apply drop, delay, partition (samples of the window never
reach perception), stall and kill (on themselves); the world applies partition (agent_lost with
reason "fault: partition", no waiting, zero acceleration, agent_rejoined at until_s) and freeze,
and publishes every fault as an `event/fault` (`Fault.event_data`) at the tick it starts and
ends, so the MCAP holds them; the ground station announces its faults the same way at the
mission time they start and end. A stall longer than `timing.agent_timeout_s` makes the world
declare the agent lost after that wall time: the run stays verifiable from the log but is no
longer seed-for-seed repeatable. The whole story: docs/deployment.md.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.cells import Cell, cells_of
from agent.config import Scenario
from agent.errors import ConfigError
from agent.intruders import intruder_specs
from agent.messages import INTRUDER_ID, PoseCell

RUN, GROUND_STATION, HIL = "run", "ground-station", "hil"
CONTEXTS = (RUN, GROUND_STATION, HIL)
"""who a faults file is loaded for: `mosquito run`, `mosquito ground-station`, `mosquito hil`"""
_COMMAND = {RUN: "mosquito run --faults", GROUND_STATION: "mosquito ground-station --faults",
            HIL: "mosquito hil --faults"}

AGENT_KINDS = ("drop", "delay", "partition", "stall", "kill")
"""what the agents (and the world) of a simulated run apply, on world ticks"""
BODY_KINDS = ("freeze", "body_missing", "body_untracked")
"""faults of one rigid body in the mocap stream (`bodies`)"""
STREAM_KINDS = ("frames_lost", "frames_burst", "motive_restart")
"""faults of the whole NatNet stream"""
SERIAL_KINDS = ("serial_unplug", "arduino_reset")
"""faults of one vehicle's serial link (`vehicles`)"""
GROUND_KINDS = (*BODY_KINDS, *STREAM_KINDS, *SERIAL_KINDS)
"""what the ground station (or, in HIL, the fake Motive and fake Arduinos) applies"""
KINDS = (*AGENT_KINDS, *GROUND_KINDS)
_WHERE = ({k: (RUN,) for k in AGENT_KINDS} | {"freeze": CONTEXTS, "motive_restart": (HIL,)}
          | {k: (GROUND_STATION, HIL) for k in GROUND_KINDS if k not in ("freeze",
                                                                        "motive_restart")})
"""the contexts that can apply each kind"""
_WINDOWED = ("drop", "delay", "partition", "freeze", "body_missing", "body_untracked",
             "frames_lost", "frames_burst", "serial_unplug")
"""kinds with an `until_s` (and an "end" event); the others act once, at at_s"""
_FIELDS = {
    "drop": {"fraction", "seed", "agents"},
    "delay": {"fraction", "seed", "agents", "delay_s"},
    "partition": {"agents"},
    "stall": {"agents", "stall_s"},
    "kill": {"agents"},
    "freeze": {"bodies"},
    "body_missing": {"bodies"},
    "body_untracked": {"bodies"},
    "frames_lost": {"fraction", "seed"},
    "frames_burst": {"burst"},
    "motive_restart": {"down_s"},
    "serial_unplug": {"vehicles"},
    "arduino_reset": {"vehicles"},
}


@dataclass(frozen=True)
class Fault:
    """One scheduled fault. `start`/`end` are world ticks, window [start, end); `at_s`/`until_s`
    the same window in mission seconds (for a kind that acts once: at_s plus one tick, or plus
    down_s / stall_s)."""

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
    vehicles: tuple[int, ...] = ()
    """guardian ids whose serial link the fault hits"""
    at_s: float = 0.0
    """mission time the fault starts [s]"""
    until_s: float = 0.0
    """mission time it ends [s]"""
    burst: int = 0
    """frames_burst: frames sent at once"""
    down_s: float = 0.0
    """motive_restart: how long Motive streams nothing [s]"""

    def active(self, tick: int) -> bool:
        return self.start <= tick < self.end

    def active_at(self, t_s: float) -> bool:
        """Whether the fault is on at mission time `t_s` [s]: at_s <= t_s < until_s."""
        return self.at_s <= t_s < self.until_s

    @property
    def has_end(self) -> bool:
        """A window with an "end" event (motive_restart, arduino_reset, stall, kill act once)."""
        return self.kind in _WINDOWED

    def loses_frame(self, frame: int) -> bool:
        """frames_lost: whether NatNet frame number `frame` is one of the lost (the same frames
        for the same seed, on the station and on the fake Motive)."""
        return self.kind == "frames_lost" and frame_lost(self.seed, self.index, frame,
                                                         self.fraction)

    def event_data(self, phase: str) -> dict[str, Any]:
        """The data of the `event/fault` that announces this fault's start or end."""
        d: dict[str, Any] = {"fault": self.kind, "phase": phase, "index": self.index,
                             "agents": list(self.agents), "bodies": list(self.bodies),
                             "vehicles": list(self.vehicles), "start_tick": self.start,
                             "end_tick": self.end, "at_s": self.at_s, "until_s": self.until_s}
        if self.kind in ("drop", "delay", "frames_lost"):
            d.update(fraction=self.fraction, seed=self.seed)
        if self.kind == "delay":
            d["delay_s"] = self.delay_s
        if self.kind == "stall":
            d["stall_s"] = self.stall_s
        if self.kind == "frames_burst":
            d["burst"] = self.burst
        if self.kind == "motive_restart":
            d["down_s"] = self.down_s
        return d

    @classmethod
    def from_event_data(cls, d: dict[str, Any]) -> Fault:
        """The fault an `event/fault`'s data announces (what the HIL fakes follow); ValueError
        if the data is not one (a malformed event: the caller drops and counts it)."""
        try:
            kind = d["fault"]
            if kind not in KINDS:
                raise ValueError(f"unknown fault kind {kind!r}")
            ids = {k: tuple(int(x) for x in d.get(k, ())) for k in ("agents", "bodies",
                                                                   "vehicles")}
            return cls(index=int(d["index"]), kind=kind, start=int(d.get("start_tick", 0)),
                       end=int(d.get("end_tick", 0)), **ids,
                       fraction=float(d.get("fraction", 1.0)), seed=int(d.get("seed", 0)),
                       delay_s=float(d.get("delay_s", 0.0)),
                       stall_s=float(d.get("stall_s", 0.0)), at_s=float(d.get("at_s", 0.0)),
                       until_s=float(d.get("until_s", 0.0)), burst=int(d.get("burst", 0)),
                       down_s=float(d.get("down_s", 0.0)))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a fault event: {exc}") from None


def _hash_unit(*parts: int) -> float:
    """A uniform number in [0, 1) from integers: the same on every machine and run."""
    h = hashlib.blake2b(b",".join(str(p).encode() for p in parts), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


def frame_lost(seed: int, index: int, frame: int, fraction: float) -> bool:
    """Whether a frames_lost fault (`seed`, schedule `index`) takes NatNet frame `frame`."""
    return fraction >= 1.0 or _hash_unit(seed, index, 0xF4, frame) < fraction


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

    # ---- the ground station -------------------------------------------------------------------
    def ground(self) -> tuple[Fault, ...]:
        """The ground-station kinds (mocap, NatNet stream, serial), in file order."""
        return tuple(f for f in self.faults if f.kind in GROUND_KINDS)

    def ground_events(self, t0: float, t1: float) -> list[tuple[float, dict[str, Any]]]:
        """(mission time, `event/fault` data) of the ground faults that start or end in
        [t0, t1) [s], in time order (at one time: ends before starts, then file order)."""
        out = []
        for f in self.ground():
            if t0 <= f.at_s < t1:
                out.append((f.at_s, 1, f.index, f.event_data("start")))
            if f.has_end and t0 <= f.until_s < t1:
                out.append((f.until_s, 0, f.index, f.event_data("end")))
        return [(t, d) for t, _, _, d in sorted(out, key=lambda x: x[:3])]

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


def _int(i: int, name: str, v: Any, lo: int, hi: int) -> int:
    if type(v) is not int or not lo <= v <= hi:
        raise ConfigError(f"fault {i}: {name} = {v!r} must be an integer in [{lo}, {hi}]")
    return v


def _ids(i: int, name: str, v: Any, allowed: set[int], what: str) -> tuple[int, ...]:
    if not isinstance(v, list) or not v or not all(type(x) is int for x in v):
        raise ConfigError(f"fault {i}: {name} = {v!r} must be a non-empty list of ids")
    bad = sorted(set(v) - allowed)
    if bad:
        raise ConfigError(f"fault {i}: {name} {bad} are not {what}")
    return tuple(sorted(set(v)))


def _refusal(kind: str, context: str) -> str:
    """Why `context` cannot apply `kind`, and where it can be used."""
    where = " or ".join(f"`{_COMMAND[c]}`" for c in _WHERE[kind])
    if kind == "motive_restart":
        return ("the ground station cannot restart Motive: restart Motive by hand on real "
                f"hardware (a new server info, frame numbers from 0), or use it with {where}")
    if kind in AGENT_KINDS:
        why = "the agents and the world of a simulated run apply it, on world ticks"
    else:
        why = "it is a fault of the ground station's mocap or serial links"
    return f"`{_COMMAND[context]}` cannot apply it ({why}); use it with {where}"


def _targets(i: int, kind: str, e: dict[str, Any], n: int, context: str, k: int = 1
             ) -> dict[str, Any]:
    """The agents, bodies or vehicles a fault names, checked against the swarm (n guardians,
    k intruders: bodies INTRUDER_ID..INTRUDER_ID + k - 1)."""
    guardians = set(range(n))
    if kind in AGENT_KINDS:
        return {"agents": _ids(i, "agents", e.get("agents"), guardians,
                               f"guardians of this swarm (0..{n - 1})")}
    if kind in BODY_KINDS:
        if context == RUN:
            last = f"..{INTRUDER_ID + k - 1}" if k > 1 else ""
            return {"bodies": _ids(i, "bodies", e.get("bodies"),
                                   guardians | set(range(INTRUDER_ID, INTRUDER_ID + k)),
                                   f"bodies of this swarm (0..{n - 1}, {INTRUDER_ID}{last})")}
        return {"bodies": _ids(i, "bodies", e.get("bodies"), guardians,
                               f"vehicles of this flight (guardians 0..{n - 1}; the intruder "
                               "is virtual on the ground station, not a Motive body)")}
    if kind in SERIAL_KINDS:
        return {"vehicles": _ids(i, "vehicles", e.get("vehicles"), guardians,
                                 f"vehicles of this flight (guardians 0..{n - 1})")}
    return {}


def _params(i: int, kind: str, e: dict[str, Any]) -> dict[str, Any]:
    """A fault's parameters, checked, with their defaults."""
    kw: dict[str, Any] = {}
    if kind in ("drop", "delay", "frames_lost"):
        kw["fraction"] = _num(i, "fraction", e.get("fraction", 1.0), 0.0, 1.0, True)
        seed = e.get("seed", 0)
        if type(seed) is not int or seed < 0:
            raise ConfigError(f"fault {i}: seed = {seed!r} must be an integer >= 0")
        kw["seed"] = seed
    if kind == "delay":
        kw["delay_s"] = _num(i, "delay_s", e.get("delay_s"), 0.0, 5.0, True)
    if kind == "stall":
        kw["stall_s"] = _num(i, "stall_s", e.get("stall_s"), 0.0, 60.0, True)
    if kind == "frames_burst":
        kw["burst"] = _int(i, "burst", e.get("burst", 5), 2, 1000)
    if kind == "motive_restart":
        kw["down_s"] = _num(i, "down_s", e.get("down_s", 1.0), 0.0, 60.0, True)
    return kw


def _overlap(a: Fault, b: Fault) -> str | None:
    """What two ground faults that cannot both hold at once share (None: they can)."""
    if a.at_s >= b.until_s or b.at_s >= a.until_s:
        return None
    if a.kind == b.kind:
        if a.kind in STREAM_KINDS:
            return "the NatNet stream"
        common = sorted(set(a.bodies + a.vehicles) & set(b.bodies + b.vehicles))
        return f"{'bodies' if a.bodies else 'vehicles'} {common}" if common else None
    if {a.kind, b.kind} == set(SERIAL_KINDS):  # a reset while unplugged
        common = sorted(set(a.vehicles) & set(b.vehicles))
        return f"vehicles {common} (an unplugged Arduino cannot be seen to reset)" \
            if common else None
    return None


def _check_overlaps(faults: list[Fault]) -> None:
    """Refuse ground faults that would fight over one body, link or stream."""
    ground = [f for f in faults if f.kind in GROUND_KINDS]
    for a, b in itertools.combinations(ground, 2):
        what = _overlap(a, b)
        if what is not None:
            raise ConfigError(
                f"fault {b.index} ({b.kind}, [{b.at_s:g}, {b.until_s:g}) s) overlaps fault "
                f"{a.index} ({a.kind}, [{a.at_s:g}, {a.until_s:g}) s) on {what}: merge them "
                "into one window or move one")


def plan_from_dict(data: dict[str, Any], scenario: Scenario, context: str = RUN) -> FaultPlan:
    """Validate a parsed faults file against the scenario, for `context` ("run", the default:
    the world and agents; "ground-station"; "hil"). ConfigError names field and rule, and for a
    kind the context cannot apply, where it can be used."""
    if context not in CONTEXTS:
        raise ValueError(f"faults context {context!r} must be one of {', '.join(CONTEXTS)}")
    unknown = set(data) - {"fault"}
    if unknown:
        raise ConfigError(f"faults file: unknown table(s) {sorted(unknown)}; write "
                          "[[fault]] entries")
    entries = data.get("fault", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ConfigError("faults file: write each fault as a [[fault]] table")
    dt, n = scenario.timing.dt, scenario.swarm.n
    horizon = scenario.timing.duration_s
    out = []
    for i, e in enumerate(entries):
        kind = e.get("kind")
        if kind not in KINDS:
            raise ConfigError(f"fault {i}: kind = {kind!r} must be one of {', '.join(KINDS)}")
        if context not in _WHERE[kind]:
            raise ConfigError(f"fault {i} ({kind}): {_refusal(kind, context)}")
        allowed = {"kind", "at_s"} | _FIELDS[kind] | ({"until_s"} if kind in _WINDOWED else set())
        extra = set(e) - allowed
        if extra:
            raise ConfigError(f"fault {i} ({kind}): unknown field(s) {sorted(extra)}; "
                              f"allowed: {sorted(allowed)}")
        if "at_s" not in e:
            raise ConfigError(f"fault {i} ({kind}): at_s is missing")
        at = _num(i, "at_s", e["at_s"], 0.0, horizon)
        start = round(at / dt)
        end, until = start + 1, at + dt
        if kind in _WINDOWED:
            if "until_s" not in e:
                raise ConfigError(f"fault {i} ({kind}): until_s is missing")
            until = _num(i, "until_s", e["until_s"], 0.0, math.inf)
            end = round(until / dt)
            if end <= start:
                raise ConfigError(f"fault {i} ({kind}): until_s = {until:g} must be after "
                                  f"at_s = {at:g} by at least one tick ({dt:g} s)")
        kw = _targets(i, kind, e, n, context, len(intruder_specs(scenario))) | \
            _params(i, kind, e)
        if kind == "stall":
            until = at + kw["stall_s"]
        if kind == "motive_restart":
            until = at + kw["down_s"]
        out.append(Fault(index=i, kind=kind, start=start, end=end, at_s=at, until_s=until,
                         **kw))
    if context != RUN:
        _check_overlaps(out)
    return FaultPlan(tuple(out))


def load_faults(path: Path | str, scenario: Scenario, context: str = RUN) -> FaultPlan:
    """Read and validate a faults TOML file for `context` (ConfigError before anything
    starts)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read the faults file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"faults file {path} is not TOML: {exc}") from None
    try:
        return plan_from_dict(data, scenario, context)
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

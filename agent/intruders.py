"""Intruder strategies: how each intruder flies. Pure, vectorized, a plug-in point.

Section II's intruder flies a straight line at constant velocity through O. The paper's future
work asks for "multiple intruders that are performing evasive strategies"; this module is where
an intruder's motion is decided, for the world process (`simulator.model`), the Monte Carlo
engine (`simulator.multi`), `mosquito verify` (which re-runs the world model) and the ground
station's virtual intruders (`ground_station.referee`): one implementation.

A strategy is an `IntruderStrategy`: a name, a parameter dataclass (the scenario's
`[intruder] params` table is checked against it), a `layout` that turns the seed's placement
of an intruder (the aim point, heading and arrival time drawn as `simulator.initial` always drew
them) into one or more straight courses (a decoy pair has two bodies), and a `step` that moves
every body of that strategy from t_k to t_{k+1}. Every array has leading batch axes (trials,
intruders) and the functions broadcast over them. A strategy that reacts to guardians
(`reactive`) receives the guardians within its own sensing range (`Sensed`): the framework
applies the range, so no strategy sees more than its intruder could.

Built-ins (all registered under the entry-point group ``mosquito.intruders``, as plug-ins are;
see docs/strategies.md):

- ``straight``: the paper's, r_T(t) = r_T(0) + v_T t (today's behaviour, bit for bit);
- ``offset``: a straight line that misses the aim point by `miss_m` (left of its heading);
- ``weave``: the straight course plus a lateral sinusoid of amplitude `amplitude_m` and period
  `period_s` (peak lateral acceleration A (2 pi / P)^2, refused above the intruder's u_max);
- ``evasive``: straight until a guardian is within its sensing range, then it turns away from
  the guardians it senses (their directions weighted by 1 / distance, so the nearest dominate)
  at its maximum lateral acceleration u_max, keeping its speed v_T (a turn rate of
  u_max / v_T); once clear it turns back to its course heading;
- ``decoy``: a pair on straight lines: the lead passes the aim point at the drawn time, the
  follower `delay_s` later on a heading turned by `angle_deg`.

Time is t = k dt, evaluated from the course where a strategy is on it (no accumulated rounding);
an evading body is integrated with the trapezoid rule.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.errors import ConfigError
from agent.plugins import NoParams, Registered, build_params, find, load_group

#: the entry-point group of intruder strategies
GROUP = "mosquito.intruders"


# ---- the data a strategy works on ------------------------------------------------------------


@dataclass(frozen=True)
class Course:
    """A straight course: position r0 at t = 0 and constant velocity v, (..., 2) each."""

    r0: np.ndarray
    v: np.ndarray

    def at(self, t: float) -> np.ndarray:
        """r0 + v t [m]."""
        return self.r0 + self.v * t


@dataclass(frozen=True)
class Placement:
    """Where the seed puts one intruder (`simulator.initial.place_intruder`'s draws).

    It passes `aim` (+ `miss` to the left of its heading) at time `arrival`, heading `unit`,
    at `speed`. Shapes: aim, unit (..., 2); arrival (...)."""

    aim: np.ndarray
    unit: np.ndarray
    arrival: np.ndarray
    miss: float
    speed: float

    def course(self, *, turn_rad: float = 0.0, delay_s: float = 0.0, extra_miss: float = 0.0
               ) -> Course:
        """The straight course through the aim point; `turn_rad` turns the heading (counter-
        clockwise), `delay_s` passes it later, `extra_miss` moves the line further left."""
        unit = self.unit
        if turn_rad:
            c, s = math.cos(turn_rad), math.sin(turn_rad)
            unit = np.stack([c * unit[..., 0] - s * unit[..., 1],
                             s * unit[..., 0] + c * unit[..., 1]], axis=-1)
        normal = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
        v = self.speed * unit
        arrival = self.arrival + delay_s if delay_s else self.arrival
        r0 = self.aim + self.miss * normal - v * arrival[..., None]
        if extra_miss:
            r0 = r0 + extra_miss * normal
        return Course(r0, v)


@dataclass(frozen=True)
class Body:
    """One intruder's own limits, resolved from its `[intruder]` table."""

    speed: float
    """v_T [m/s]"""
    u_max: float
    """its acceleration bound [m/s^2] (default: the guardians' vehicle u_max)"""
    sense_range: float
    """how far it senses guardians [m] (default: rho_a)"""
    dt: float
    """the tick [s]"""


@dataclass(frozen=True)
class IntruderState:
    """Intruders at one tick: (..., 2) positions and velocities, their courses, and a per-body
    integer `mode` that the strategy owns (0: on its course)."""

    pos: np.ndarray
    vel: np.ndarray
    course: Course
    mode: np.ndarray

    def take(self, idx) -> IntruderState:
        """The bodies `idx` (an index into the intruder axis, the last batch axis)."""
        return IntruderState(self.pos[..., idx, :], self.vel[..., idx, :],
                             Course(self.course.r0[..., idx, :], self.course.v[..., idx, :]),
                             self.mode[..., idx])


@dataclass(frozen=True)
class Sensed:
    """The guardians an intruder senses: (..., N, 2) positions and velocities and a (..., N)
    mask of those within its sensing range (and tracked)."""

    pos: np.ndarray
    vel: np.ndarray
    mask: np.ndarray


Layout = Callable[[Any, Placement], list[Course]]
Step = Callable[[Any, Body, IntruderState, float, "Sensed | None"], IntruderState]


def _one_course(params: Any, place: Placement) -> list[Course]:
    return [place.course()]


@dataclass(frozen=True)
class IntruderStrategy:
    """An intruder strategy, as registered under ``mosquito.intruders``."""

    name: str
    summary: str
    """one line for `mosquito strategies`"""
    step: Step
    """(params, body, state at t_k, t_{k+1}, sensed guardians or None) -> state at t_{k+1};
    pure, broadcasting over the leading axes of the state"""
    params: type = NoParams
    """a frozen dataclass: the `[intruder] params` table is built into it (defaults apply)"""
    layout: Layout = _one_course
    """(params, placement) -> the straight course of each of its `bodies`, at t = 0"""
    bodies: int = 1
    reactive: bool = False
    """whether `step` reads the guardians (otherwise it gets None)"""
    check: Callable[[Any, Body], str | None] | None = None
    """(params, body) -> why these parameters cannot be flown, or None"""

    def start(self, params: Any, place: Placement) -> list[IntruderState]:
        """Each body's state at t = 0: on its course."""
        out = []
        for course in self.layout(params, place):
            out.append(IntruderState(course.at(0.0), course.v.copy(), course,
                                     np.zeros(course.r0.shape[:-1], dtype=np.int8)))
        if len(out) != self.bodies:
            raise ConfigError(f"intruder strategy {self.name!r}: its layout gave {len(out)} "
                              f"courses for {self.bodies} bodies")
        return out


# ---- the built-in strategies -----------------------------------------------------------------


def _straight(params: Any, body: Body, s: IntruderState, t1: float, sensed) -> IntruderState:
    c = s.course
    return IntruderState(c.r0 + c.v * t1, c.v.copy(), c, s.mode)


@dataclass(frozen=True)
class OffsetParams:
    miss_m: float = 0.5
    """how far the line passes from the aim point, to the left of the heading [m]"""


def _offset_layout(params: OffsetParams, place: Placement) -> list[Course]:
    return [place.course(extra_miss=params.miss_m)]


@dataclass(frozen=True)
class WeaveParams:
    amplitude_m: float = 0.3
    """lateral amplitude A [m]"""
    period_s: float = 4.0
    """period P [s]"""
    phase_deg: float = 0.0
    """phase at t = 0 [deg]"""


def _weave(params: WeaveParams, body: Body, s: IntruderState, t1: float, sensed
           ) -> IntruderState:
    c = s.course
    w = 2.0 * math.pi / params.period_s
    arg = w * t1 + math.radians(params.phase_deg)
    unit = c.v / body.speed
    normal = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
    a = params.amplitude_m
    pos = c.r0 + c.v * t1 + (a * math.sin(arg)) * normal
    vel = c.v + (a * w * math.cos(arg)) * normal
    return IntruderState(pos, vel, c, s.mode)


def _weave_check(params: WeaveParams, body: Body) -> str | None:
    if params.period_s <= 0 or not math.isfinite(params.period_s):
        return f"params.period_s = {params.period_s} must be a positive finite number"
    if params.amplitude_m < 0 or not math.isfinite(params.amplitude_m):
        return f"params.amplitude_m = {params.amplitude_m} must be a finite number >= 0"
    peak = params.amplitude_m * (2.0 * math.pi / params.period_s) ** 2
    if peak > body.u_max * (1 + 1e-9):
        return (f"a weave of amplitude {params.amplitude_m} m and period {params.period_s} s "
                f"needs a lateral acceleration of {peak:.4g} m/s^2, more than the intruder's "
                f"u_max = {body.u_max:g}: lower the amplitude, lengthen the period or raise "
                "u_max")
    return None


@dataclass(frozen=True)
class EvasiveParams:
    """The evasive intruder has no parameters of its own: its speed, acceleration bound and
    sensing range are the intruder's (`v_t`/`gamma`, `u_max`, `sense_range`)."""


#: squared distance floor [m^2] in the evasive intruder's weights
_D2_FLOOR = 1e-6


def _evasive(params: Any, body: Body, s: IntruderState, t1: float, sensed: Sensed
             ) -> IntruderState:
    """Constant speed v_T, turning at most at the rate u_max / v_T (a lateral acceleration of
    u_max): toward the direction away from the guardians it senses (the sum of the unit
    directions from each, weighted by 1 / distance), or, once clear, back to its course
    heading, which it takes exactly when it is within one tick's turn of it. Until it first
    senses a guardian it is on its course, r0 + v t exactly; only the bodies that have are
    integrated (the same bits, less work)."""
    c = s.course
    threat = np.any(sensed.mask, axis=-1)
    active = threat | (s.mode > 0)
    pos1 = c.r0 + c.v * t1
    v1 = c.v.copy()
    if not active.any():
        return IntruderState(pos1, v1, c, s.mode)
    rows = np.nonzero(active)
    n = sensed.mask.shape[-1]
    g_pos = np.broadcast_to(sensed.pos, (*active.shape, n, 2))[rows]
    mask = np.broadcast_to(sensed.mask, (*active.shape, n))[rows]
    pos, vel, cv, sees = s.pos[rows], s.vel[rows], c.v[rows], threat[rows]
    dt = body.dt
    d = g_pos - pos[:, None, :]
    d2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    w = np.where(mask, 1.0 / np.maximum(d2, _D2_FLOOR), 0.0)
    away = -np.sum(w[..., None] * d, axis=-2)
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    want = np.where(sees, np.arctan2(away[:, 1], away[:, 0]), np.arctan2(cv[:, 1], cv[:, 0]))
    diff = np.remainder(want - heading + math.pi, 2.0 * math.pi) - math.pi
    turn = body.u_max / body.speed * dt
    h1 = heading + np.clip(diff, -turn, turn)
    new_v = body.speed * np.stack([np.cos(h1), np.sin(h1)], axis=-1)
    home = ~sees & (np.abs(diff) <= turn)  # clear, and its course heading is within a turn
    new_v = np.where(home[:, None], cv, new_v)
    pos1[rows] = pos + 0.5 * (vel + new_v) * dt
    v1[rows] = new_v
    return IntruderState(pos1, v1, c, active.astype(np.int8))


@dataclass(frozen=True)
class DecoyParams:
    delay_s: float = 1.0
    """the follower passes the aim point this long after the lead [s]"""
    angle_deg: float = 45.0
    """the follower's heading, turned from the lead's (counter-clockwise) [deg]"""


def _decoy_layout(params: DecoyParams, place: Placement) -> list[Course]:
    return [place.course(),
            place.course(turn_rad=math.radians(params.angle_deg), delay_s=params.delay_s)]


def _decoy_check(params: DecoyParams, body: Body) -> str | None:
    if params.delay_s < 0 or not math.isfinite(params.delay_s):
        return f"params.delay_s = {params.delay_s} must be a finite number >= 0"
    if not math.isfinite(params.angle_deg):
        return f"params.angle_deg = {params.angle_deg} must be a finite number"
    return None


def _offset_check(params: OffsetParams, body: Body) -> str | None:
    if not math.isfinite(params.miss_m):
        return f"params.miss_m = {params.miss_m} must be a finite number"
    return None


STRAIGHT = IntruderStrategy(
    "straight", "the paper's: constant velocity on a straight line through the aim point",
    _straight)
OFFSET = IntruderStrategy(
    "offset", "a straight line that misses the aim point by miss_m", _straight,
    params=OffsetParams, layout=_offset_layout, check=_offset_check)
WEAVE = IntruderStrategy(
    "weave", "the straight course plus a lateral sinusoid (amplitude_m, period_s, phase_deg)",
    _weave, params=WeaveParams, check=_weave_check)
EVASIVE = IntruderStrategy(
    "evasive", "straight until it senses a guardian, then turns away at u_max; resumes its "
    "heading when clear", _evasive, params=EvasiveParams, reactive=True)
DECOY = IntruderStrategy(
    "decoy", "a pair: the lead draws the swarm, the follower comes delay_s later, turned by "
    "angle_deg", _straight, params=DecoyParams, layout=_decoy_layout, bodies=2,
    check=_decoy_check)

BUILTIN: dict[str, IntruderStrategy] = {s.name: s for s in (STRAIGHT, OFFSET, WEAVE, EVASIVE,
                                                             DECOY)}


# ---- the registry ----------------------------------------------------------------------------


@functools.cache
def registry() -> dict[str, Registered]:
    """Every intruder strategy installed, by name."""
    return load_group(GROUP, IntruderStrategy, BUILTIN)


def strategy(name: str) -> IntruderStrategy:
    """The strategy called `name`, or a ConfigError listing those installed."""
    return find(GROUP, registry(), name, "intruder strategy")


# ---- the intruders of a scenario -------------------------------------------------------------


@dataclass(frozen=True)
class IntruderSpec:
    """One intruder body of a scenario."""

    index: int
    """0..K-1; its body id is INTRUDER_ID + index"""
    table: int
    """which `[[intruder]]` table it comes from"""
    copy: int
    """which of that table's `count` copies (each has its own draws)"""
    role: int
    """which of its strategy's bodies (a decoy: 0 the lead, 1 the follower)"""
    strategy: IntruderStrategy
    params: Any
    body: Body


def intruder_specs(scenario) -> tuple[IntruderSpec, ...]:
    """Every intruder body of the scenario, in id order: table by table, copy by copy, body by
    body. Raises ConfigError for an unknown strategy, bad parameters or limits."""
    out: list[IntruderSpec] = []
    p, v = scenario.perception, scenario.vehicle
    for t, cfg in enumerate(scenario.intruders):
        where = "intruder" if t == 0 and len(scenario.intruders) == 1 else f"intruder[{t}]"
        strat = strategy(cfg.strategy)
        params = build_params(strat.params, cfg.params, f"{where}.params")
        body = Body(speed=scenario.speed_of(cfg),
                    u_max=cfg.u_max if cfg.u_max is not None else v.u_max,
                    sense_range=cfg.sense_range if cfg.sense_range is not None else p.rho_a,
                    dt=scenario.timing.dt)
        if strat.check is not None:
            why = strat.check(params, body)
            if why:
                raise ConfigError(f"{where} (strategy {strat.name!r}): {why}")
        for copy in range(cfg.count):
            for role in range(strat.bodies):
                out.append(IntruderSpec(len(out), t, copy, role, strat, params, body))
    return tuple(out)


@dataclass
class Intruders:
    """The K intruders of a scenario, started and stepped together over any batch shape.

    Bodies of one table are stepped in one call of their strategy (axis -2 of the arrays is the
    intruder axis); guardians are given as (..., N, 2) and broadcast to every intruder."""

    specs: tuple[IntruderSpec, ...]
    groups: list[tuple[IntruderSpec, np.ndarray]] = field(default_factory=list)

    def __post_init__(self) -> None:
        tables: dict[int, list[int]] = {}
        for s in self.specs:
            tables.setdefault(s.table, []).append(s.index)
        self.groups = [(self.specs[idx[0]], np.asarray(idx)) for idx in tables.values()]

    @classmethod
    def of(cls, scenario) -> Intruders:
        return cls(intruder_specs(scenario))

    @property
    def k(self) -> int:
        return len(self.specs)

    @property
    def reactive(self) -> bool:
        return any(s.strategy.reactive for s in self.specs)

    def start(self, placements: list[Placement]) -> IntruderState:
        """The state at t = 0 from one placement per table copy (in `specs` order)."""
        parts: list[IntruderState] = []
        it = iter(placements)
        for s in self.specs:
            if s.role == 0:
                parts.extend(s.strategy.start(s.params, next(it)))
        return IntruderState(np.stack([p.pos for p in parts], axis=-2),
                             np.stack([p.vel for p in parts], axis=-2),
                             Course(np.stack([p.course.r0 for p in parts], axis=-2),
                                    np.stack([p.course.v for p in parts], axis=-2)),
                             np.stack([p.mode for p in parts], axis=-1))

    def step(self, s: IntruderState, t1: float, g_pos: np.ndarray | None = None,
             g_vel: np.ndarray | None = None, g_valid: np.ndarray | None = None,
             dt: float | None = None) -> IntruderState:
        """Every intruder from t_k to t1 = t_{k+1}, the guardians (..., N, 2) at t_k (g_valid:
        (..., N) which are tracked). dt: the step's length where it is not the scenario's tick
        (the ground station steps at its mocap frames)."""
        if len(self.groups) == 1:
            spec, idx = self.groups[0]
            return self._step_group(spec, s, t1, g_pos, g_vel, g_valid, dt)
        pos, vel, mode = s.pos.copy(), s.vel.copy(), s.mode.copy()
        for spec, idx in self.groups:
            sub = self._step_group(spec, s.take(idx), t1, g_pos, g_vel, g_valid, dt)
            pos[..., idx, :], vel[..., idx, :], mode[..., idx] = sub.pos, sub.vel, sub.mode
        return IntruderState(pos, vel, s.course, mode)

    @staticmethod
    def _step_group(spec: IntruderSpec, s: IntruderState, t1: float, g_pos, g_vel, g_valid,
                    dt: float | None = None) -> IntruderState:
        body = spec.body if dt is None else dataclasses.replace(spec.body, dt=float(dt))
        sensed = None
        if spec.strategy.reactive:
            if g_pos is None:
                raise ValueError(f"strategy {spec.strategy.name!r} needs the guardians")
            g_pos = np.asarray(g_pos, dtype=float)[..., None, :, :]
            g_vel = np.asarray(g_vel, dtype=float)[..., None, :, :]
            d = g_pos - s.pos[..., None, :]
            r = body.sense_range
            mask = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] <= r * r  # its own range
            if g_valid is not None:
                mask &= np.asarray(g_valid, dtype=bool)[..., None, :]
            sensed = Sensed(g_pos, g_vel, mask)
        return spec.strategy.step(spec.params, body, s, t1, sensed)


# ---- the command line ------------------------------------------------------------------------


def add_intruder_args(p) -> None:
    """`--intruders K`, `--intruder-strategy NAME` and `--assignment RULE` on a parser."""
    p.add_argument("--intruders", type=int, default=None, metavar="K",
                   help="fly K intruders (sets intruder.count of the scenario's one table)")
    p.add_argument("--intruder-strategy", default=None, metavar="NAME",
                   help="the intruders' strategy: straight, offset, weave, evasive, decoy or "
                   "an installed plug-in (`mosquito strategies`)")
    p.add_argument("--assignment", default=None, choices=("none", "nearer"),
                   help="how guardians share out several intruders (perception.assignment)")


def intruder_overrides(count: int | None, strategy_name: str | None,
                       assignment: str | None) -> dict[str, Any]:
    """The dotted-key overrides of those flags (the first intruder table's)."""
    out: dict[str, Any] = {}
    if count is not None:
        out["intruder.count"] = count
    if strategy_name is not None:
        out["intruder.strategy"] = strategy_name
    if assignment is not None:
        out["perception.assignment"] = assignment
    return out

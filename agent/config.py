"""Scenario configuration: frozen, typed dataclasses loaded once from TOML and passed down.

A scenario file has the sections `[vehicle]`, `[perception]`, `[gains]`, `[swarm]`,
`[intruder]` and `[timing]`, plus top-level `name` and `seed`. Every value is checked before
anything starts; a bad file is refused with a `ConfigError` that names the field, the value and
the rule it breaks (for example eq. (3), 0 < c < u_max / rho_a). Presets live beside this module
in `scenarios/*.toml` and are found by name (`fig5`, `static`, `testbed`).

Overrides are dotted keys (``{"swarm.n": 12}``): `load_scenario` applies them to the file's
data, `with_overrides` to a loaded scenario (through `dataclasses.replace`, each value checked as
the loader checks it; sweeps build thousands). `toml_text` is the one TOML writer
(`scenario_toml` for the children of a run). No module holds parameters of its own.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

from agent.errors import ConfigError
from agent.typed import _coerce, build_dataclass

_build = build_dataclass  # also agent.config.build_dataclass, for the vehicles file

SCENARIO_DIR = Path(__file__).with_name("scenarios")
#: guardians are body ids 0..N-1 and intruders from agent.messages.INTRUDER_ID = 1000 on
MAX_GUARDIANS = 999


class Formation(enum.StrEnum):
    """How the guardians are placed at t = 0."""

    ORBIT = "orbit"  # on orbits of the saturated central force, eq. (9), given (R_min, v_max)
    STATIC = "static"  # at rest on a ring of radius `ring_radius` around O
    RANDOM = "random"  # at rest, uniformly in the disk of radius `ring_radius`


class Spin(enum.StrEnum):
    """Sense of rotation of orbiting guardians (the sign of their angular momentum)."""

    CCW = "ccw"
    CW = "cw"
    RANDOM = "random"


class Aim(enum.StrEnum):
    """Where the intruder's straight line passes."""

    ORIGIN = "origin"  # through the protected point O (offset by `miss_distance`)
    GUARDIAN = "guardian"  # through guardian `aim_guardian`'s position at t = 0 (Prop. 1's case)


class Assignment(enum.StrEnum):
    """How a guardian picks its target among the intruders it has identified (docs/strategies.md).
    """

    NONE = "none"  # the nearest identified intruder within rho_p (the paper's rule)
    NEARER = "nearer"  # ... that no perceived teammate is nearer to (perception only)


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle as the world simulates it, and the limit (A3)."""

    u_max: float
    """acceleration bound ||a_P|| <= u_max of (A3) [m/s^2]"""
    delay_s: float = 0.0
    """pure actuation delay between a command and its effect [s] (testbed: about 0.17)"""
    lag_s: float = 0.0
    """first-order actuation lag time constant [s]; 0 = none"""
    accel_noise: float = 0.0
    """standard deviation of additive acceleration noise per axis [m/s^2]"""


@dataclass(frozen=True)
class PerceptionConfig:
    """Assumptions (A1) and (A2) of Section II."""

    rho_p: float
    """identity range: a body's kind is known once within rho_p [m]"""
    rho_a: float
    """awareness range: position and velocity are perceived within rho_a [m]"""
    cell_margin: float = 1.25
    """pose cells are cell_margin * sense range wide (>= 1, see `Scenario.cell_size`)"""
    assignment: Assignment = Assignment.NONE
    """how a guardian chooses among several identified intruders (docs/strategies.md)"""

    @property
    def alpha(self) -> float:
        """alpha = rho_p / rho_a, eq. (2)."""
        return self.rho_p / self.rho_a


@dataclass(frozen=True)
class GainsConfig:
    """Gains of the swarming control law, eqs. (5), (9) and (13)-(16)."""

    c: float
    """pursuit spring gain of eq. (5) [1/s^2]; eq. (3) requires 0 < c < u_max / rho_a"""
    b: float
    """pursuit damping gain of eq. (5) [1/s]"""
    k_center: float
    """central-force gain K_center of eq. (9) [1/s^2]"""
    u_center: float | None = None
    """saturation of F_center in eq. (9) [m/s^2]; None: the vehicle's u_max"""
    u_center_per_h: float = 0.0
    """testbed rule (Section IV-B): u_center + u_center_per_h * |h_des|, e.g. 1 + 0.6 |h_des|"""
    h_des: float | None = None
    """desired angular momentum of eq. (16) [m^2/s]; None disables F_angular"""
    k_damp: float = 0.0
    """damping gain K_damp of eq. (15) [1/s]; 0 disables F_damp"""
    r_max: float = math.inf
    """radius beyond which F_damp acts, eq. (15) [m]"""
    k_avoid: float = 0.0
    """collision-avoidance gain K_avoid of eq. (14) [m^2/s^2]; 0 disables F_avoid"""
    rho_avoid: float = 0.0
    """collision-avoidance range rho_avoid of eq. (14) [m]"""
    k_align: float = 0.0
    """velocity-alignment gain K_align [1/s] (beyond the paper, docs/theory.md): F_align =
    K_align (mean perceived teammate velocity within rho_align - v_i) while swarming; 0
    disables F_align"""
    rho_align: float | None = None
    """velocity-alignment range rho_align [m], 0 < rho_align <= rho_a ((A1) perceives
    velocities within rho_a only); None: perception.rho_a"""


@dataclass(frozen=True)
class SwarmConfig:
    """The guardians and their initial formation."""

    n: int
    """number of guardians N"""
    formation: Formation = Formation.ORBIT
    r_min: float | None = None
    """orbit: closest distance to O [m] (Fig. 4a)"""
    v_max: float | None = None
    """orbit: speed at closest approach [m/s] (Fig. 4a)"""
    eps: float | None = None
    """orbit: normalized energy of eq. (11), instead of (r_min, v_max)"""
    omega: float | None = None
    """orbit: roundness of eq. (12), instead of (r_min, v_max)"""
    spin: Spin = Spin.RANDOM
    ring_radius: float = 1.0
    """static and random formations: radius of the ring or disk [m]"""
    law: str = "paper"
    """the swarming law: "paper" (eq. 13's bracket) or a plug-in of the group mosquito.laws"""
    law_params: dict[str, Any] = field(default_factory=dict, hash=False)
    """the law's parameters (its own table; `mosquito strategies` lists them)"""


@dataclass(frozen=True)
class IntruderConfig:
    """An intruder table: its strategy, speed, limits and where the seed places it.

    The paper's intruder (Section II) is `strategy = "straight"`: constant velocity on a straight
    line. `count` copies of the table fly, each with its own draws (heading, arrival)."""

    v_t: float | None = None
    """speed v_T [m/s]; give this or `gamma`"""
    gamma: float | None = None
    """Gamma of eq. (2); the speed is then v_T = sqrt(2 u_max (rho_a + rho_p) / Gamma)"""
    heading_deg: float | None = None
    """direction of travel [deg from +x]; None: drawn uniformly from the seed"""
    aim: Aim = Aim.ORIGIN
    aim_guardian: int = 0
    """with aim = "guardian": the guardian whose initial position the line passes through"""
    miss_distance: float = 0.0
    """lateral offset of the line from the aim point [m]"""
    arrival_s: float | None = None
    """time at which it passes the aim point [s]; None: uniform in arrival_window_s"""
    arrival_window_s: tuple[float, float] = (2.0, 4.0)
    strategy: str = "straight"
    """an intruder strategy (`agent.intruders`, or a plug-in of the group mosquito.intruders)"""
    params: dict[str, Any] = field(default_factory=dict, hash=False)
    """the strategy's parameters (its own table; `mosquito strategies` lists them)"""
    count: int = 1
    """how many intruders this table makes, each with its own draws"""
    u_max: float | None = None
    """its acceleration bound [m/s^2]; None: the guardians' vehicle.u_max"""
    sense_range: float | None = None
    """how far it senses guardians (reactive strategies) [m]; None: perception.rho_a"""


class TimeMode(enum.StrEnum):
    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


@dataclass(frozen=True)
class TimingConfig:
    """Integration, run length and the rules that end a pursuit."""

    dt: float = 0.02
    """world tick and control period [s]"""
    duration_s: float = 20.0
    capture_hold_s: float = 2.0
    """Definition 1 on a finite horizon: captured once a pursuer has kept the target within
    rho_a for this long [s]"""
    agent_timeout_s: float = 2.0
    """lockstep: an agent that has not answered a tick for this long is declared lost [s]"""
    status_every: int = 25
    """agents publish their status every this many ticks, and on every phase change"""


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs, besides transport flags."""

    name: str
    vehicle: VehicleConfig
    perception: PerceptionConfig
    gains: GainsConfig
    swarm: SwarmConfig
    intruder: IntruderConfig = field(default_factory=IntruderConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    seed: int = 0
    more_intruders: tuple[IntruderConfig, ...] = ()
    """the `[[intruder]]` tables after the first (TOML: `intruder` is then an array of tables)"""

    @property
    def intruders(self) -> tuple[IntruderConfig, ...]:
        """Every intruder table, the first one first (each makes `count` intruders)."""
        return (self.intruder, *self.more_intruders)

    def speed_of(self, intruder: IntruderConfig) -> float:
        """An intruder table's speed [m/s], given or from its Gamma through eq. (2)."""
        if intruder.v_t is not None:
            return intruder.v_t
        p = self.perception
        return math.sqrt(2.0 * self.vehicle.u_max * (p.rho_a + p.rho_p) / intruder.gamma)

    # ---- derived quantities -------------------------------------------------------------
    @property
    def alpha(self) -> float:
        """alpha = rho_p / rho_a, eq. (2)."""
        return self.perception.alpha

    @property
    def v_t(self) -> float:
        """The (first) intruder's speed [m/s], given or from Gamma through eq. (2)."""
        return self.speed_of(self.intruder)

    @property
    def gamma(self) -> float:
        """Gamma = 2 u_max (rho_a + rho_p) / v_T^2, eq. (2)."""
        p = self.perception
        return 2.0 * self.vehicle.u_max * (p.rho_a + p.rho_p) / self.v_t**2

    @property
    def sense_range(self) -> float:
        """Range within which bodies' positions and velocities reach an agent [m].

        (A1) gives rho_a. Where collision avoidance reaches farther (the testbed's rho_avoid =
        2.0 m against rho_a = 0.6 m), anonymous positions and velocities are perceived out to
        rho_avoid, for eq. (14) only; identity (A2) and pursuit still use rho_p and rho_a.
        """
        g = self.gains
        return max(self.perception.rho_a, g.rho_avoid if g.k_avoid > 0 else 0.0)

    @property
    def cell_size(self) -> float:
        """Width of a pose cell [m]: at least the sense range, so 3 x 3 cells cover the disk."""
        return self.perception.cell_margin * self.sense_range

    @property
    def ticks(self) -> int:
        return int(round(self.timing.duration_s / self.timing.dt))

    def to_dict(self) -> dict[str, Any]:
        """A plain dict (TOML/msgpack/JSON-safe) that `scenario_from_dict` reads back: with one
        intruder table `intruder` is a table, with several an array of tables (empty strategy
        params are left out)."""
        d = _plain(dataclasses.asdict(self))
        if not d["swarm"].get("law_params"):
            d["swarm"].pop("law_params", None)
        more = d.pop("more_intruders")
        for table in (d["intruder"], *more):
            if not table.get("params"):
                table.pop("params", None)
        if more:
            d["intruder"] = [d["intruder"], *more]
        return d


# ---- loading and validation ------------------------------------------------------------------

_SECTIONS = {
    "vehicle": VehicleConfig,
    "perception": PerceptionConfig,
    "gains": GainsConfig,
    "swarm": SwarmConfig,
    "intruder": IntruderConfig,
    "timing": TimingConfig,
}


def preset_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_path(name_or_file: str | Path) -> Path:
    """Resolve a preset name (`fig5`) or a path to a TOML file."""
    path = Path(name_or_file)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"scenario file {str(path)!r} does not exist")
        return path
    preset = SCENARIO_DIR / f"{name_or_file}.toml"
    if not preset.is_file():
        raise ConfigError(
            f"unknown scenario {str(name_or_file)!r}: give a TOML file or one of the presets "
            f"{', '.join(preset_names())}"
        )
    return preset


def load_scenario(name_or_file: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load, override (dotted keys such as ``"swarm.n"``) and validate a scenario."""
    path = scenario_path(name_or_file)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    data.setdefault("name", path.stem)
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value)
    try:
        return scenario_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def with_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A validated copy of `scenario` with dotted-key overrides (``{"swarm.n": 12}``).

    ``section.field`` keys go through `dataclasses.replace`, each value type-checked as the
    TOML loader checks it; anything else (``seed``, a whole section, an unknown key) through
    the scenario's plain data. Either way the result and the ConfigError are those of
    `scenario_from_dict` on the overridden `to_dict()`."""
    by_section: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        section, dot, name = key.partition(".")
        if not dot or section not in _SECTIONS or name not in _hints(_SECTIONS[section]):
            return _with_overrides_as_data(scenario, overrides)
        by_section.setdefault(section, {})[name] = value
    changes = {}
    for section, cls in _SECTIONS.items():  # in the loader's order, so errors come in its order
        if section not in by_section:
            continue
        values, hints = by_section[section], _hints(cls)
        changes[section] = dataclasses.replace(getattr(scenario, section), **{
            f.name: _coerce(f"{section}.{f.name}", hints[f.name], values[f.name])
            for f in fields(cls) if f.name in values})
    result = dataclasses.replace(scenario, **changes)
    validate(result)
    return result


def _with_overrides_as_data(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    data = scenario.to_dict()
    for key, value in overrides.items():
        _set_dotted(data, key, value)
    return scenario_from_dict(data)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a `Scenario` from plain data (a parsed TOML file or run metadata)."""
    data = dict(data)
    known = {"name", "seed", *_SECTIONS}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} at top level: "
            f"allowed are {', '.join(sorted(known))}"
        )
    for required in ("vehicle", "perception", "gains", "swarm"):
        if required not in data:
            raise ConfigError(f"missing section [{required}]")
    tables = data.get("intruder", {})
    more: tuple[IntruderConfig, ...] = ()
    if isinstance(tables, list):  # [[intruder]]: an array of tables
        if not tables:
            raise ConfigError("[[intruder]] is an empty array: give at least one table")
        data["intruder"] = tables[0]
        more = tuple(_build(IntruderConfig, t, f"intruder[{k}]")
                     for k, t in enumerate(tables[1:], start=1))
    parts = {name: _build(cls, data.get(name, {}), name) for name, cls in _SECTIONS.items()}
    name = data.get("name", "scenario")
    if not isinstance(name, str):
        raise ConfigError(f"name = {name!r} must be a string")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed = {seed!r} must be a non-negative integer")
    scenario = Scenario(name=name, seed=seed, more_intruders=more, **parts)
    validate(scenario)
    return scenario


def validate(s: Scenario) -> None:
    """Check the rules between fields; raise `ConfigError` naming the field, value and rule."""
    v, p, g, w, t = s.vehicle, s.perception, s.gains, s.swarm, s.timing
    _positive("vehicle.u_max", v.u_max)
    _non_negative("vehicle.delay_s", v.delay_s)
    _non_negative("vehicle.lag_s", v.lag_s)
    _non_negative("vehicle.accel_noise", v.accel_noise)
    _positive("perception.rho_p", p.rho_p)
    _positive("perception.rho_a", p.rho_a)
    if p.rho_p >= p.rho_a:
        raise ConfigError(
            f"perception.rho_p = {p.rho_p} must be smaller than perception.rho_a = {p.rho_a} "
            "(assumption A2: rho_p < rho_a)"
        )
    if p.cell_margin < 1.0:
        raise ConfigError(f"perception.cell_margin = {p.cell_margin} must be >= 1")
    _positive("gains.c", g.c)
    _positive("gains.b", g.b)
    c_max = v.u_max / p.rho_a
    if g.c >= c_max:
        raise ConfigError(
            f"gains.c = {g.c} breaks eq. (3): 0 < c < u_max / rho_a = {v.u_max} / {p.rho_a} "
            f"= {c_max:.6g}; lower c"
        )
    _positive("gains.k_center", g.k_center)
    if g.u_center is not None:
        _positive("gains.u_center", g.u_center)
    _non_negative("gains.u_center_per_h", g.u_center_per_h)
    if g.h_des is not None:
        _finite("gains.h_des", g.h_des)
    _non_negative("gains.k_damp", g.k_damp)
    _positive("gains.r_max", g.r_max, allow_inf=True)
    _non_negative("gains.k_avoid", g.k_avoid)
    _non_negative("gains.rho_avoid", g.rho_avoid)
    if g.k_avoid > 0 and g.rho_avoid <= 0:
        raise ConfigError(f"gains.rho_avoid = {g.rho_avoid} must be > 0 when gains.k_avoid > 0")
    _non_negative("gains.k_align", g.k_align)
    if g.rho_align is not None and not 0 < g.rho_align <= p.rho_a:
        raise ConfigError(f"gains.rho_align = {g.rho_align} must satisfy 0 < rho_align <= "
                          f"perception.rho_a = {p.rho_a} (assumption A1: velocities are "
                          "perceived within rho_a only)")
    if w.n < 1:
        raise ConfigError(f"swarm.n = {w.n} must be at least 1")
    if w.n > MAX_GUARDIANS:
        raise ConfigError(f"swarm.n = {w.n}: at most {MAX_GUARDIANS} guardians (body ids from "
                          f"{MAX_GUARDIANS + 1} on are the intruders')")
    if w.formation is Formation.ORBIT:
        by_rv = w.r_min is not None and w.v_max is not None
        by_eo = w.eps is not None and w.omega is not None
        if by_rv == by_eo:
            raise ConfigError(
                "swarm.formation = 'orbit' needs either (r_min, v_max) or (eps, omega), not both "
                f"and not neither (got r_min={w.r_min}, v_max={w.v_max}, eps={w.eps}, "
                f"omega={w.omega})"
            )
        if by_rv:
            _non_negative("swarm.r_min", w.r_min)
            _positive("swarm.v_max", w.v_max)
            u_c = g.u_center if g.u_center is not None else v.u_max
            if w.r_min > w.v_max**2 / u_c * (1 + 1e-9):
                raise ConfigError(
                    f"swarm.r_min = {w.r_min} exceeds v_max^2 / u_max = {w.v_max**2 / u_c:.6g}: "
                    "no orbit of the saturated central force has that shape (Fig. 4a)"
                )
        else:
            _positive("swarm.eps", w.eps)
            if not 0.0 <= w.omega <= 1.0:
                raise ConfigError(f"swarm.omega = {w.omega} must be in [0, 1] (eq. 12)")
    _positive("swarm.ring_radius", w.ring_radius)
    for k, table in enumerate(s.intruders):
        _validate_intruder(table, "intruder" if len(s.intruders) == 1 else f"intruder[{k}]", w)
    from agent import laws  # the plug-ins and their parameters
    from agent.intruders import intruder_specs

    intruder_specs(s)
    laws.resolve(s)
    _positive("timing.dt", t.dt)
    _positive("timing.duration_s", t.duration_s)
    if t.duration_s < t.dt:
        raise ConfigError(
            f"timing.duration_s = {t.duration_s} is shorter than one tick, dt = {t.dt}"
        )
    _positive("timing.capture_hold_s", t.capture_hold_s)
    _positive("timing.agent_timeout_s", t.agent_timeout_s)
    if t.status_every < 1:
        raise ConfigError(f"timing.status_every = {t.status_every} must be at least 1")


def _validate_intruder(i: IntruderConfig, where: str, w: SwarmConfig) -> None:
    if (i.v_t is None) == (i.gamma is None):
        raise ConfigError(
            f"[{where}] needs exactly one of v_t and gamma (got v_t={i.v_t}, gamma={i.gamma})"
        )
    if i.v_t is not None:
        _positive(f"{where}.v_t", i.v_t)
    if i.gamma is not None:
        _positive(f"{where}.gamma", i.gamma)
    if i.heading_deg is not None:
        _finite(f"{where}.heading_deg", i.heading_deg)
    if i.aim is Aim.GUARDIAN and not 0 <= i.aim_guardian < w.n:
        raise ConfigError(
            f"{where}.aim_guardian = {i.aim_guardian} is not a guardian id 0..{w.n - 1}"
        )
    _finite(f"{where}.miss_distance", i.miss_distance)
    if i.arrival_s is not None:
        _non_negative(f"{where}.arrival_s", i.arrival_s)
    lo, hi = i.arrival_window_s
    _non_negative(f"{where}.arrival_window_s", lo)
    if hi < lo:
        raise ConfigError(
            f"{where}.arrival_window_s = {list(i.arrival_window_s)} must be [lo, hi], lo <= hi"
        )
    if i.count < 1:
        raise ConfigError(f"{where}.count = {i.count} must be at least 1")
    if i.u_max is not None:
        _positive(f"{where}.u_max", i.u_max)
    if i.sense_range is not None:
        _non_negative(f"{where}.sense_range", i.sense_range)


# ---- helpers ---------------------------------------------------------------------------------


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ConfigError(f"{name} = {value} must be a finite number")


def _positive(name: str, value: float, allow_inf: bool = False) -> None:
    if math.isnan(value) or (math.isinf(value) and not allow_inf) or value <= 0:
        raise ConfigError(f"{name} = {value} must be a positive finite number")


def _non_negative(name: str, value: float) -> None:
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"{name} = {value} must be a finite number >= 0")


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {key!r}: {part!r} is not a section")
    node[parts[-1]] = value


def _plain(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    return value


# ---- writing TOML ----------------------------------------------------------------------------


def scenario_toml(scenario: Scenario) -> str:
    """TOML text that `load_scenario` reads back as the same scenario (children get this)."""
    return toml_text(scenario.to_dict())


def toml_text(data: Mapping[str, Any]) -> str:
    """TOML text of plain data that `tomllib` reads back as equal data (written by tomli-w).
    None is left out, as `to_dict` leaves it out; enums are written as their values. Raises
    ConfigError for a value TOML cannot hold."""
    import tomli_w

    try:
        return tomli_w.dumps(_toml_ready(data))
    except TypeError as exc:
        raise ConfigError(f"cannot write this to TOML: {exc}") from None


def _toml_ready(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _toml_ready(x) for k, x in v.items() if x is not None}
    if isinstance(v, list | tuple):
        return [_toml_ready(x) for x in v]
    if isinstance(v, enum.Enum):
        return v.value
    return v

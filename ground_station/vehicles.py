"""The vehicles file: which Motive rigid body is which guardian, and how to fly it. TOML.

Sections (see `vehicles/testbed.toml` for a commented example):

- top level `scenario` (optional): the scenario preset or file the flight uses (a relative path
  is relative to the vehicles file's folder);
- `[mocap]`: Motive server, multicast or unicast, ports, the NatNet version asked for, how long
  to wait for the server info, the axis convention (Y-up or Z-up), the origin O, the velocity
  filter and the staleness timeout;
- `[serial]`: baud rate, how long to wait for the Arduino's READY, the command timeout;
- `[flight]` (optional): the take-off, hover and landing settings of the flight sequencer
  (`FlightConfig`; a file without it flies with the defaults);
- `[sticks]`: stick mapping defaults for every vehicle (`sticks.StickConfig` and its tables);
- `[[vehicle]]`: one table per vehicle: guardian `id`, Motive `rigid_body` id, `serial` URL
  (anything `serial.serial_for_url` opens), optional `name`, `yaw_offset_deg` and a
  `[vehicle.sticks]` table merged over the defaults.

Everything is checked before anything starts; a bad file is refused with a `ConfigError` naming
the field, the value and the rule.
"""

from __future__ import annotations

import dataclasses
import enum
import ipaddress
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from agent.config import build_dataclass
from agent.errors import ConfigError
from ground_station.poses import Axis
from ground_station.sticks import ChannelConfig, StickConfig

VEHICLES_DIR = Path(__file__).with_name("vehicles")
US_LIMITS = (800, 2200)
"""pulse widths the firmware accepts [us]"""


class MocapTransport(enum.StrEnum):
    MULTICAST = "multicast"
    UNICAST = "unicast"


@dataclass(frozen=True)
class MocapConfig:
    server: str = "127.0.0.1"
    """Motive host (the NatNet server) [IPv4]"""
    local: str = "0.0.0.0"
    """local interface to receive on [IPv4]"""
    transport: MocapTransport = MocapTransport.MULTICAST
    multicast_group: str = "239.255.42.99"
    command_port: int = 1510
    data_port: int = 1511
    version: str = "4.1"
    """NatNet version asked for in NAT_CONNECT ("3.0" .. "4.1"); frames are read with the one
    the server info names"""
    info_timeout_s: float = 3.0
    """no server info after this long: say so, and read the frames by their layout [s]"""
    axis: Axis = Axis.Y_UP
    origin: tuple[float, float] = (0.0, 0.0)
    """where O is, measured from Motive's origin along the world's x and y axes (subtracted
    from every mapped position, so O becomes (0, 0)) [m]"""
    velocity_filter: float = 0.6
    """alpha of the velocity low-pass, 1 = plain differences"""
    timeout_s: float = 0.1
    """a vehicle without a valid pose for this long is stale: failsafe sticks [s]"""
    keepalive_s: float = 1.0
    """unicast: keep-alive period [s]"""

    @property
    def natnet_version(self) -> tuple[int, int]:
        major, minor = self.version.split(".")
        return int(major), int(minor)


@dataclass(frozen=True)
class SerialConfig:
    baud: int = 115200
    ready_timeout_s: float = 5.0
    """wait this long for the Arduino's READY after opening (opening resets a Nano) [s]"""
    command_timeout_s: float = 0.25
    """a vehicle without a fresh command for this long is stale: failsafe sticks [s]"""
    keepalive_hz: float = 25.0
    """failsafe and idle frames are repeated at this rate (the Arduino's own failsafe fires
    after 100 ms of silence) [Hz]"""


@dataclass(frozen=True)
class FlightConfig:
    """The flight sequencer's settings before and after the mission (`flight.FlightSequencer`)."""

    hold_kp: float = 1.0
    """position hold: a = -kp (r - r_hold) - kd v [1/s^2]"""
    hold_kd: float = 1.5
    """position hold damping [1/s]"""
    hold_max: float = 1.0
    """position hold: |a| limit [m/s^2]"""
    hover_tol_m: float = 0.1
    """hovering: |z - z_des| within this [m]"""
    hover_vz: float = 0.25
    """hovering: |v_z| below this [m/s]"""
    hover_hold_s: float = 0.5
    """every vehicle hovers this long before the mission starts [s]"""
    land_rate: float = 0.4
    """landing: z_des descends at this rate [m/s]"""
    landed_z: float = 0.08
    """landed: every vehicle below this height [m]"""
    land_timeout_s: float = 10.0
    """landing ends (throttle cut, disarm) after this long even if not landed [s]"""


@dataclass(frozen=True)
class VehicleSpec:
    id: int
    """guardian id (0..N-1)"""
    rigid_body: int
    """Motive streaming id of its rigid body"""
    serial: str
    """serial URL of its Arduino (a device path, socket://host:port, ...)"""
    name: str = ""
    yaw_offset_deg: float = 0.0
    """added to the heading measured from the rigid body's x axis [deg]"""
    sticks: StickConfig = field(default_factory=StickConfig)


@dataclass(frozen=True)
class VehiclesConfig:
    vehicles: tuple[VehicleSpec, ...]
    mocap: MocapConfig = field(default_factory=MocapConfig)
    serial: SerialConfig = field(default_factory=SerialConfig)
    scenario: str | None = None
    flight: FlightConfig = field(default_factory=FlightConfig)

    def by_rigid_body(self) -> dict[int, VehicleSpec]:
        return {v.rigid_body: v for v in self.vehicles}

    def with_serial(self, urls: list[str]) -> VehiclesConfig:
        """A copy with the serial URLs replaced, in vehicle order (the --serial flags)."""
        if len(urls) != len(self.vehicles):
            raise ConfigError(
                f"{len(urls)} --serial URL(s) given for {len(self.vehicles)} vehicles: give one "
                "per [[vehicle]], in file order"
            )
        return dataclasses.replace(self, vehicles=tuple(
            dataclasses.replace(v, serial=u) for v, u in zip(self.vehicles, urls, strict=True)))


def vehicles_path(name_or_file: str | Path) -> Path:
    path = Path(name_or_file)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"vehicles file {str(path)!r} does not exist")
        return path
    preset = VEHICLES_DIR / f"{name_or_file}.toml"
    if not preset.is_file():
        known = ", ".join(sorted(p.stem for p in VEHICLES_DIR.glob("*.toml")))
        raise ConfigError(f"unknown vehicles file {str(name_or_file)!r}: give a TOML file or "
                          f"one of {known}")
    return preset


def load_vehicles(name_or_file: str | Path) -> VehiclesConfig:
    """Load and check a vehicles file; a relative `scenario` path in it is made relative to the
    file's folder (a preset name stays a name)."""
    path = vehicles_path(name_or_file)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    try:
        cfg = vehicles_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    scenario = scenario_beside(cfg.scenario, path.parent)
    return cfg if scenario == cfg.scenario else dataclasses.replace(cfg, scenario=scenario)


def scenario_beside(scenario: str | None, folder: Path) -> str | None:
    """A vehicles file's `scenario`, resolved from the file's `folder`: a relative path (it ends
    in .toml or names a folder) is joined to it; a preset name or an absolute path is kept."""
    if scenario is None:
        return None
    p = Path(scenario)
    if p.is_absolute() or (p.suffix != ".toml" and len(p.parts) == 1):
        return scenario
    return str(folder / p)


def vehicles_from_dict(data: Mapping[str, Any]) -> VehiclesConfig:
    known = {"scenario", "mocap", "serial", "flight", "sticks", "vehicle"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} at top level: allowed are "
                          f"{', '.join(sorted(known))}")
    scenario = data.get("scenario")
    if scenario is not None and not isinstance(scenario, str):
        raise ConfigError(f"scenario = {scenario!r} must be a string")
    mocap = build(MocapConfig, data.get("mocap", {}), "mocap")
    serial = build(SerialConfig, data.get("serial", {}), "serial")
    flight = build(FlightConfig, data.get("flight", {}), "flight")
    defaults = data.get("sticks", {})
    if not isinstance(defaults, Mapping):
        raise ConfigError("[sticks] must be a table")
    raw_vehicles = data.get("vehicle")
    if not isinstance(raw_vehicles, list) or not raw_vehicles:
        raise ConfigError("no [[vehicle]] tables: list at least one vehicle")
    vehicles = []
    for k, raw in enumerate(raw_vehicles):
        where = f"vehicle[{k}]"
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where} must be a table")
        raw = dict(raw)
        raw["sticks"] = _merge(defaults, raw.get("sticks", {}), f"{where}.sticks")
        vehicles.append(build(VehicleSpec, raw, where))
    cfg = VehiclesConfig(tuple(vehicles), mocap, serial, scenario, flight)
    validate(cfg)
    return cfg


def validate(cfg: VehiclesConfig) -> None:
    m, s = cfg.mocap, cfg.serial
    for name in ("server", "local", "multicast_group"):
        value = getattr(m, name)
        try:
            addr = ipaddress.IPv4Address(value)
        except ValueError:
            raise ConfigError(f"mocap.{name} = {value!r} must be an IPv4 address") from None
        if name == "multicast_group" and not addr.is_multicast:
            raise ConfigError(f"mocap.multicast_group = {value!r} is not a multicast address "
                              "(Motive's default is 239.255.42.99)")
    for name in ("command_port", "data_port"):
        _range(f"mocap.{name}", getattr(m, name), 1, 65535)
    if m.version not in ("3.0", "3.1", "4.0", "4.1"):
        raise ConfigError(f"mocap.version = {m.version!r} must be one of 3.0, 3.1, 4.0, 4.1")
    _range("mocap.velocity_filter", m.velocity_filter, 1e-6, 1.0)
    _positive("mocap.timeout_s", m.timeout_s)
    _positive("mocap.keepalive_s", m.keepalive_s)
    _positive("mocap.info_timeout_s", m.info_timeout_s)
    _range("serial.baud", s.baud, 300, 2_000_000)
    _positive("serial.ready_timeout_s", s.ready_timeout_s)
    _positive("serial.command_timeout_s", s.command_timeout_s)
    if not 10.0 < s.keepalive_hz <= 500.0:
        raise ConfigError(f"serial.keepalive_hz = {s.keepalive_hz} must be in (10, 500]: the "
                          "Arduino falls back to failsafe after 100 ms without a frame")
    for f in fields(FlightConfig):
        _positive(f"flight.{f.name}", getattr(cfg.flight, f.name))
    seen: dict[str, dict] = {"id": {}, "rigid_body": {}, "serial": {}}
    for k, v in enumerate(cfg.vehicles):
        where = f"vehicle[{k}]"
        _range(f"{where}.id", v.id, 0, 999)
        _range(f"{where}.rigid_body", v.rigid_body, 1, 2**31 - 1)
        if not v.serial:
            raise ConfigError(f"{where}.serial is empty: give the Arduino's port or URL")
        for key in seen:
            value = getattr(v, key)
            if value in seen[key]:
                raise ConfigError(f"{where}.{key} = {value!r} is already used by "
                                  f"vehicle[{seen[key][value]}]")
            seen[key][value] = k
        validate_sticks(v.sticks, f"{where}.sticks")


def validate_sticks(st: StickConfig, where: str) -> None:
    _range(f"{where}.full_tilt_deg", st.full_tilt_deg, 1.0, 80.0)
    _range(f"{where}.max_tilt_deg", st.max_tilt_deg, 0.0, st.full_tilt_deg)
    _positive(f"{where}.gravity", st.gravity)
    if st.n_channels > 8:
        raise ConfigError(f"{where}.aux has {len(st.aux)} channels: at most 4 (8 in all)")
    for k, us in enumerate(st.aux):
        _range(f"{where}.aux[{k}]", us, *US_LIMITS)
    for name in ("thro", "aile", "elev", "rudd"):
        ch: ChannelConfig = getattr(st, name)
        _range(f"{where}.{name}.min_us", ch.min_us, *US_LIMITS)
        _range(f"{where}.{name}.max_us", ch.max_us, ch.min_us + 1, US_LIMITS[1])
        _range(f"{where}.{name}.trim_us", ch.trim_us, -250.0, 250.0)
    a = st.altitude
    _range(f"{where}.altitude.hover_us", a.hover_us, st.thro.min_us, st.thro.max_us)
    _range(f"{where}.altitude.z_des", a.z_des, 0.05, 10.0)
    for name in ("kp", "ki", "kd", "i_limit_us"):
        _range(f"{where}.altitude.{name}", getattr(a, name), 0.0, 1e4)
    _range(f"{where}.yaw.kp", st.yaw.kp, 0.0, 1e4)
    _range(f"{where}.yaw.max_us", st.yaw.max_us, 0.0, 500.0)
    _range(f"{where}.failsafe.land_offset_us", st.failsafe.land_offset_us, -500.0, 0.0)


# ---- generic typed loading --------------------------------------------------------------------


def build(cls: type, raw: Any, where: str) -> Any:
    """A frozen dataclass from a TOML table: the project's one typed loader, with one rule more
    for this file: every number is finite (no inf in a vehicle's limits)."""
    obj = build_dataclass(cls, raw, where)
    _finite_fields(obj, where)
    return obj


def _finite_fields(obj: Any, where: str) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{where}.{f.name} = {value!r} must be a finite number")
        if dataclasses.is_dataclass(value):
            _finite_fields(value, f"{where}.{f.name}")


def _merge(base: Mapping, over: Any, where: str) -> dict:
    if not isinstance(over, Mapping):
        raise ConfigError(f"[{where}] must be a table")
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value, f"{where}.{key}")
        else:
            out[key] = value
    return out


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{name} = {value} must be > 0")


def _range(name: str, value: float, lo: float, hi: float) -> None:
    if not lo <= value <= hi:
        raise ConfigError(f"{name} = {value} must be in [{lo}, {hi}]")

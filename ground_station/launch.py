"""`mosquito ground-station`: load and check everything, open the links, fly, land, summarise.

`main(args)` is the command's handler. Everything is checked before anything starts: the
vehicles file, the scenario (the number of guardians is the vehicles file's; `--set KEY=VALUE`
overrides a scenario value) and the drill's `--faults` file. Zenoh: with `--connect` the
station is a client of that router (`mosquito router`, or the HIL runner's); with only
`--listen` it hosts the router itself, so agents on the vehicles' computers can `--connect` to
it. The first SIGINT or SIGTERM ends the mission and lands (run_end stops the agents); a second
one stops at once (the Arduinos fall back to their failsafe); the handlers only count
(`install_signals`). `--check-links` runs `check_links`, the bench check, instead.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys

from agent.errors import ConfigError, TransportError


def _vehicles(args):
    from ground_station.vehicles import MocapTransport, load_vehicles, validate

    cfg = load_vehicles(args.vehicles)
    if args.serial:
        cfg = cfg.with_serial(args.serial)
    m = cfg.mocap
    changes = {}
    if args.natnet_server:
        changes["server"] = args.natnet_server
    if args.local:
        changes["local"] = args.local
    if args.multicast:
        changes["transport"] = MocapTransport.MULTICAST
    if args.unicast:
        changes["transport"] = MocapTransport.UNICAST
    if args.command_port is not None:
        changes["command_port"] = args.command_port
    if args.data_port is not None:
        changes["data_port"] = args.data_port
    cfg = dataclasses.replace(cfg, mocap=dataclasses.replace(m, **changes))
    validate(cfg)
    return cfg


def flight_scenario(args, vcfg):
    """The scenario of the flight: `--scenario`, else the vehicles file's, else testbed; with
    `--seed` and `--set` applied, and swarm.n = the vehicles file's count (said on stderr when
    the scenario's differs; an explicit `--set swarm.n` must agree with the file)."""
    from agent.config import load_scenario, with_overrides
    from simulator.sweep_report import parse_overrides

    overrides = parse_overrides(getattr(args, "set", None) or [])
    if args.seed is not None:
        overrides["seed"] = args.seed
    name = args.scenario or vcfg.scenario or "testbed"
    scenario = load_scenario(name, overrides)
    n = len(vcfg.vehicles)
    if scenario.swarm.n != n:
        if "swarm.n" in overrides:
            raise ConfigError(
                f"--set swarm.n={scenario.swarm.n} but the vehicles file {args.vehicles} lists "
                f"{n} vehicle(s): list one [[vehicle]] per guardian to fly (ids 0..N-1)")
        print(f"ground-station: scenario {scenario.name!r} has swarm.n = {scenario.swarm.n}; "
              f"flying the vehicles file's {n} guardian(s) (swarm.n = {n})", file=sys.stderr,
              flush=True)
        scenario = with_overrides(scenario, {"swarm.n": n})
    if args.duration is not None and args.duration <= 0:
        raise ConfigError(f"--duration {args.duration} must be > 0")
    return scenario


def drill_faults(args, scenario):
    """The `--faults` file for this flight, checked before anything starts against the flight's
    guardians and mission length (None without one): context "ground-station" (the station
    injects), "hil" with `--faults-at-source` (the fakes do: the station only announces)."""
    from agent.config import with_overrides
    from agent.faults import GROUND_STATION, HIL, load_faults

    at_source = getattr(args, "faults_at_source", False)
    if getattr(args, "faults", None) is None:
        if at_source:
            raise ConfigError("--faults-at-source needs --faults FILE (the schedule to announce)")
        return None
    if args.duration is not None:
        scenario = with_overrides(scenario, {"timing.duration_s": args.duration})
    return load_faults(args.faults, scenario, HIL if at_source else GROUND_STATION)


def install_signals(station) -> dict:
    """SIGINT and SIGTERM -> `station.interrupt`, which only counts (the main loop acts on it);
    returns the previous handlers."""
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, station.interrupt)
    return old


def format_summary(s: dict) -> str:
    lat = s["latency"]
    lines = [f"ground-station: {s['reason']} (phase {s['phase']})"]
    if s.get("mission_started"):
        if "captured" in s:
            lines.append(f"  captured: {s.get('captured')} by {s.get('capturer')} at "
                         f"{s.get('t_capture_s')} s; closest approach "
                         f"{s.get('closest_approach_m')} m")
        else:
            lines.append("  no intruder")
        lines.append(f"  swarm: mean speed {s.get('mean_speed_mps', 0):.2f} m/s, max radius "
                     f"{s.get('max_radius_m', 0):.2f} m")
    if lat["n"]:
        lines.append(f"  latency NatNet -> serial: p50 {lat['p50_ms']:.3f} ms, p99 "
                     f"{lat['p99_ms']:.3f} ms over {lat['n']} commands")
    lines.append(f"  natnet: {s['natnet']}")
    lines.append(f"  failsafe events: {s['station'].get('failsafe_events', 0)}")
    return "\n".join(lines)


def check_links(vcfg) -> int:
    """The bench check before any flight (props off): READY, arm, sticks acknowledged, then the
    Arduino's own failsafe once the host falls silent. One JSON line per vehicle."""
    import time

    from agent.errors import HardwareError
    from ground_station import sticks
    from ground_station.framing import StatusFlag
    from ground_station.serial_link import SerialLink

    ok_all = True
    for spec in vcfg.vehicles:
        res = {"vid": spec.id, "serial": spec.serial}
        link = SerialLink(spec.serial, vcfg.serial.baud, spec.id)
        try:
            ready = link.open(vcfg.serial.ready_timeout_s)
            res["ready_flags"] = str(ready.flags)
            fs = sticks.failsafe_channels(spec.sticks)
            link.config(fs)
            link.arm(True)
            idle = sticks.hold_channels(spec.sticks, spec.sticks.thro.min_us)
            following = False
            deadline = time.monotonic() + 2.0
            for k in range(1000):  # throttle-low, centred sticks until followed, then 0.2 s more
                _, _, t_last = link.channels(idle)
                time.sleep(0.02)
                flags = link.flags
                if not following and StatusFlag.ARMED in flags and \
                        StatusFlag.FAILSAFE not in flags:
                    following, k_follow = True, k
                if (following and k - k_follow >= 10) or time.monotonic() > deadline:
                    break
            res["armed"] = StatusFlag.ARMED in link.flags
            res["following"] = following
            # silence since the last frame: the Arduino's failsafe after 100 ms (+ one frame)
            while StatusFlag.FAILSAFE not in link.flags and \
                    time.perf_counter_ns() - t_last < 1e9:
                time.sleep(0.002)
            res["failsafe_after_ms"] = round((time.perf_counter_ns() - t_last) / 1e6, 1)
            res["failsafe"] = StatusFlag.FAILSAFE in link.flags
            link.arm(False)
            res["rtt_ms_max"] = round(link.counts.rtt_ms_max, 2)
            res["ok"] = (res["armed"] and res["following"] and res["failsafe"]
                         and res["failsafe_after_ms"] < 300)
        except HardwareError as exc:
            res.update(ok=False, error=str(exc))
        finally:
            link.close()
        ok_all &= bool(res["ok"])
        print(json.dumps(res), flush=True)
    return 0 if ok_all else 1


def main(args) -> int:
    from agent.keys import Keys
    from agent.transport import make_config, open_session
    from ground_station.station import Station, StationOptions

    sys.setswitchinterval(0.0005)  # the command path must not wait 5 ms for the GIL
    vcfg = _vehicles(args)
    if args.check_links:
        return check_links(vcfg)
    scenario = flight_scenario(args, vcfg)
    faults = drill_faults(args, scenario)
    keys = Keys(args.swarm)
    if args.connect:
        conf = make_config("client", args.connect, [], args.zenoh_config)
    elif args.listen:
        extra = None
        if getattr(args, "foxglove", None) is not None:  # a frozen viewer must not stall us
            from agent.transport import viewer_qos, viewer_zid

            extra = viewer_qos([viewer_zid(args.swarm, args.foxglove)])
        conf = make_config("router", [], args.listen, args.zenoh_config, extra)
    else:
        raise TransportError("give --connect tcp/HOST:PORT (a router) or --listen "
                             "tcp/IP:PORT (host the router here)")
    opts = StationOptions(seed=scenario.seed, intruder=not args.no_intruder,
                          duration_s=args.duration, takeoff=not args.no_takeoff,
                          takeoff_timeout_s=args.takeoff_timeout,
                          wait_agents=not args.no_wait_agents, bypass_agents=args.bypass_agents,
                          faults=faults, faults_at_source=getattr(args, "faults_at_source",
                                                                  False))
    session = open_session(conf)
    station = viewer = None
    try:
        if getattr(args, "foxglove", None) is not None:  # the live view of the flight
            from simulator.viewer import spawn_viewer, wait_viewer

            endpoint = args.connect or [_loopback(ep) for ep in args.listen]
            viewer = spawn_viewer(args.swarm, endpoint, args.foxglove, scenario=scenario)
            wait_viewer(session, args.swarm, proc=viewer)
            print(f"ground-station: Foxglove live view on ws://127.0.0.1:{args.foxglove}",
                  file=sys.stderr, flush=True)
        station = Station(session, keys, scenario, vcfg, opts)
        install_signals(station)
        station.open()
        drill = ""
        if faults:
            drill = (f"; drill of {len(faults.ground())} fault(s)"
                     f"{', injected at the source' if opts.faults_at_source else ''}")
        print(f"ground-station: swarm {args.swarm}, {len(vcfg.vehicles)} vehicles, NatNet "
              f"{vcfg.mocap.transport.value} from {vcfg.mocap.server}{drill}; waiting for "
              "tracking and agents", file=sys.stderr, flush=True)
        summary = station.run()
        print(json.dumps(summary) if args.json else format_summary(summary), flush=True)
    finally:
        if station is not None:
            station.close()
        if viewer is not None:
            from simulator.viewer import stop_viewer

            stop_viewer(viewer)
        session.close()
    return 0


def _loopback(endpoint: str) -> str:
    """Where a local process reaches a router listening on `endpoint` (0.0.0.0 -> 127.0.0.1)."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"

"""`mosquito ground-station`, `fake-motive`, `fake-arduino` and `hil`: registration only.

The handlers are `launch.main`, `hil.fake_motive.main`, `hil.fake_arduino.main` and
`hil.runner.main`, each imported when its command runs.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from agent.transport import add_transport_args

    p = sub.add_parser(
        "ground-station", help="fly real vehicles: OptiTrack NatNet in, PPM through Arduinos out",
        description="Bridge Motive's NatNet stream and the guardians' commands: poses per cell "
        "on Zenoh (as the simulator publishes them), commands -> sticks -> serial frames to one "
        "Arduino Nano per vehicle, host failsafe, a virtual intruder (docs/hardware.md).")
    p.add_argument("--vehicles", required=True, metavar="FILE",
                   help="vehicles TOML file (or a preset name, e.g. testbed)")
    p.add_argument("--swarm", required=True, help="swarm name the agents use")
    p.add_argument("--scenario", default=None, metavar="NAME_OR_FILE",
                   help="scenario (cell size, intruder, capture rule); default: the vehicles "
                   "file's, else testbed")
    p.add_argument("--seed", type=int, default=None, help="seed of the virtual intruder")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. swarm.n=1 (repeatable; swarm.n must "
                   "match the vehicles file, which sets it by default)")
    p.add_argument("--natnet-server", default=None, metavar="IP",
                   help="Motive's address (default: the vehicles file's mocap.server)")
    p.add_argument("--local", default=None, metavar="IP", help="local interface for NatNet")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--multicast", action="store_true", help="receive Motive's multicast")
    mode.add_argument("--unicast", action="store_true", help="connect to Motive by unicast")
    p.add_argument("--command-port", type=int, default=None, help="Motive's command port")
    p.add_argument("--data-port", type=int, default=None, help="Motive's multicast data port")
    p.add_argument("--serial", action="append", default=[], metavar="URL",
                   help="serial URL per vehicle, in file order (repeatable; overrides the file)")
    p.add_argument("--duration", type=float, default=None, metavar="T",
                   help="mission length [s] (default: the scenario's timing.duration_s)")
    p.add_argument("--no-intruder", action="store_true", help="fly without the virtual intruder")
    p.add_argument("--no-takeoff", action="store_true",
                   help="start the mission at once (vehicles already hovering)")
    p.add_argument("--takeoff-timeout", type=float, default=30.0, metavar="S")
    p.add_argument("--no-wait-agents", action="store_true",
                   help="arm without waiting for every agent's liveliness token")
    p.add_argument("--bypass-agents", action="store_true",
                   help="benchmark baseline: no agents, zero commands on every frame")
    p.add_argument("--check-links", action="store_true",
                   help="bench check, props off: READY, arm, sticks acknowledged, then the "
                   "Arduino's failsafe after the host falls silent; no Zenoh, no flight")
    p.add_argument("--faults", default=None, metavar="FILE",
                   help="a drill: the faults TOML (agent.faults, as `mosquito run --faults`); "
                   "the station injects the mocap and serial faults and announces each as "
                   "event/fault")
    p.add_argument("--faults-at-source", action="store_true",
                   help="with --faults: announce the schedule only, the fakes inject it "
                   "(what `mosquito hil` passes)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    from simulator.viewer import add_foxglove_arg

    add_foxglove_arg(p)
    add_transport_args(p)
    p.set_defaults(handler=_launch)

    p = sub.add_parser(
        "fake-motive", help="stream NatNet frames from a simulated plant (no OptiTrack needed)",
        description="A NatNet 3.x/4.x server on UDP: answers the unicast connect handshake and "
        "streams the vehicles of a vehicles file, flown by fake Arduinos' PPM (--ppm-port) or by "
        "an in-process simulator run.")
    from ground_station.hil.fake_motive import add_args as motive_args

    motive_args(p)
    p.set_defaults(handler=_fake_motive)

    p = sub.add_parser(
        "fake-arduino", help="emulate the Arduino firmware behind a serial port or a new pty",
        description="Decode frames, check CRCs, answer status frames, emit 22.5 ms PPM frames "
        "and apply the 100 ms failsafe, in Python.")
    from ground_station.hil.fake_arduino import add_args as arduino_args

    arduino_args(p)
    p.set_defaults(handler=_fake_arduino)

    p = sub.add_parser(
        "hil", help="fly the whole chain without hardware (hardware-in-the-loop)",
        description="Start a plant with a fake Motive, one fake Arduino per vehicle on a pty, "
        "the ground station and the guardians; fly the scenario; print a summary.")
    p.add_argument("--scenario", required=True, metavar="NAME_OR_FILE")
    p.add_argument("--seed", type=int, default=None, metavar="K")
    p.add_argument("--duration", type=float, default=None, metavar="T",
                   help="mission length [s] (sets timing.duration_s)")
    p.add_argument("--vehicles", default="testbed", metavar="FILE",
                   help="template vehicles file (sticks, axis); one vehicle per guardian is "
                   "generated from its first [[vehicle]]")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="mocap rate (default 1 / timing.dt)")
    p.add_argument("--multicast", action="store_true",
                   help="stream NatNet by multicast on loopback (default: unicast)")
    p.add_argument("--no-intruder", action="store_true")
    from agent.intruders import add_intruder_args

    add_intruder_args(p)
    p.add_argument("--bypass-agents", action="store_true",
                   help="benchmark baseline: no agent processes, zero commands on every frame")
    p.add_argument("--faults", default=None, metavar="FILE",
                   help="faults TOML (agent.faults): the fake Motive and fake Arduinos inject "
                   "them, the ground station announces them")
    p.add_argument("--logs", default=None, metavar="DIR",
                   help="keep every process's stdout/stderr in DIR")
    p.add_argument("--record", default=None, metavar="PATH",
                   help="record every sample (poses, commands, ground-station telemetry, "
                   "events) to this MCAP file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    from agent.progress import add_progress_args

    add_progress_args(p)
    p.set_defaults(handler=_hil)


def _launch(args) -> int:
    from ground_station.launch import main

    return main(args)


def _fake_motive(args) -> int:
    from ground_station.hil.fake_motive import main

    return main(args)


def _fake_arduino(args) -> int:
    from ground_station.hil.fake_arduino import main

    return main(args)


def _hil(args) -> int:
    from ground_station.hil.runner import main

    return main(args)

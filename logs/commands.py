"""The log subcommands: `mosquito record | replay | verify | analyze | plot | info | export |
animate | view`.

Registration only: each handler lives in the module of the work it drives (`logs.recorder`,
`logs.replay`, `logs.verify`, `logs.analyze`, `logs.plot`, `logs.info`, `logs.foxglove_export`,
`logs.ros2_export`, `logs.animate`, `logs.foxglove_live`) and is imported only when its command
runs: registering needs no optional extra.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from pathlib import Path

from agent.transport import add_transport_args


def _handler(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    """`module.name(args)`, with `module` imported when the command runs."""
    def run(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(module), name)(args)
    return run


def _export_handler(args: argparse.Namespace) -> int:
    """`mosquito export`: the ROS 2 bag (`logs.ros2_export`) or the Foxglove MCAP."""
    if args.ros_distro is not None and not args.ros2:
        from agent.errors import ConfigError

        raise ConfigError("--ros-distro applies to --ros2 only: add --ros2")
    module = "logs.ros2_export" if args.ros2 else "logs.foxglove_export"
    return _handler(module, "export_command")(args)


def register(sub: argparse._SubParsersAction) -> None:
    from agent.progress import add_progress_args
    from logs.foxglove_live import add_view_args
    from logs.recorder import add_record_args
    from simulator.viewer import add_foxglove_arg

    p = sub.add_parser("record", help="record every sample of a swarm to an MCAP file",
                       description="Record mosquito/NAME/** to one MCAP file (with "
                                   "--split-minutes, a series of finished parts) until SIGINT "
                                   "or SIGTERM; prints {received, written, ...} as one JSON "
                                   "line.")
    add_record_args(p)
    p.set_defaults(handler=_handler("logs.recorder", "record"))

    p = sub.add_parser("replay", help="republish a recorded run over Zenoh",
                       description="Republish the recorded samples (payload bytes unchanged), "
                                   "keeping per-key order and relative timing at --rate.")
    p.add_argument("path", type=Path)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--rate", type=float, default=1.0, help="time scale (default 1.0)")
    g.add_argument("--fast", action="store_true", help="as fast as possible")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="window start [s after the first message]")
    p.add_argument("--end", type=float, default=None, metavar="E",
                   help="window end [s after the first message]")
    p.add_argument("--loop", action="store_true", help="start over at the end, until SIGINT")
    p.add_argument("--swarm", default=None, metavar="NEW",
                   help="republish under another swarm name")
    p.add_argument("--wait", type=float, default=5.0, metavar="S",
                   help="wait up to S s for a subscriber before the first message (default 5)")
    p.add_argument("--linger", type=float, default=1.0, metavar="S",
                   help="keep the session open S s after the last message (default 1): closing "
                        "a Zenoh session drops what is still queued")
    add_foxglove_arg(p)
    add_transport_args(p)
    p.set_defaults(handler=_handler("logs.replay", "replay_command"))

    p = sub.add_parser("verify", help="re-execute the agents (and world) bit for bit",
                       description="Re-execute every recorded command with agent.controller."
                                   "decide from its provenance and, in lockstep runs, the world's "
                                   "integration; compare bit for bit. Exit 1 on any mismatch "
                                   "or if nothing could be checked.")
    p.add_argument("path", type=Path)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--jobs", type=int, default=0,
                   help="worker processes for the agents (default: one per core, up to 4, for "
                        "logs of more than 5,000 commands)")
    add_progress_args(p)
    p.set_defaults(handler=_handler("logs.verify", "verify_command"))

    p = sub.add_parser("analyze", help="capture, distances, speeds, rates, latency, drops")
    p.add_argument("path", type=Path)
    p.add_argument("--json", action="store_true", help="print everything, series included")
    p.set_defaults(handler=_handler("logs.analyze", "analyze_command"))

    p = sub.add_parser("plot", help="Fig. 8a/8b/9-style plots of a recorded run")
    p.add_argument("path", type=Path)
    p.add_argument("-o", "--out", type=Path, default=Path("run.png"), help="PNG to write")
    p.add_argument("--tail", type=float, default=5.0, metavar="S",
                   help="trajectory tails of the last S seconds (Fig. 8a: 5)")
    p.add_argument("--at", type=float, default=None, metavar="T",
                   help="panel (a) at simulation time T [s] (default: the end of the run)")
    p.set_defaults(handler=_handler("logs.plot", "plot_command"))

    p = sub.add_parser("info", help="channels, counts, duration, metadata of a log")
    p.add_argument("path", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=_handler("logs.info", "info_command"))

    p = sub.add_parser("export", help="convert a recorded run for Foxglove or ROS 2",
                       description="Write a recorded run as an MCAP file Foxglove opens: "
                                   "/scene, /tf, /events and per-guardian series (see "
                                   "docs/foxglove.md; layout: docs/foxglove-layout.json); "
                                   "with --ros2, as a rosbag2 directory for ros2 bag play "
                                   "and rviz2 (docs/logs.md, \"ROS 2\").")
    p.add_argument("input", type=Path, metavar="IN.mcap", help="a `mosquito record` file")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--foxglove", action="store_true",
                     help="Foxglove's well-known schemas (the default)")
    fmt.add_argument("--ros2", action="store_true",
                     help="a rosbag2 directory (MCAP storage, CDR; needs the [ros2] and "
                          "[foxglove] extras)")
    p.add_argument("--ros-distro", default=None, metavar="NAME",
                   help="with --ros2: the ROS 2 distribution whose message definitions the bag "
                        "uses (default: the newest LTS rosbags knows; lyrical in rosbags 0.11.9)")
    p.add_argument("-o", "--out", type=Path, default=None, metavar="OUT",
                   help="output file (default: IN.foxglove.mcap), with --ros2 a directory "
                        "(default: IN_ros2/)")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--trail", type=float, default=5.0, metavar="S",
                   help="trail length [s of simulated time] (Fig. 8a: 5)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_progress_args(p)
    p.set_defaults(handler=_export_handler)

    p = sub.add_parser("animate", help="a GIF or MP4 of a recorded run (Fig. 8a, moving)",
                       description="Render the Fig. 8a view of a recorded run over time: "
                                   "trails, the intruder, pursuers' rho_p/rho_a rings, captures.")
    p.add_argument("input", type=Path, metavar="IN.mcap")
    p.add_argument("-o", "--out", type=Path, required=True, metavar="run.gif|run.mp4")
    p.add_argument("--fps", type=float, default=10.0, help="video frames per second (10)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per video second (1.0)")
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="first simulated time shown [s]")
    p.add_argument("--end", type=float, default=None, metavar="S",
                   help="last simulated time shown [s]")
    p.add_argument("--size", type=int, default=480, metavar="PX", help="width = height (480)")
    p.add_argument("--trail", type=float, default=5.0, metavar="S",
                   help="trail length [s] (Fig. 8a: 5)")
    add_progress_args(p)
    p.set_defaults(handler=_handler("logs.animate", "animate_command"))

    p = sub.add_parser("view", help="serve a live swarm to Foxglove (WebSocket)",
                       description="Subscribe to a running swarm and serve it to Foxglove over "
                                   "its WebSocket protocol: open ws://HOST:PORT in Foxglove.")
    add_view_args(p)
    add_transport_args(p)
    p.set_defaults(handler=_handler("logs.foxglove_live", "serve"))

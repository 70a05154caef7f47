"""`mosquito record | replay | verify | analyze | plot | info`: the log subcommands.

Imports stay light here (argparse only); each handler imports what it needs, so `mosquito --help`
stays fast. Handlers return an exit code; errors are `MosquitoError`s (one line, exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agent.transport import add_transport_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record every sample of a swarm to an MCAP file",
                       description="Record mosquito/NAME/** to one MCAP file until SIGINT or "
                                   "SIGTERM; prints {received, written} as one JSON line.")
    add_record_args(p)
    p.set_defaults(handler=_record)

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
    from logs.foxglove_live import add_foxglove_arg

    add_foxglove_arg(p)
    add_transport_args(p)
    p.set_defaults(handler=_replay)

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
    p.set_defaults(handler=_verify)

    p = sub.add_parser("analyze", help="capture, distances, speeds, rates, latency, drops")
    p.add_argument("path", type=Path)
    p.add_argument("--json", action="store_true", help="print everything, series included")
    p.set_defaults(handler=_analyze)

    p = sub.add_parser("plot", help="Fig. 8a/8b/9-style plots of a recorded run")
    p.add_argument("path", type=Path)
    p.add_argument("-o", "--out", type=Path, default=Path("run.png"), help="PNG to write")
    p.add_argument("--tail", type=float, default=5.0, metavar="S",
                   help="trajectory tails of the last S seconds (Fig. 8a: 5)")
    p.add_argument("--at", type=float, default=None, metavar="T",
                   help="panel (a) at simulation time T [s] (default: the end of the run)")
    p.set_defaults(handler=_plot)

    p = sub.add_parser("info", help="channels, counts, duration, metadata of a log")
    p.add_argument("path", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=_info)


def add_record_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True, help="swarm name: records mosquito/NAME/**")
    parser.add_argument("--out", required=True, type=Path, help="the MCAP file to write")
    parser.add_argument("--metadata-json", type=Path, default=None, metavar="FILE",
                        help="JSON object (scenario, seed, mode, ...) for the mosquito.run "
                             "metadata record")
    parser.add_argument("--flush", type=float, default=0.5, metavar="S",
                        help="finish a chunk at least every S seconds (default 0.5)")
    parser.add_argument("--linger", type=float, default=0.3, metavar="S",
                        help="after SIGINT/SIGTERM, keep recording until no sample arrived for "
                             "S seconds (default 0.3): what is in flight gets in")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    add_transport_args(parser)


def _emit(text: str) -> None:
    """Print to stdout; a closed pipe (`mosquito info x | head`) ends quietly."""
    import os

    try:
        print(text, flush=True)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _warn(lines) -> None:
    for line in lines:
        print(line, file=sys.stderr)


def _record(args: argparse.Namespace) -> int:
    from logs.recorder import record

    return record(args)


def _info(args: argparse.Namespace) -> int:
    from logs.info import describe, format_info
    from logs.reader import open_log

    d = describe(open_log(args.path))
    if args.json:
        _emit(json.dumps(d, indent=1))
    else:
        _warn(d["warnings"])
        _emit(format_info(d))
    return 0


def _replay(args: argparse.Namespace) -> int:
    import signal
    import threading

    from agent.transport import session_from_args
    from logs.reader import open_log
    from logs.replay import ReplayOptions, replay

    opts = ReplayOptions(rate=None if args.fast else args.rate, start_s=args.start,
                         end_s=args.end, loop=args.loop, swarm=args.swarm, wait_s=args.wait,
                         linger_s=args.linger)
    log = open_log(args.path)
    _warn(log.warnings)
    log.require_run()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = session_from_args(args)
    viewer = None
    try:
        if args.foxglove is not None:  # the live view of the replayed run
            from agent.config import scenario_from_dict
            from logs.foxglove_live import spawn_viewer, wait_viewer

            run = log.run
            scenario = scenario_from_dict(run.scenario) if run.scenario else None
            viewer = spawn_viewer(args.swarm or run.swarm, args.connect, args.foxglove,
                                  scenario=scenario)
            wait_viewer(session, args.swarm or run.swarm, proc=viewer)
            print(f"mosquito replay: Foxglove live view on ws://127.0.0.1:{args.foxglove}",
                  file=sys.stderr, flush=True)
        stats = replay(log, session, opts, stop)
    finally:
        if viewer is not None:
            from logs.foxglove_live import stop_viewer

            stop_viewer(viewer)
        session.close()
    if not stats["matched"]:
        print(f"mosquito replay: warning: no subscriber matched within {args.wait} s",
              file=sys.stderr)
    print(json.dumps(stats), flush=True)
    return 0


def _verify(args: argparse.Namespace) -> int:
    from logs.reader import open_log
    from logs.verify import format_report, verify

    log = open_log(args.path)
    _warn(log.warnings)
    report = verify(log, jobs=args.jobs)
    _warn(report["warnings"])
    _emit(json.dumps(report, indent=1) if args.json else format_report(report))
    return 0 if report["ok"] else 1


def _analyze(args: argparse.Namespace) -> int:
    from logs.analyze import analyze, format_analysis
    from logs.reader import open_log

    log = open_log(args.path)
    _warn(log.warnings)
    result = analyze(log, series=args.json)
    _emit(json.dumps(result, indent=1) if args.json else format_analysis(result))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from logs.plot import plot_run
    from logs.reader import open_log

    log = open_log(args.path)
    _warn(log.warnings)
    plot_run(log, args.out, tail_s=args.tail, at_s=args.at)
    print(f"wrote {args.out}")
    return 0

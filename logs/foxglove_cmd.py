"""`mosquito export | animate | view`: seeing a swarm in Foxglove, or as a moving picture.

    mosquito export --foxglove IN.mcap -o OUT.mcap    a recorded run, for Foxglove
    mosquito animate IN.mcap -o run.gif|run.mp4       the Fig. 8a view, moving
    mosquito view --swarm NAME --connect EP [--port 8765]   a live swarm, for Foxglove

Imports stay light (argparse only); handlers import what they need. See docs/foxglove.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="convert a recorded run for Foxglove",
                       description="Write a recorded run as an MCAP file Foxglove opens: "
                                   "/scene, /tf, /events and per-guardian series (see "
                                   "docs/foxglove.md; layout: docs/foxglove-layout.json).")
    p.add_argument("input", type=Path, metavar="IN.mcap", help="a `mosquito record` file")
    p.add_argument("--foxglove", action="store_true",
                   help="Foxglove's well-known schemas (the default and only format)")
    p.add_argument("-o", "--out", type=Path, default=None, metavar="OUT.mcap",
                   help="output file (default: IN.foxglove.mcap)")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--trail", type=float, default=5.0, metavar="S",
                   help="trail length [s of simulated time] (Fig. 8a: 5)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_export)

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
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_animate)

    from agent.transport import add_transport_args

    p = sub.add_parser("view", help="serve a live swarm to Foxglove (WebSocket)",
                       description="Subscribe to a running swarm and serve it to Foxglove over "
                                   "its WebSocket protocol: open ws://HOST:PORT in Foxglove.")
    from logs.foxglove_live import add_view_args

    add_view_args(p)
    add_transport_args(p)
    p.set_defaults(handler=_view)


def _export(args: argparse.Namespace) -> int:
    from logs.foxglove_export import export

    out = args.out or args.input.with_name(args.input.stem + ".foxglove.mcap")
    s = export(args.input, out, overwrite=args.force, progress=not args.no_progress,
               trail_s=args.trail)
    for line in s.warnings:
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps({"input": s.input, "output": s.output, "frames": s.frames,
                          "frames_incomplete": s.frames_incomplete, "events": s.events,
                          "series": s.series, "messages_in": s.messages_in,
                          "dropped": s.dropped, "sim_time_s": round(s.sim_time_s, 6),
                          "wall_s": round(s.wall_s, 4), "speedup": round(s.speedup, 2),
                          "recovered": s.recovered}))
    else:
        print(f"{s.output}: {s.frames} frames, {s.events} events, {s.sim_time_s:.1f} s of run "
              f"exported in {s.wall_s:.2f} s ({s.speedup:.0f}x); open it in Foxglove with "
              "docs/foxglove-layout.json")
    return 0


def _animate(args: argparse.Namespace) -> int:
    from logs.animate import animate

    s = animate(args.input, args.out, fps=args.fps, speed=args.speed, start=args.start,
                end=args.end, size_px=args.size, trail_s=args.trail,
                progress=not args.no_progress)
    print(f"{s.output}: {s.frames} frames, t = {s.sim_start_s:.2f} .. {s.sim_end_s:.2f} s, "
          f"{s.bytes / 1e6:.2f} MB")
    return 0


def _view(args: argparse.Namespace) -> int:
    from logs.foxglove_live import serve

    return serve(args)

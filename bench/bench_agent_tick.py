"""The agent's per-tick work without the network: CPU per tick of `agent.node.AgentNode`.

Replays a recorded lockstep run into real `AgentNode`s, one guardian at a time, on an isolated
Zenoh session (peer mode, no endpoints, no scouting: its publishers reach nobody): every pose
cell of the guardian's subscribed block and every clock, as payload bytes, through the same
entry points the Zenoh callbacks call (`pose_in`, `clock_in`), the processing thread's queue
drained after each tick. This is everything an agent process does per tick except Zenoh's own
work (sockets, its threads, the GIL hand-over of each sample), measured as process CPU time, so
it is much less sensitive to other load than the end-to-end benchmarks. A second pass checks
that the commands the nodes publish are the recorded ones, bit for bit (stamps aside).

Figures: CPU microseconds per tick per guardian, and with --profile the cProfile of that loop
(the profile in docs/runtime.md comes from here).

    .venv/bin/python bench/bench_agent_tick.py [--log RUN.mcap] [--guardians 0 3 7] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import msgpack
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agent.keys import Keys  # noqa: E402
from agent.messages import decode  # noqa: E402
from agent.node import AgentNode  # noqa: E402
from agent.transport import make_config, open_session  # noqa: E402
from bench.report import Row, report  # noqa: E402
from logs.run import Run  # noqa: E402


def record(path: Path, agents: int, duration: float) -> None:
    subprocess.run([sys.executable, "-m", "agent.cli", "run", "--scenario", "fig5", "--agents",
                    str(agents), "--seed", "1", "--duration", str(duration), "--record",
                    str(path)], check=True, capture_output=True, cwd=ROOT)


class Recording:
    """The payloads of a lockstep recording, by tick."""

    def __init__(self, path: Path):
        self.cells: dict[int, dict[tuple[int, int], bytes]] = defaultdict(dict)
        self.clocks: dict[int, bytes] = {}
        self.cmds: dict[tuple[int, int], dict] = {}
        self.swarm = None
        with open(path, "rb") as f:
            for _s, channel, message in make_reader(f).iter_messages():
                parts = channel.topic.split("/")
                self.swarm = parts[1]
                if parts[2] == "pose":
                    m = decode("pose", message.data)
                    self.cells[m.tick][m.cell] = message.data
                elif parts[2] == "clock":
                    self.clocks[decode("clock", message.data).tick] = message.data
                elif parts[2] == "cmd":
                    d = msgpack.unpackb(message.data, raw=False, strict_map_key=False)
                    d.pop("stamp")
                    self.cmds[(d["id"], d["tick"])] = d


def replay(rec: Recording, scenario, gid: int, session, check: list | None = None) -> int:
    """Feed guardian `gid`'s node every tick; return the ticks acted on."""
    keys = Keys(rec.swarm)
    node = AgentNode(session, keys, gid, scenario, log=io.StringIO())
    node.fresh_ns = 1 << 62  # the recorded clocks are old: act on them as on fresh ones
    node._declare_fixed()
    first = min(rec.clocks)
    own = next(c for c, p in rec.cells[first].items() if gid in decode("pose", p).ids)
    node.resubscribe(own)
    arrived = threading.Condition()

    def on_cmd(sample) -> None:
        with arrived:
            check.append(sample.payload.to_bytes())
            arrived.notify()
    if check is not None:
        sub = session.declare_subscriber(keys.cmd(gid), on_cmd)
    for tick in sorted(rec.clocks):
        for cell, payload in rec.cells[tick].items():
            if cell in node.subscribed:
                node.pose_in(cell, payload)
        node.clock_in(rec.clocks[tick])
        while not node.q.empty():  # what the processing thread would do next
            node._handle(node.q.get())
    if check is not None:  # the session delivers on its own threads: wait for every command
        with arrived:
            arrived.wait_for(lambda: len(check) >= node.c["published"], timeout=30)
        sub.undeclare()
    return node.c["ticks"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", type=Path, help="a lockstep recording (default: record one)")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--guardians", type=int, nargs="+", default=[0, 3, 7])
    ap.add_argument("--repeat", type=int, default=3, help="passes per guardian (best kept)")
    ap.add_argument("--profile", action="store_true", help="print the cProfile of one pass")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = a.log or Path(tmp) / "run.mcap"
        if a.log is None:
            record(log, a.agents, a.duration)
        rec = Recording(log)
        scenario = Run.open(log).scenario
    session = open_session(make_config("peer"))
    try:
        per_tick = []
        for gid in a.guardians:
            best = float("inf")
            for _ in range(a.repeat):
                t0 = time.process_time()
                ticks = replay(rec, scenario, gid, session)
                best = min(best, (time.process_time() - t0) / ticks)
            per_tick.append(best)
            got: list[bytes] = []
            replay(rec, scenario, gid, session, check=got)
            same = 0
            for payload in got:
                d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
                d.pop("stamp")
                same += rec.cmds.get((gid, d["tick"])) == d
            print(f"guardian {gid}: {1e6 * best:.0f} us CPU per tick over {ticks} ticks; "
                  f"{same}/{len(got)} commands as recorded", flush=True)
            if same != len(got) or not got:
                raise SystemExit("the replayed commands differ from the recording")
        if a.profile:
            prof = cProfile.Profile(time.process_time)
            prof.enable()
            replay(rec, scenario, a.guardians[0], session)
            prof.disable()
            out = io.StringIO()
            pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(25)
            print(out.getvalue())
    finally:
        session.close()
    mean = sum(per_tick) / len(per_tick)
    report("agent tick", [Row("agent Python work per tick (no network)", 1e6 * mean,
                              "us CPU", None, goal="<= 300 us with Zenoh's share",
                              met=None)])
    return 0


if __name__ == "__main__":
    sys.exit(main())

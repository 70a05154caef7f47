"""Foxglove: does a live viewer slow the lockstep, how fast is the export? Same machine, same run.

Lockstep: the 12-agent fig5 run (`simulator.launcher.run`, joined to a router this script
hosts), in interleaved repeats of:

- baseline: no viewer;
- viewer + client: the live viewer (`python -m logs.foxglove_live`) with a Foxglove WebSocket
  client subscribed to every channel and reading;
- viewer + stuck client: the viewer with a client that subscribes to every channel and never
  reads (its socket fills; the SDK drops for it);
- viewer stopped (with --sigstop): the viewer process SIGSTOPped 4 s in (a frozen process, not
  just a stuck client), with and without the router's `viewer_qos` rule (samples to the viewer
  with congestion control DROP; every other kind has it too, as the launcher would).

Goal: ticks/s with a connected viewer within 5 % of the baseline. Export: a recorded
12-agent run of 20 s simulated (`--export-duration`), `logs.foxglove_export.export`; goal >= 20x
simulated time.

    .venv/bin/python bench/bench_foxglove.py [--agents 12] [--duration 10] [--repeat 3] [--sigstop]
                                             [--export-duration 20]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agent.transport import free_tcp_port, make_config, open_session, viewer_qos, viewer_zid  # noqa: E402  # noqa: E402
from bench.report import Row, report  # noqa: E402
from simulator.launcher import RunOptions, run  # noqa: E402
from simulator.viewer import viewer_command, wait_viewer  # noqa: E402


class Client(threading.Thread):
    """Subscribes to every advertised channel; reads (counting bytes) or never reads."""

    def __init__(self, port: int, read: bool) -> None:
        super().__init__(daemon=True)
        self.port, self.read, self.bytes, self.messages = port, read, 0, 0
        self.stop = threading.Event()
        self.ready = threading.Event()

    def run(self) -> None:
        import socket

        from websockets.sync.client import connect

        sock = socket.create_connection(("127.0.0.1", self.port))
        if not self.read:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            with connect(f"ws://127.0.0.1:{self.port}", sock=sock, max_queue=2,
                         subprotocols=["foxglove.sdk.v1"]) as ws:
                subscribed: set[int] = set()
                t_end = time.monotonic() + 1.0
                while time.monotonic() < t_end or not subscribed:
                    try:
                        msg = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(msg, str) and '"advertise"' in msg:
                        new = [c["id"] for c in json.loads(msg)["channels"]
                               if c["id"] not in subscribed]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": cid, "channelId": cid} for cid in new]}))
                        subscribed.update(new)
                self.ready.set()
                while not self.stop.is_set():
                    if not self.read:
                        self.stop.wait(0.5)
                        continue
                    try:
                        msg = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    self.messages += 1
                    self.bytes += len(msg)
        except Exception:  # the viewer stopped
            self.ready.set()


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far [s] (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_run(kind: str, n: int, duration: float) -> dict:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    swarm = f"bfx-{os.getpid()}-{time.monotonic_ns() % 10**9}"
    port = free_tcp_port()
    rule = viewer_qos([viewer_zid(swarm, port)]) if "no QoS rule" not in kind else None
    router = open_session(make_config("router", listen=[ep], extra=rule))
    viewer = client = None
    out: dict = {}
    try:
        if kind != "baseline":
            viewer = subprocess.Popen(viewer_command(swarm, [ep], port, scenario="fig5"),
                                      cwd=ROOT, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, start_new_session=True)
            wait_viewer(router, swarm, timeout=30, proc=viewer)
            if not kind.startswith("viewer stopped"):
                client = Client(port, read=(kind == "viewer + client"))
                client.start()
                client.ready.wait(20)
            else:
                threading.Timer(4.0, lambda: os.kill(viewer.pid, signal.SIGSTOP)).start()
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        c0 = cpu_s(viewer.pid) if viewer is not None else 0.0
        s = run(RunOptions(scenario="fig5", agents=n, seed=1, duration=duration, swarm=swarm,
                           connect=[ep]), log=io.StringIO())
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # world + agents (waited for)
        out.update(ticks_per_s=s["ticks_per_s"], ticks=s["ticks"], lost=s["agents_lost"])
        ticks = max(1, s["ticks"])
        out["run_cpu_ms_per_tick"] = round(
            1e3 * (r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime) / ticks, 3)
        if viewer is not None and viewer.poll() is None:
            out["viewer_cpu_ms_per_tick"] = round(1e3 * (cpu_s(viewer.pid) - c0) / ticks, 3)
        if client is not None:
            out["client_messages"] = client.messages
            out["client_mb"] = round(client.bytes / 1e6, 2)
    finally:
        if client is not None:
            client.stop.set()
        if viewer is not None:
            if viewer.poll() is None:
                os.killpg(viewer.pid, signal.SIGCONT)
            viewer.send_signal(signal.SIGINT)
            try:
                _, err = viewer.communicate(timeout=10)
                stats = [ln for ln in err.decode().splitlines() if ln.startswith("{")]
                if stats:
                    out["viewer"] = json.loads(stats[-1])
            except subprocess.TimeoutExpired:
                os.killpg(viewer.pid, signal.SIGKILL)
        router.close()
    return out


def export_speed(n: int, duration: float = 20.0) -> dict:
    from logs.foxglove_export import export

    with tempfile.TemporaryDirectory() as d:
        rec = Path(d) / "run.mcap"
        run(RunOptions(scenario="fig5", agents=n, seed=1, duration=duration, record=rec),
            log=io.StringIO())
        best = None
        for _ in range(3):
            s = export(rec, Path(d) / "out.mcap", overwrite=True)
            if best is None or s.wall_s < best.wall_s:
                best = s
        return {"sim_time_s": round(best.sim_time_s, 2), "wall_s": round(best.wall_s, 3),
                "speedup": round(best.speedup, 1), "frames": best.frames,
                "messages_in": best.messages_in,
                "out_mb": round((Path(d) / "out.mcap").stat().st_size / 1e6, 2),
                "in_mb": round(rec.stat().st_size / 1e6, 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sigstop", action="store_true", help="also a SIGSTOPped viewer")
    ap.add_argument("--export-duration", type=float, default=20.0,
                    help="simulated seconds of the exported run")
    args = ap.parse_args()
    kinds = ["baseline", "viewer + client", "viewer + stuck client"]
    if args.sigstop:
        kinds += ["viewer stopped", "viewer stopped, no QoS rule"]
    rates: dict[str, list[float]] = {k: [] for k in kinds}
    extra: dict[str, dict] = {}
    for r in range(args.repeat):
        for kind in kinds:
            res = one_run(kind, args.agents, args.duration)
            rates[kind].append(res["ticks_per_s"])
            extra[kind] = res
            print(f"repeat {r + 1}: {kind:22s} {res['ticks_per_s']:7.1f} ticks/s "
                  f"{json.dumps({k: v for k, v in res.items() if k != 'ticks_per_s'})}",
                  flush=True)
    print(f"\nlockstep, N = {args.agents}, {args.duration:g} s fig5, {args.repeat} interleaved "
          "repeats; ratio = median over repeats of (this run / that repeat's baseline):")
    print(f"{'':30s}{'ticks/s':>9s}{'ratio':>8s}  agents lost (last repeat)")
    figures = []
    for kind in kinds:
        m = statistics.median(rates[kind])
        ratio = statistics.median(a / b for a, b in zip(rates[kind], rates["baseline"],
                                                        strict=True))
        print(f"{kind:30s}{m:9.1f}{ratio:8.3f}  {len(extra[kind]['lost'])}")
        if kind == "baseline":
            figures.append(Row(f"lockstep, N = {args.agents}, no viewer", m, "ticks/s"))
            continue
        goal = "ratio >= 0.95" if kind == "viewer + client" else ""
        figures.append(Row(f"lockstep, {kind}, vs no viewer", m, "ticks/s",
                           statistics.median(rates["baseline"]), ratio,
                           goal, ratio >= 0.95 if goal else None))
    print("goal: viewer + client within 5 % of baseline (ratio >= 0.95)")
    for kind in kinds:
        e = extra.get(kind, {})
        if "viewer_cpu_ms_per_tick" in e or kind == "baseline":
            print(f"CPU per tick ({kind}, last repeat): world + agents "
                  f"{e.get('run_cpu_ms_per_tick')} ms, viewer {e.get('viewer_cpu_ms_per_tick')} ms")
    e = extra.get("viewer + client", {})
    if "viewer_cpu_ms_per_tick" in e:
        figures.append(Row("viewer CPU per tick vs world + agents", e["viewer_cpu_ms_per_tick"],
                           "ms", e["run_cpu_ms_per_tick"]))
    ex = export_speed(args.agents, args.export_duration)
    print(f"\nexport of a {ex['sim_time_s']} s, {args.agents}-agent run: {ex['wall_s']} s "
          f"({ex['speedup']}x simulated time; goal >= 20x), {ex['frames']} frames, "
          f"{ex['in_mb']} MB in, {ex['out_mb']} MB out")
    figures.append(Row(f"export of a {ex['sim_time_s']:g} s run", ex["speedup"],
                       "x simulated time", goal=">= 20x", met=ex["speedup"] >= 20))
    report("foxglove", figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The recorder: every Zenoh sample of one swarm into one MCAP file, nothing lost.

    python -m logs.recorder --swarm NAME --out PATH.mcap --connect EP [--metadata-json FILE]

One subscriber on ``mosquito/<swarm>/**`` (one subscriber, so per-key order holds). Its callback
only stamps the receive time and appends (time, key, payload) to an unbounded queue; a writer
thread does all file I/O, so a slow disk never blocks the Zenoh session. The writer finishes the
current chunk at least every `flush_s` seconds (0.5 s by default), so after a kill -9 the file
reads back (logs.reader recovers it) up to the last flushed chunk.

Readiness: the liveliness token ``mosquito/<swarm>/alive/recorder/0`` is declared once the
file holds its header and run metadata and the subscriber is declared. SIGINT or SIGTERM
finishes the file (summary, index, `mosquito.recorder` metadata) and prints one JSON line on
stdout: ``{"received": ..., "written": ..., ...}`` where received == written.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import msgpack
from mcap.writer import CompressionType, Writer

from agent.errors import LogError, WireError
from agent.keys import Keys, check_name
from logs import layout
from logs.metadata import load_metadata_file, run_metadata

_STAMP_TAIL = b"\xa5stamp\xcf"  # msgpack: fixstr "stamp", then uint64 (every stamp > 2^32 ns)


def stamp_of(payload: bytes) -> int | None:
    """The sender's `stamp` [ns] of a wire payload, cheaply; None if it has none.

    Most wire messages end with their stamp (the last dataclass field), so the fast path reads
    the last 15 bytes; anything else (a Command, whose `gains` come after it) is unpacked in
    full.
    """
    if len(payload) >= 15 and payload[-15:-8] == _STAMP_TAIL:
        return int.from_bytes(payload[-8:], "big")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # msgpack raises several unrelated types
        return None
    stamp = data.get("stamp") if isinstance(data, dict) else None
    if isinstance(stamp, int) and not isinstance(stamp, bool) and 0 < stamp < 2**64:
        return stamp
    return None


class Recorder:
    """Writes (receive time, key, payload) samples of one swarm to an MCAP file."""

    def __init__(self, out: Path, swarm: str, metadata: dict[str, Any] | None = None,
                 flush_s: float = 0.5, compression: str = "zstd",
                 chunk_size: int = 1 << 20) -> None:
        self.keys = Keys(swarm)
        self.out = Path(out)
        self.flush_s = flush_s
        self.received = 0
        self.written = 0
        self.no_stamp = 0
        self.foreign_keys = 0
        self.high_water = 0
        self.flushes = 0
        self._queue: deque[tuple[int, str, bytes]] = deque()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise LogError(f"compression {compression!r} must be zstd, lz4 or none")
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.out, "wb")  # closed in close()
        except OSError as exc:
            raise LogError(f"cannot write {self.out}: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile="", library=f"{layout.LIBRARY} mcap-python")
        self.run_meta = run_metadata(swarm, metadata)
        self._writer.add_metadata(layout.RUN_METADATA, self.run_meta)
        self._file.flush()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # ---- producer side (the Zenoh callback thread) -------------------------------------------
    def push(self, key: str, payload: bytes, t_ns: int | None = None) -> None:
        """Queue one sample received at `t_ns` (default: now); never blocks, never does I/O."""
        self.received += 1
        self._queue.append((time.time_ns() if t_ns is None else t_ns, key, payload))

    def on_sample(self, sample) -> None:
        """zenoh subscriber callback: `push` the sample, stamped with its receive time."""
        t = time.time_ns()
        self.push(str(sample.key_expr), sample.payload.to_bytes(), t)

    # ---- writer thread ---------------------------------------------------------------------------
    def _channel(self, key: str) -> int:
        try:
            topic, _ = self.keys.parse(key)
            name = layout.schema_name(topic)
        except WireError:
            topic, name = "", layout.UNKNOWN_SCHEMA
            self.foreign_keys += 1
        sid = self._schemas.get(name)
        if sid is None:
            data = layout.topic_schema(topic) if topic else b""
            sid = self._writer.register_schema(name, layout.SCHEMA_ENCODING if data else "",
                                               data)
            self._schemas[name] = sid
        cid = self._writer.register_channel(key, layout.MESSAGE_ENCODING, sid)
        self._channels[key] = cid
        self._seq[cid] = 0
        return cid

    def _write_pending(self) -> int:
        q, n = self._queue, 0
        depth = len(q)
        if depth > self.high_water:
            self.high_water = depth
        add, channels, seq = self._writer.add_message, self._channels, self._seq
        while q:
            t, key, payload = q.popleft()
            cid = channels.get(key)
            if cid is None:
                cid = self._channel(key)
            stamp = stamp_of(payload)
            if stamp is None:
                self.no_stamp += 1
                stamp = t
            seq[cid] += 1
            add(cid, t, payload, stamp, seq[cid] & 0xFFFFFFFF)
            n += 1
            self.written += 1
        return n

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        try:
            while True:
                stopping = self._stop.is_set()
                if not self._write_pending():
                    if stopping:
                        break
                    time.sleep(0.002)
                if time.monotonic() >= next_flush:
                    self._writer.flush()  # finish the chunk: readable after a kill -9
                    self.flushes += 1
                    next_flush = time.monotonic() + self.flush_s
        except BaseException as exc:  # surfaced by close(); the recorder must not die silently
            self._error = exc

    # ---- shutdown -----------------------------------------------------------------------------
    def close(self, reason: str = "stopped") -> dict[str, Any]:
        """Write what is queued, the summary metadata and the index; return the counts."""
        self._stop.set()
        self._thread.join()
        if self._error is not None:
            raise LogError(f"recorder writer failed: {self._error!r}; {self.out} is "
                           f"readable up to the last flushed chunk")
        summary = self.summary(reason)
        self._writer.add_metadata(layout.RECORDER_METADATA,
                                  {k: str(v) for k, v in summary.items()})
        self._writer.finish()
        self._file.close()
        return summary

    def summary(self, reason: str = "") -> dict[str, Any]:
        return {"received": self.received, "written": self.written, "no_stamp": self.no_stamp,
                "foreign_keys": self.foreign_keys, "channels": len(self._channels),
                "queue_high_water": self.high_water, "flushes": self.flushes,
                "stop_reason": reason, "stop_time_ns": time.time_ns(), "out": str(self.out)}


def add_record_args(parser: argparse.ArgumentParser) -> None:
    """The arguments of `mosquito record` and `python -m logs.recorder`."""
    from agent.transport import add_transport_args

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


def record(args: argparse.Namespace) -> int:
    """Run the recorder until SIGINT or SIGTERM (the handler of `mosquito record`)."""
    import zenoh

    from agent.transport import session_from_args

    check_name("swarm name", args.swarm)
    if not 0 < args.flush <= 1.0:
        raise LogError(f"--flush {args.flush} must be in (0, 1] s: the file must be readable "
                       "up to about a second before a crash")
    extra = load_metadata_file(args.metadata_json) if args.metadata_json else None
    stop = threading.Event()
    reason = {"why": "stopped"}

    def on_signal(signum, _frame):
        reason["why"] = signal.Signals(signum).name
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = session_from_args(args)  # first: a bad --connect leaves no file behind
    try:
        rec = Recorder(args.out, args.swarm, extra, flush_s=args.flush,
                       compression=args.compression)
    except BaseException:
        session.close()
        raise
    dropped = threading.Event()
    try:
        keys = Keys(args.swarm)
        sub = session.declare_subscriber(
            keys.all(), zenoh.handlers.Callback(rec.on_sample, dropped.set))
        token = session.liveliness().declare_token(keys.alive("recorder", 0))
        while not stop.wait(0.2):
            pass
        _linger(rec, args.linger)
        token.undeclare()
        sub.undeclare()
        dropped.wait(2.0)  # the callback has run for the last time
    finally:
        session.close()
    summary = rec.close(reason["why"])
    print(json.dumps({k: summary[k] for k in ("received", "written", "no_stamp",
                                               "queue_high_water", "channels", "out")}),
          flush=True)
    return 0 if summary["received"] == summary["written"] else 1


def _linger(rec: Recorder, quiet_s: float) -> None:
    """After the stop signal, keep recording until nothing arrived for `quiet_s` (at most 10
    quiet periods, so a launcher's grace period is never exceeded): samples still in flight from
    processes that just stopped get in."""
    deadline = time.monotonic() + 10 * quiet_s
    last, since = rec.received, time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(quiet_s / 5)
        if rec.received != last:
            last, since = rec.received, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return


def main(argv: list[str] | None = None) -> int:
    from agent.cli import module_main

    return module_main("python -m logs.recorder", __doc__.split("\n\n")[0], add_record_args,
                       record, "recorder", argv)


if __name__ == "__main__":
    sys.exit(main())

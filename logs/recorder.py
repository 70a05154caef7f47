"""The recorder: every Zenoh sample of one swarm into one MCAP file (or parts), nothing lost.

    python -m logs.recorder --swarm NAME --out PATH.mcap --connect EP [--metadata-json FILE]
                            [--split-minutes M]

One subscriber on ``mosquito/<swarm>/**`` (one subscriber, so per-key order holds). Its callback
only stamps the receive time and appends (time, key, payload) to an unbounded queue; a writer
thread does all file I/O, so a slow disk never blocks the Zenoh session. The writer finishes the
current chunk at least every `flush_s` seconds (0.5 s by default), so after a kill -9 the file
reads back (logs.reader recovers it) up to the last flushed chunk.

With `split_s` the recording is a series of finished MCAP files PATH-000.mcap, PATH-001.mcap,
... (`part_path`), cut on the log-time grid start + k * split_s at a message boundary; each part
has its own header, run metadata, `mosquito.part` record, channels and summary (docs/logs.md,
"Splitting a recording"). A file never holds more than MCAP's 65,535 channels (one per key):
past that the recording goes on in the next part, split or not.

Readiness: the liveliness token ``mosquito/<swarm>/alive/recorder/0`` is declared once the
file holds its header and run metadata and the subscriber is declared. SIGINT or SIGTERM
finishes the file (summary, index, `mosquito.recorder` metadata) *before* the Zenoh session is
closed (a session whose router died with the recorder's parent must not hold the file up) and
prints one JSON line on stdout: ``{"received": ..., "written": ..., ...}`` where received ==
written.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import threading
import time
import uuid
from collections import deque
from pathlib import Path
from typing import Any

import msgpack
from mcap.writer import CompressionType, Writer

import logs.layout as layout
from agent import lifeline
from agent.errors import LogError, WireError
from agent.keys import Keys, check_name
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


PART_METADATA = "mosquito.part"
"""the metadata record that says which part of a split recording a file is"""

MIN_SPLIT_S = 1.0
"""the shortest part a split recording may have [s]"""

MAX_CHANNELS = 65_535
"""channels one MCAP file can hold (16-bit ids, 0 reserved): a recording whose keys outgrow it
goes on in a new part (a swarm flying apart crosses a new pose cell every second or so)"""


def part_path(base: Path, index: int) -> Path:
    """The file of part `index` of a recording split from `base`: RUN.mcap -> RUN-000.mcap
    (at least three digits, more from part 1000 on)."""
    base = Path(base)
    return base.with_name(f"{base.stem}-{index:03d}{base.suffix}")


def part_index(base: Path, candidate: Path) -> int | None:
    """The part index of `candidate` if it is named as a part of `base`, else None."""
    base = Path(base)
    m = re.fullmatch(rf"{re.escape(base.stem)}-(\d{{3,}}){re.escape(base.suffix)}",
                     Path(candidate).name)
    return int(m.group(1)) if m else None


def existing_parts(base: Path) -> list[Path]:
    """The part files of `base` present on disk, in part order."""
    base = Path(base)
    if not base.parent.is_dir():
        return []
    found = [(part_index(base, c), c) for c in base.parent.iterdir()]
    return [c for i, c in sorted((i, c) for i, c in found if i is not None)]


class Recorder:
    """Writes (receive time, key, payload) samples of one swarm to an MCAP file, or with
    `split_s` to a series of finished MCAP parts of `split_s` seconds of log time each.

    A file that would need more than `max_channels` channels is finished and the recording
    goes on in the next part; a recording not split until then becomes one (its file is
    renamed part 0)."""

    def __init__(self, out: Path, swarm: str, metadata: dict[str, Any] | None = None,
                 flush_s: float = 0.5, compression: str = "zstd",
                 chunk_size: int = 1 << 20, split_s: float | None = None,
                 max_channels: int = MAX_CHANNELS) -> None:
        self.keys = Keys(swarm)
        self.out = Path(out)
        self.flush_s = flush_s
        self.split_s = split_s
        self.max_channels = max_channels
        self.in_parts = split_s is not None
        """whether the recording is a series of parts (split, or its keys outgrew a file)"""
        self.received = 0
        self.written = 0
        self.no_stamp = 0
        self.foreign_keys = 0
        self.high_water = 0
        self.flushes = 0
        self.after_close = 0
        """samples that arrived after close() began: not part of the recording"""
        self._clock_key, self._run_end_key = self.keys.clock(), self.keys.event("run_end")
        self.world_heard = False
        """a world clock was recorded: the run has a world, whose run_end ends it"""
        self.run_end_heard = False
        self.parts: list[Path] = []
        self._queue: deque[tuple[int, str, bytes]] = deque()
        self._lock = threading.Lock()
        self._closed = False
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._seq: dict[str, int] = {}
        self._comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                      "none": CompressionType.NONE}.get(compression)
        if self._comp is None:
            raise LogError(f"compression {compression!r} must be zstd, lz4 or none")
        if split_s is not None and split_s < MIN_SPLIT_S:
            raise LogError(f"parts of {split_s:g} s are too short: split into parts of at "
                           f"least {MIN_SPLIT_S:g} s")
        if split_s is not None and existing_parts(self.out):
            raise LogError(f"{existing_parts(self.out)[0]} exists (parts of an earlier split "
                           f"recording): give another --out or move those files away")
        self._chunk_size = chunk_size
        self.run_meta = run_metadata(swarm, metadata)
        self.run_id = uuid.uuid4().hex
        self._start_ns = int(self.run_meta["start_time_ns"])
        self._open_part(0, self._start_ns, self._window_end(self._start_ns))
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # ---- producer side (the Zenoh callback thread) -------------------------------------------
    def push(self, key: str, payload: bytes, t_ns: int | None = None) -> None:
        """Queue one sample received at `t_ns` (default: now); never blocks on I/O. After
        close() began the sample is only counted in `after_close`."""
        with self._lock:
            if self._closed:
                self.after_close += 1
                return
            self.received += 1
            self._queue.append((time.time_ns() if t_ns is None else t_ns, key, payload))
        if key == self._clock_key:
            self.world_heard = True
        elif key == self._run_end_key:
            self.run_end_heard = True

    def on_sample(self, sample) -> None:
        """zenoh subscriber callback: `push` the sample, stamped with its receive time."""
        t = time.time_ns()
        self.push(str(sample.key_expr), sample.payload.to_bytes(), t)

    # ---- the files (writer thread, and __init__ / close) ------------------------------------
    def _window_end(self, window_start: int) -> int | None:
        return None if self.split_s is None else window_start + int(self.split_s * 1e9)

    def _part_record(self, index: int, window_start: int, window_end: int | None) -> None:
        self._writer.add_metadata(PART_METADATA, {
            "run_id": self.run_id, "index": str(index),
            "split_s": "" if self.split_s is None else repr(self.split_s),
            "window_start_ns": str(window_start),
            "window_end_ns": "" if window_end is None else str(window_end),
            "base": self.out.name,
            "previous": self.parts[index - 1].name if index > 0 else ""})

    def _open_part(self, index: int, window_start: int, window_end: int | None) -> None:
        """Start the file of part `index` (the only file without parts): header, run
        metadata and, in parts, the `mosquito.part` record."""
        path = part_path(self.out, index) if self.in_parts else self.out
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "wb")  # closed in _finish_part()
        except OSError as exc:
            raise LogError(f"cannot write {path}: {exc.strerror}") from None
        self.parts.append(path)
        self._writer = Writer(self._file, chunk_size=self._chunk_size, compression=self._comp)
        self._writer.start(profile="", library=f"{layout.LIBRARY} mcap-python")
        self._writer.add_metadata(layout.RUN_METADATA, self.run_meta)
        self._window = (window_start, window_end)
        self._part_end = window_end
        if self.in_parts:
            self._part_record(index, window_start, window_end)
        self._file.flush()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._part_first = (self.written, self.no_stamp, self.foreign_keys, self.flushes)

    def _finish_part(self, reason: str, last: bool) -> dict[str, Any]:
        """Write the `mosquito.recorder` record, the summary and the footer of the current
        file and close it; the record's counts are this part's (the whole run's when not
        split)."""
        summary = self.summary(reason, last)
        self._writer.add_metadata(layout.RECORDER_METADATA,
                                  {k: str(v) for k, v in summary.items()})
        self._writer.finish()
        self._file.close()
        return summary

    def _rotate(self, t: int, reason: str = "split") -> None:
        """Finish the current part and open the next: for "split", the one whose window holds
        log time `t`; for "channels" (the file is full), one for the rest of the window."""
        if not self.in_parts:  # one file so far: it becomes part 0
            self.in_parts = True
            self._part_record(0, self._start_ns, t)
        self._finish_part(reason, last=False)
        if self.parts[0].name != part_path(self.out, 0).name:
            os.replace(self.parts[0], part_path(self.out, 0))
            self.parts[0] = part_path(self.out, 0)
        if reason == "split":
            split_ns = int(self.split_s * 1e9)
            start = self._start_ns + (t - self._start_ns) // split_ns * split_ns
            window = (start, self._window_end(start))
        else:
            window = (t, self._window[1])
        self._open_part(len(self.parts), *window)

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
        self._seq.setdefault(key, 0)
        return cid

    def _write_pending(self) -> int:
        q, n = self._queue, 0
        depth = len(q)
        if depth > self.high_water:
            self.high_water = depth
        seq, end = self._seq, self._part_end
        add, channels = self._writer.add_message, self._channels
        while q:
            t, key, payload = q.popleft()
            if end is not None and t >= end:
                self._rotate(t)
                end, add, channels = self._part_end, self._writer.add_message, self._channels
            cid = channels.get(key)
            if cid is None:
                if len(channels) >= self.max_channels:
                    self._rotate(t, "channels")
                    end, add, channels = self._part_end, self._writer.add_message, self._channels
                cid = self._channel(key)
            stamp = stamp_of(payload)
            if stamp is None:
                self.no_stamp += 1
                stamp = t
            seq[key] += 1  # per key over the whole recording: continuous across parts
            add(cid, t, payload, stamp, seq[key] & 0xFFFFFFFF)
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
        """Stop taking samples, write what is queued, the summary metadata and the index;
        return the counts of the whole recording. Needs no Zenoh session: call it first."""
        with self._lock:
            self._closed = True
        self._stop.set()
        self._thread.join()
        if self._error is not None:
            raise LogError(f"recorder writer failed: {self._error!r}; {self.parts[-1]} is "
                           f"readable up to the last flushed chunk")
        self._finish_part(reason, last=True)
        return self.totals(reason)

    def summary(self, reason: str = "", last: bool = True) -> dict[str, Any]:
        """The `mosquito.recorder` record of the current file: its own counts (a part's
        `received` is what it wrote, plus, for the last part, what was received and not
        written), then the totals of the recording so far."""
        w0, ns0, fk0, fl0 = self._part_first
        written = self.written - w0
        out = {"received": written + (self.received - self.written if last else 0),
               "written": written, "no_stamp": self.no_stamp - ns0,
               "foreign_keys": self.foreign_keys - fk0, "channels": len(self._channels),
               "queue_high_water": self.high_water, "flushes": self.flushes - fl0,
               "stop_reason": reason, "stop_time_ns": time.time_ns(),
               "out": str(self.parts[-1])}
        if self.in_parts:
            out.update({"part": len(self.parts) - 1, "last": str(last).lower(),
                        "total_received": self.received if last else self.written,
                        "total_written": self.written})
            if last:
                out["parts"] = len(self.parts)
        return out

    def totals(self, reason: str = "") -> dict[str, Any]:
        """The counts of the whole recording (what `mosquito record` prints)."""
        return {"received": self.received, "written": self.written, "no_stamp": self.no_stamp,
                "foreign_keys": self.foreign_keys, "channels": len(self._seq),
                "queue_high_water": self.high_water, "flushes": self.flushes,
                "stop_reason": reason, "out": str(self.out),
                "parts": [str(p) for p in self.parts] if self.in_parts else None,
                "after_close": self.after_close}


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
                             "S seconds (default 0.3), for at most 10 S, or 1 s once the "
                             "parent is gone: what is in flight gets in")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    parser.add_argument("--split-minutes", type=float, default=None, metavar="M",
                        help="write parts of M minutes of log time each (fractions allowed, "
                             "at least 1 s), each a finished MCAP: --out RUN.mcap gives "
                             "RUN-000.mcap, RUN-001.mcap, ...; `mosquito info|verify|analyze "
                             "RUN.mcap` reads the parts as one run")
    add_transport_args(parser)


SESSION_CLOSE_S = 1.0
"""how long closing the Zenoh session may take once the file is finished [s]"""


def record(args: argparse.Namespace) -> int:
    """Run the recorder until SIGINT or SIGTERM (the handler of `mosquito record`).

    On the way out the file is finished first and the Zenoh session closed last, within
    `SESSION_CLOSE_S`: when the recorder's parent died (the lifeline's SIGTERM, SIGKILL 3 s
    later) its router usually died too, and nothing may wait on it before the file is whole."""
    from agent.transport import session_from_args

    check_name("swarm name", args.swarm)
    if not 0 < args.flush <= 1.0:
        raise LogError(f"--flush {args.flush} must be in (0, 1] s: the file must be readable "
                       "up to about a second before a crash")
    split_s = None if args.split_minutes is None else args.split_minutes * 60.0
    if split_s is not None and not split_s >= MIN_SPLIT_S:
        raise LogError(f"--split-minutes {args.split_minutes:g} gives parts of {split_s:g} s: "
                       f"give at least {MIN_SPLIT_S / 60:.3f} ({MIN_SPLIT_S:g} s)")
    extra = load_metadata_file(args.metadata_json) if args.metadata_json else None
    stop = threading.Event()
    reason = {"why": "stopped"}

    def on_signal(signum, _frame):  # a flag only: the teardown runs on the main thread
        reason["why"] = signal.Signals(signum).name
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = session_from_args(args)  # first: a bad --connect leaves no file behind
    try:
        rec = Recorder(args.out, args.swarm, extra, flush_s=args.flush,
                       compression=args.compression, split_s=split_s)
    except BaseException:
        _close_session(session, SESSION_CLOSE_S)
        raise
    try:
        declared = _serve(session, rec, args, stop)  # kept until the session closes
    except BaseException:
        _close_quietly(rec, "error")
        _close_session(session, SESSION_CLOSE_S)
        raise
    try:
        summary = rec.close(reason["why"])  # the file is finished before the session closes
    except BaseException:
        _close_session(session, SESSION_CLOSE_S)
        raise
    print(json.dumps({k: summary[k] for k in ("received", "written", "no_stamp",
                                               "queue_high_water", "channels", "out", "parts",
                                               "after_close")}), flush=True)
    code = 0 if summary["received"] == summary["written"] else 1
    if not _close_session(session, SESSION_CLOSE_S):
        print(f"recorder: the Zenoh session did not close within {SESSION_CLOSE_S:g} s (its "
              f"router is gone?); {args.out} is finished, exiting", file=sys.stderr, flush=True)
        os._exit(code)  # a stuck session thread must not hold the process either
    del declared  # the subscriber and token, held until the session closed
    return code


def _serve(session, rec: Recorder, args: argparse.Namespace, stop: threading.Event) -> tuple:
    """Subscribe, declare the readiness token, record until `stop`, then linger; return the
    subscriber and the token (undeclared by the session's close, after the file is
    finished)."""
    import zenoh

    keys = Keys(args.swarm)
    sub = session.declare_subscriber(keys.all(), zenoh.handlers.Callback(rec.on_sample))
    token = session.liveliness().declare_token(keys.alive("recorder", 0))
    while not stop.wait(0.2):
        pass
    _linger(rec, args.linger, _linger_budget(args.linger))
    return sub, token


def _close_quietly(rec: Recorder, reason: str) -> None:
    """Finish the file on an error path; the error being raised is the one to report."""
    try:
        rec.close(reason)
    except LogError:
        pass


def _linger_budget(quiet_s: float) -> float:
    """The longest `_linger` may take: 10 quiet periods, but only a third of the lifeline's
    grace once the parent is gone (so the file is finished well before its SIGKILL)."""
    parent = lifeline.parent_pid()
    if parent is not None and os.getppid() != parent:
        return min(10 * quiet_s, lifeline.GRACE_S / 3)
    return 10 * quiet_s


def _linger(rec: Recorder, quiet_s: float, budget_s: float) -> None:
    """After the stop signal, keep recording until nothing arrived for `quiet_s`, for at most
    `budget_s`: samples still in flight from processes that just stopped get in. A run with a
    world is not over before the world's run_end (its summary, published in its teardown, which
    a loaded machine can delay past a quiet period): then it waits for that too, within the
    budget."""
    deadline = time.monotonic() + budget_s
    last, since = rec.received, time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(min(quiet_s / 5, max(0.0, deadline - time.monotonic())))
        if rec.received != last:
            last, since = rec.received, time.monotonic()
        elif (time.monotonic() - since >= quiet_s
              and (rec.run_end_heard or not rec.world_heard)):
            return


def _close_session(session, timeout_s: float) -> bool:
    """Close `session` (and with it its subscriber and token) on a daemon thread; whether it
    closed within `timeout_s`."""
    done = threading.Event()

    def work() -> None:
        try:
            session.close()
        except Exception:  # noqa: BLE001 - a dead router's session may fail to close; nothing to do
            pass
        finally:
            done.set()

    threading.Thread(target=work, name="session-close", daemon=True).start()
    return done.wait(timeout_s)


def main(argv: list[str] | None = None) -> int:
    from agent.cli import module_main

    return module_main("python -m logs.recorder", __doc__.split("\n\n")[0], add_record_args,
                       record, "recorder", argv)


if __name__ == "__main__":
    sys.exit(main())

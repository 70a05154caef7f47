"""Reading mosquito MCAP files, finished or not: the one module every log command reads through.

`open_log(path)` scans the file record by record (not through its summary), so a file whose
recorder was killed reads back up to its last complete chunk: a torn chunk at the end is
reported, not raised. Messages come back in file order, which is the recorder's receive order,
so per-key order is exactly what the recorder saw.

A recording split by `mosquito record --split-minutes` (RUN-000.mcap, RUN-001.mcap, ...) is
read as one run by `open_log("RUN.mcap")` when RUN.mcap itself does not exist: the parts are
scanned one by one and merged (channels by topic, chunks in part order); a missing part, a part
of another recording, or an unfinished last part is a warning, as for a single file. One part
opened alone reads as what it is, with a warning that says so.

Bad input raises `LogError` with one line that says what is wrong: not an MCAP file, nothing
readable at all, no `mosquito.run` metadata (another program's MCAP), a schema version from the
future. Everything still readable in a damaged file is read, with a warning in `McapLog.warnings`.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel as McapChannel
from mcap.records import Header, Metadata, Schema

import logs.layout as layout
from agent.errors import LogError, WireError
from agent.keys import Keys
from logs.metadata import RunInfo, parse_run_metadata
from logs.recorder import PART_METADATA, existing_parts, part_index

MAGIC = b"\x89MCAP0\r\n"
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQII")


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    """the Zenoh key expression"""
    message_encoding: str
    schema_name: str
    schema_encoding: str


class LogMessage(NamedTuple):
    topic: str
    log_time: int
    """receive time at the recorder [ns since the epoch]"""
    publish_time: int
    """the sender's stamp [ns since the epoch]"""
    data: bytes
    channel_id: int
    sequence: int


@dataclass
class _ChunkRef:
    offset: int
    start_ns: int
    end_ns: int
    file: int = 0
    """index into McapLog.files"""


@dataclass
class McapLog:
    """What a scan of one MCAP file found; `messages()` reads the messages again, lazily."""

    path: Path
    size: int
    library: str = ""
    profile: str = ""
    finished: bool = False
    """the file ends with a footer and magic (the recorder stopped cleanly)"""
    lost_bytes: int = 0
    """bytes after the last complete record (a torn chunk)"""
    warnings: list[str] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    chunks: list[_ChunkRef] = field(default_factory=list)
    run: RunInfo | None = None
    run_error: str | None = None
    files: list[Path] = field(default_factory=list)
    """the files read: [path], or the parts of a split recording"""
    _schemas: dict[int, Schema] = field(default_factory=dict, repr=False)
    _cid_maps: list[dict[int, int]] = field(default_factory=list, repr=False)
    """per file of a split recording: its channel ids -> this log's (empty: the same)"""

    @property
    def recovered(self) -> bool:
        """Read from a file that was not finished (the recorder was killed or still runs)."""
        return not self.finished

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def require_run(self) -> RunInfo:
        """The parsed `mosquito.run` metadata, or LogError (foreign MCAP, future schema)."""
        if self.run is None:
            raise LogError(f"{self.path}: {self.run_error}")
        return self.run

    def messages(self, start_ns: int | None = None, end_ns: int | None = None,
                 topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """Messages in file (= receive) order with start_ns <= log_time < end_ns."""
        wanted = None if topics is None else set(topics)
        with contextlib.ExitStack() as outer:
            current, stack, m, channels = -1, None, None, self.channels
            for ref in self.chunks:  # in file order: one file open at a time
                if start_ns is not None and ref.end_ns < start_ns:
                    continue
                if end_ns is not None and ref.start_ns >= end_ns:
                    continue
                if ref.file != current:
                    if stack is not None:
                        stack.close()
                    stack = outer.enter_context(contextlib.ExitStack())
                    m, channels = self._open_mmap(stack, ref.file), self._file_channels(ref.file)
                    current = ref.file
                records = _chunk_records(m, ref.offset)
                for op, body in _records(records):
                    if op != Opcode.MESSAGE:
                        continue
                    cid, seq, log_t, pub_t = _MSG.unpack_from(body, 0)
                    ch = channels.get(cid)
                    if ch is None or (wanted is not None and ch.topic not in wanted):
                        continue
                    if (start_ns is not None and log_t < start_ns) or (
                            end_ns is not None and log_t >= end_ns):
                        continue
                    yield LogMessage(ch.topic, log_t, pub_t, bytes(body[_MSG.size:]), ch.id,
                                     seq)

    def _open_mmap(self, stack: contextlib.ExitStack, index: int):
        path = self.files[index] if self.files else self.path
        f = stack.enter_context(open(path, "rb"))
        return stack.enter_context(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))

    def _file_channels(self, index: int) -> dict[int, ChannelInfo]:
        """File `index`'s channel ids -> this log's channels."""
        remap = self._cid_maps[index] if index < len(self._cid_maps) else {}
        if not remap:
            return self.channels
        return {raw: self.channels[cid] for raw, cid in remap.items()}

    def wire_messages(self, topics: Iterable[str] | None = None, **kw) -> Iterator[
            tuple[str, tuple[str, ...], LogMessage]]:
        """(wire topic, key args, message) of this run's msgpack channels (see agent.keys.Keys)."""
        run = self.require_run()
        keys = Keys(run.swarm)
        wanted = None if topics is None else set(topics)
        parsed: dict[str, tuple[str, tuple[str, ...]] | None] = {}
        for ch in self.channels.values():
            try:
                tp = keys.parse(ch.topic)
            except WireError:
                tp = None
            ok = tp and ch.message_encoding == layout.MESSAGE_ENCODING and (
                wanted is None or tp[0] in wanted)
            parsed[ch.topic] = tp if ok else None
        keep = [k for k, v in parsed.items() if v]
        for msg in self.messages(topics=keep, **kw):
            topic, args = parsed[msg.topic]
            yield topic, args, msg


def open_log(path: str | Path) -> McapLog:
    """Scan an MCAP file, or the parts of a split recording named after an absent `path`
    (see the module docstring); raise LogError if it is not one or nothing can be read."""
    path = Path(path)
    if not path.exists():
        parts = existing_parts(path)
        if parts:
            return _merge_parts(path, [_open_file(p) for p in parts])
    log = _open_file(path)
    _note_part(log)
    return log


def _open_file(path: Path) -> McapLog:
    try:
        size = path.stat().st_size
        f = open(path, "rb")  # closed below
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read it ({exc.strerror})") from None
    with f:
        head = f.read(8)
        if head != MAGIC:
            raise LogError(f"{path} is not an MCAP file (its first bytes are {head[:8]!r}, not "
                           "the MCAP magic); give a file written by `mosquito record`")
        log = McapLog(path=path, size=size, files=[path])
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
            _scan(log, m)
    _check_run(log)
    return log


def _records(buf, start: int = 0, end: int | None = None) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of the complete records in buf[start:end]; stops at a torn record."""
    view = memoryview(buf)
    end = len(view) if end is None else end
    pos = start
    while pos + 9 <= end:
        op, length = _REC.unpack_from(view, pos)
        if pos + 9 + length > end:
            return
        yield op, view[pos + 9: pos + 9 + length]
        pos += 9 + length


def _chunk_records(m, offset: int) -> bytes:
    op, length = _REC.unpack_from(m, offset)
    return _decompress(memoryview(m)[offset + 9: offset + 9 + length])[0]


def _decompress(body: memoryview) -> tuple[bytes, int, int]:
    """The uncompressed records of a chunk body, with its (start, end) log times."""
    start, end, usize, crc, clen = _CHUNK.unpack_from(body, 0)
    comp = bytes(body[_CHUNK.size: _CHUNK.size + clen]).decode()
    pos = _CHUNK.size + clen
    (dlen,) = struct.unpack_from("<Q", body, pos)
    data = body[pos + 8: pos + 8 + dlen]
    if comp == "zstd":
        import zstandard

        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
    elif comp == "lz4":
        import lz4.frame

        out = lz4.frame.decompress(data)
    elif comp == "":
        out = bytes(data)
    else:
        raise LogError(f"chunk compression {comp!r} is not zstd, lz4 or none")
    if len(out) != usize or (crc and zlib.crc32(out) != crc):
        raise LogError("chunk CRC or size mismatch")
    return out, start, end


def _parse(cls, body: memoryview):
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def _scan(log: McapLog, m) -> None:
    pos, end = 8, len(m)
    complete = 8
    for op, body in _records(m, 8):
        offset = pos
        pos += 9 + len(body)
        complete = pos
        if op == Opcode.HEADER:
            h = _parse(Header, body)
            log.library, log.profile = h.library, h.profile
        elif op == Opcode.METADATA:
            md = _parse(Metadata, body)
            log.metadata.setdefault(md.name, dict(md.metadata))
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            _schema_or_channel(log, op, body)
        elif op == Opcode.CHUNK:
            try:
                data, c_start, c_end = _decompress(body)
            except Exception as exc:  # zstd/lz4 raise their own types
                log.warnings.append(f"warning: chunk at byte {offset} is corrupt ({exc}); "
                                    "its messages are skipped")
                continue
            _scan_chunk(log, data)
            log.chunks.append(_ChunkRef(offset, c_start, c_end))
        elif op == Opcode.FOOTER:
            log.finished = m[pos: pos + 8] == MAGIC
            if log.finished:
                complete = end
            break
    log.lost_bytes = end - complete
    if not log.finished:
        n_read = sum(log.counts.values())
        log.warnings.append(
            f"warning: {log.path} was not finished (recorder killed, or still running): "
            f"recovered {n_read} messages from {len(log.chunks)} complete chunks; the last "
            f"{log.lost_bytes} bytes (a torn chunk) are lost")


def _schema_or_channel(log: McapLog, op: int, body) -> None:
    if op == Opcode.SCHEMA:
        s = _parse(Schema, body)
        log._schemas[s.id] = s
        return
    c = _parse(McapChannel, body)
    if c.id in log.channels:
        return
    s = log._schemas.get(c.schema_id)
    log.channels[c.id] = ChannelInfo(c.id, c.topic, c.message_encoding,
                                     s.name if s else "", s.encoding if s else "")
    log.counts.setdefault(c.id, 0)


def _scan_chunk(log: McapLog, data: bytes) -> None:
    counts = log.counts
    lo, hi = log.start_ns, log.end_ns
    for op, body in _records(data):
        if op == Opcode.MESSAGE:
            cid, _, t, _ = _MSG.unpack_from(body, 0)
            counts[cid] = counts.get(cid, 0) + 1
            if lo is None or t < lo:
                lo = t
            if hi is None or t > hi:
                hi = t
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            _schema_or_channel(log, op, body)
    log.start_ns, log.end_ns = lo, hi


def _check_run(log: McapLog) -> None:
    meta = log.metadata.get(layout.RUN_METADATA)
    if meta is None and not log.finished and not log.library:
        log.run_error = (f"the file ends at byte {log.size}, before its header and run "
                         "metadata: nothing of the run is left to read")
        log.warnings.append(f"warning: {log.run_error}")
    elif meta is None:
        log.run_error = (f"no {layout.RUN_METADATA} metadata: this MCAP was not written by "
                         f"`mosquito record` (library {log.library!r})")
        log.warnings.append(f"warning: {log.run_error}")
    else:
        try:
            log.run = parse_run_metadata(meta)
        except LogError as exc:
            log.run_error = str(exc)
            log.warnings.append(f"warning: {exc}")
    foreign = sorted({c.message_encoding for c in log.channels.values()
                      if c.message_encoding != layout.MESSAGE_ENCODING})
    if foreign:
        n = sum(c.message_encoding != layout.MESSAGE_ENCODING for c in log.channels.values())
        log.warnings.append(f"warning: {n} channel(s) use message encodings {foreign}, not "
                            f"{layout.MESSAGE_ENCODING}: they are listed but not decoded")


def recorder_summary(log: McapLog) -> dict[str, Any] | None:
    """The `mosquito.recorder` counters (ints where they are ints), or None (killed)."""
    meta = log.metadata.get(layout.RECORDER_METADATA)
    if meta is None:
        return None
    return {k: int(v) if v.lstrip("-").isdigit() else v for k, v in meta.items()}


# ---- split recordings ---------------------------------------------------------------------------


def _note_part(log: McapLog) -> None:
    """Warn that a file opened alone is one part of a split recording."""
    part = log.metadata.get(PART_METADATA)
    if part is None:
        return
    base = log.path.with_name(part.get("base", "?"))
    log.warnings.append(f"warning: {log.path} is part {part.get('index', '?')} of a split "
                        f"recording: give {base} to read all its parts as one run")


def _merge_parts(base: Path, parts: list[McapLog]) -> McapLog:
    """One McapLog over the parts of a split recording, in part order."""
    first = parts[0]
    run_id = first.metadata.get(PART_METADATA, {}).get("run_id")
    for p in parts:
        meta = p.metadata.get(PART_METADATA)
        if meta is None or meta.get("run_id") != run_id:
            raise LogError(f"{p.path} is not a part of the recording {parts[0].path} starts "
                           f"(run id {run_id}): move it away, or read the files one by one")
    log = McapLog(path=base, size=sum(p.size for p in parts), library=first.library,
                  profile=first.profile, metadata=dict(first.metadata),
                  files=[p.path for p in parts])
    by_topic: dict[str, int] = {}
    for i, p in enumerate(parts):
        log.warnings.extend(p.warnings)
        log.lost_bytes += p.lost_bytes
        remap = {}
        for raw, ch in p.channels.items():
            cid = by_topic.setdefault(ch.topic, len(by_topic) + 1)
            remap[raw] = cid
            if cid not in log.channels:
                log.channels[cid] = ChannelInfo(cid, ch.topic, ch.message_encoding,
                                                ch.schema_name, ch.schema_encoding)
            log.counts[cid] = log.counts.get(cid, 0) + p.counts.get(raw, 0)
        log._cid_maps.append(remap)
        log.chunks.extend(_ChunkRef(c.offset, c.start_ns, c.end_ns, i) for c in p.chunks)
        for t in (p.start_ns, p.end_ns):
            if t is not None:
                log.start_ns = t if log.start_ns is None else min(log.start_ns, t)
                log.end_ns = t if log.end_ns is None else max(log.end_ns, t)
    log.finished = _check_parts(base, parts, log.warnings)
    _merge_recorder_summary(log, parts)
    log.metadata[PART_METADATA] = {  # "index": the first part read (not 0: a part is missing)
        "run_id": run_id or "", "index": first.metadata[PART_METADATA].get("index", ""),
        "parts": str(len(parts)), "split_s": first.metadata[PART_METADATA].get("split_s", ""),
        "files": ", ".join(p.path.name for p in parts)}
    _check_run(log)
    return log


def _check_parts(base: Path, parts: list[McapLog], warnings: list[str]) -> bool:
    """Whether the parts are the whole recording, finished; a warning for each gap."""
    indices = [part_index(base, p.path) for p in parts]
    missing = sorted(set(range(max(indices) + 1)) - set(indices))
    if missing:
        warnings.append(f"warning: parts {missing} of {base} are missing: their messages are "
                        "not in this run")
    last = recorder_summary(parts[-1])
    whole = last is not None and last.get("last") == "true"
    if last is not None and last.get("last") != "true":
        warnings.append(f"warning: {parts[-1].path} is not the last part of {base} (it says "
                        "another part follows): the end of the run is missing")
    return whole and not missing and all(p.finished for p in parts)


def _merge_recorder_summary(log: McapLog, parts: list[McapLog]) -> None:
    """`mosquito.recorder` of the whole run: the last part's, with the run's totals."""
    meta = parts[-1].metadata.get(layout.RECORDER_METADATA)
    if meta is None:
        log.metadata.pop(layout.RECORDER_METADATA, None)
        return
    merged = dict(meta)
    merged["received"] = meta.get("total_received", meta.get("received", ""))
    merged["written"] = meta.get("total_written", meta.get("written", ""))
    merged["out"] = str(log.path)
    log.metadata[layout.RECORDER_METADATA] = merged

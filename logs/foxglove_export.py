"""`mosquito export --foxglove IN.mcap -o OUT.mcap`: a recorded run as an MCAP Foxglove opens.

The recording holds msgpack payloads (agent/messages.py) that Foxglove cannot decode. This reads
it as a `logs.run.Run`, assembles one frame per world tick or mocap frame (`logs.frames`), and
writes the channels of `logs.foxglove` (protobuf well-known schemas and JSON series) with the
official foxglove-sdk MCAP writer. Every message keeps the recorded log time, so Foxglove's
timeline is the run's. The run's `mosquito.run` metadata is copied, and a `mosquito.export`
record says what was exported from what.

Bad input gets one line (LogError): not an MCAP, not written by `mosquito record`, a schema
version from the future. A truncated recording (recorder killed) is exported as far as it reads,
with a warning.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent import __version__
from agent.errors import LogError
from agent.extras import require
from agent.keys import PREFIX, Keys
from agent.progress import bar as progress_bar
from agent.progress import wanted
from logs.frames import VIEW_TOPICS, CommandGate, Frame, FrameAssembler, Note
from logs.reader import open_log
from logs.run import Run

EXPORT_METADATA = "mosquito.export"
SOURCE_METADATA = "mosquito.source_run"


@dataclass
class ExportSummary:
    input: str
    output: str
    frames: int = 0
    frames_incomplete: int = 0
    events: int = 0
    series: int = 0
    messages_in: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    recovered: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def speedup(self) -> float:
        """Simulated time exported per second of wall time."""
        return self.sim_time_s / self.wall_s if self.wall_s > 0 else float("inf")


def open_run(path: str | Path) -> Run:
    """Open a `mosquito record` file to view; LogError if it is not one (or from a future
    schema), is an export already, or holds no message of its swarm."""
    log = open_log(path)
    if EXPORT_METADATA in log.metadata:
        raise LogError(f"{path} is already a Foxglove export (it has {EXPORT_METADATA} "
                       "metadata): open it in Foxglove, or export the recording it came from")
    run = Run(log)  # foreign MCAP, future schema: LogError
    swarm = run.info.swarm
    if not any(c.topic.startswith(f"{PREFIX}/{swarm}/") for c in log.channels.values()):
        if log.recovered:
            raise LogError(f"{path} was cut before its first complete chunk (recorder killed "
                           "within its first second?): no message to show")
        raise LogError(f"{path}: no channel of swarm {swarm!r}: nothing to show")
    return run


def view_warnings(run: Run) -> list[str]:
    """The log's warnings, and one if the recorded scenario does not load."""
    warnings = list(run.log.warnings)
    if run.scenario_error is not None:
        warnings.append(f"warning: the recorded scenario does not load ({run.scenario_error}); "
                        "drawing with default ranges")
    return warnings


def several_intruders(run: Run) -> bool:
    """Whether the recorded scenario flies more than one intruder (True if it does not load:
    the views then decode every command, which shows the same, only slower)."""
    if run.scenario is None:
        return True
    from agent.errors import ConfigError
    from agent.intruders import intruder_specs

    try:
        return len(intruder_specs(run.scenario)) > 1
    except ConfigError:
        return True


def samples(run: Run) -> Iterator[tuple[int, Any]]:
    """(log time [ns], decoded message) of the view topics in receive order; bad payloads are
    counted in `run.drops` and skipped. Commands are decoded only while a live parameter change
    is not yet confirmed by every guardian's commands (`frames.CommandGate`), or always with
    several intruders: a pursuer may then switch targets without changing phase, which its
    commands say and its statuses (sent on phase changes) do not."""
    gate = CommandGate()
    every = several_intruders(run)
    for topic, log_time, msg in run.stream(VIEW_TOPICS, keep=lambda topic: topic != "cmd"
                                           or every or gate.open):
        gate.see(topic, msg)
        yield log_time, msg


def assembler_for(run: Run) -> FrameAssembler:
    return FrameAssembler(h_des=run.scenario.gains.h_des if run.scenario is not None else None)


def frames_and_notes(run: Run, asm: FrameAssembler | None = None) -> Iterator[Frame | Note]:
    """Every frame and note of a run, in log-time order of completion."""
    asm = asm or assembler_for(run)
    for log_time, msg in samples(run):
        yield from asm.feed(log_time, msg)
    yield from asm.flush()


def clock_count(run: Run) -> int:
    """The clock messages of the run, from the log's summary (nothing decoded)."""
    key = Keys(run.info.swarm).clock()
    return sum(run.log.counts.get(cid, 0) for cid, ch in run.log.channels.items()
               if ch.topic == key)


def export(in_path: str | Path, out_path: str | Path, *, overwrite: bool = False,
           progress: bool | None = False, trail_s: float = 5.0) -> ExportSummary:
    """Write the Foxglove view of the run at `in_path` to `out_path`; return what was done.

    progress: a bar on stderr of the frames written, out of the recorded clocks (one frame
    each), `agent.progress.bar`: None = only on a terminal."""
    foxglove = require("foxglove", "foxglove")
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from logs.foxglove import FoxgloveChannels, SceneRenderer, ViewStyle

    in_path, out_path = Path(in_path), Path(out_path)
    if out_path.exists() and in_path.exists() and os.path.samefile(in_path, out_path):
        raise LogError(f"-o {out_path} is the input file: give another output path")
    if out_path.exists() and not overwrite:
        raise LogError(f"{out_path} exists: remove it or pass --force to overwrite it")
    t0 = time.perf_counter()
    run = open_run(in_path)
    summary = ExportSummary(str(in_path), str(out_path), recovered=run.log.recovered,
                            warnings=view_warnings(run))
    style = ViewStyle.for_scenario(run.scenario, trail_s=trail_s)
    renderer = SceneRenderer(style)
    tmp = out_path.with_name(out_path.name + ".partial")
    ctx = foxglove.Context()
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        writer = foxglove.open_mcap(str(tmp), allow_overwrite=True, context=ctx,
                                    writer_options=MCAPWriteOptions(
                                        compression=MCAPCompression.Zstd))
    except Exception as exc:  # the SDK raises its own FoxgloveError
        raise LogError(f"cannot write {out_path}: {exc}") from None
    ok = closed = False
    try:
        chans = FoxgloveChannels(ctx)
        bar = progress_bar(clock_count(run) or None, "export", "frame", enabled=progress,
                           leave=False)
        t_first = t_last = None
        asm = assembler_for(run)
        for item in frames_and_notes(run, asm):
            if isinstance(item, Note):
                chans.publish_note(item)
                continue
            renderer.observe(item)
            chans.publish_frame(renderer, item)
            t_first = item.t if t_first is None else t_first
            t_last = item.t
            bar.update()
        bar.close()
        meta = run.log.metadata.get("mosquito.run")
        if meta:  # not "mosquito.run": the export is not a recording the log tools could read
            writer.write_metadata(SOURCE_METADATA, meta)
        summary.frames = chans.counts["scene"]
        summary.frames_incomplete = asm.frames_incomplete
        summary.events = chans.counts["events"]
        summary.series = chans.counts["series"]
        summary.messages_in = run.log.message_count
        summary.dropped = dict(run.drops.counts)
        summary.sim_time_s = 0.0 if t_first is None else t_last - t_first
        writer.write_metadata(EXPORT_METADATA, {
            "source": in_path.name, "tool": "mosquito export --foxglove",
            "package_version": __version__, "frames": str(summary.frames),
            "events": str(summary.events), "recovered": str(run.log.recovered).lower()})
        writer.close()
        closed = True
        if summary.frames == 0:
            raise LogError(f"{in_path}: no pose frame in the recording: nothing to show")
        os.replace(tmp, out_path)
        ok = True
    finally:
        if not ok:
            if not closed:
                writer.close()
            tmp.unlink(missing_ok=True)
    if run.drops.total:
        summary.warnings.append(
            f"warning: {run.drops.total} bad payload(s) skipped ({run.drops.last_error})")
    summary.wall_s = time.perf_counter() - t0
    return summary


def export_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito export --foxglove`."""
    out = args.out or args.input.with_name(args.input.stem + ".foxglove.mcap")
    s = export(args.input, out, overwrite=args.force,
               progress=wanted(args.progress, json=args.json), trail_s=args.trail)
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

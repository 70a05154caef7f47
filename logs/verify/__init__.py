"""`mosquito verify`: re-execute a recorded run from the MCAP alone and compare bit for bit.

Every deterministic field of every recorded command, status, pose cell, clock and world event is
recomputed from the scenario, the seed, the fault schedule and the inputs each message names,
and compared as float64 bits; the fields left out, and why, are listed in docs/logs.md
("Verify"). Without Zenoh, four parts:

1. Frames (`check_frames`, every mode): each pose cell and clock against the pose source's
   rules: key, source, tick and time (t = k dt for the world), occupied cells, the live set
   (from the agent_lost / agent_rejoined events), and the fault and run_start events.
2. Agents (`check_guardians`): the guardian's own code path again, tick by tick: the cells it needed
   (`inputs`, from its recorded position, subscribed block, sense disk and the drop faults), the
   live parameters in force (the recorded `param` messages through `agent.live`), the (A2)
   memory chain, `agent.controller.decide` (acc, phase, target), and each status it published
   (tick, phase, target, subscribed cells, the counters that follow from its commands).
3. World (`check_world`, lockstep): `simulator.model.WorldModel(scenario, seed)` stepped with the
   commands the world used; every pose cell, every clock's cells and every ground-truth event
   (encounter, pursuit_start, escape, capture, closest_approach, run_end) must be the same.
4. Attribution: a mismatch that follows from another one (a command computed from a pose cell
   that does not re-integrate) is counted apart, so one bad sample is reported once.

A real-time run is checked for 1, 2 and its initial state: there the world used the latest
command it had, which the log records only by arrival time. Nothing here reads a clock (but the
progress bar's, `agent.progress`: the messages of each part counted when the part is done).

The parts live in `logs.verify.frames` (1), `logs.verify.agents` (2), `logs.verify.world` (3)
and here (4, and `verify`, which runs them all); `logs.verify.index` indexes the recorded run
once and `logs.verify.report` holds the mismatch records and the text.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections import defaultdict
from typing import Any

from agent.errors import LogError
from agent.progress import bar as progress_bar
from agent.progress import wanted
from logs.console import emit, warn
from logs.metadata import version_warnings
from logs.reader import McapLog, open_log
from logs.recorder import PART_METADATA
from logs.run import Run, collector_paused
from logs.verify.agents import AgentChecks, _cmd_tick, check_guardians
from logs.verify.frames import check_frames
from logs.verify.index import Frames, _last_int, commands_by_key, frames_of
from logs.verify.report import format_report
from logs.verify.world import check_world

__all__ = ["VERIFIED", "check_guardians", "check_world", "verify", "verify_command"]

MAX_REPORTED = 20
#: the wire topics verify decodes
VERIFIED = ("pose", "clock", "cmd", "status", "param", "event")
_KINDS = {"pose": 0, "clock": 1, "event": 2, "command": 3, "status": 4}
#: the topics checked by the frames (1) and by the agents (2), for the progress bar
_FRAME_TOPICS, _AGENT_TOPICS = ("pose", "clock", "event"), ("cmd", "status", "param")
_BAR = "{desc}: {percentage:3.0f}%|{bar}| {n}/{total} msg [{elapsed}<{remaining}{postfix}]"


def _run_facts(run: Run) -> tuple[Any, int | None, str | None, list[str]]:
    info = run.info
    warnings = version_warnings(info)
    if info.scenario is None:
        raise LogError(f"{run.path}: the run metadata holds no scenario; verify needs the "
                       "scenario the run used (record through `mosquito run --record`)")
    if run.scenario is None:
        raise LogError(f"{run.path}: the recorded scenario does not load here "
                       f"({run.scenario_error})")
    scenario = run.scenario
    seed, mode = info.seed, info.mode
    start = next((e for e in run.events if e.kind == "run_start"), None)
    if start is not None:
        seed = seed if seed is not None else start.data.get("seed")
        if mode is None and "realtime" in start.data:
            mode = "realtime" if start.data["realtime"] else "lockstep"
    return scenario, seed, mode, warnings


def _attribute(frame: list[dict], agents: list[dict], run: Run, fr: Frames
               ) -> tuple[list[dict], int, int]:
    """The agents' mismatches that are not consequences of a frame mismatch (a command or
    status computed from a pose cell or clock that does not re-execute); and how many were."""
    bad: set = set()
    for m in frame:
        if m["kind"] == "pose" and m["field"] != "missing":
            cx, cy = m["key"].rsplit("/", 2)[-2:]
            ticks = {m["tick"]} | ({m["recorded"]} if m["field"] == "tick" else set())
            bad |= {(int(cx), int(cy), t) for t in ticks if isinstance(t, int)}
        elif m["kind"] == "clock":
            bad.add(("clock", m["tick"]))
    if not bad:
        return agents, 0, 0
    first_bad: dict[int, int] = {}
    for gid, cmds in commands_by_key(run).items():
        for _, _, c in cmds:
            if bad & set(c.inputs) or ("clock", _cmd_tick(c, fr)) in bad:
                first_bad[gid] = min(first_bad.get(gid, c.tick), c.tick)
    own, n_cmd, n_st = [], 0, 0
    for m in agents:
        if m["kind"] == "command" and m.get("_deps", frozenset()) & bad:
            n_cmd += 1
        elif m["kind"] == "status" and m["tick"] >= first_bad.get(_last_int(m["key"]) or 0,
                                                                  math.inf):
            n_st += 1
        else:
            own.append(m)
    return own, n_cmd, n_st


def _first_tick(run: Run) -> int:
    """The earliest tick of any clock, pose cell or command in the log (0 when empty)."""
    ticks = [min(run.clocks, default=0)] if run.clocks else []
    ticks += [min((k[2] for k in run.pose_cells), default=0)] if run.pose_cells else []
    ticks += [cmds[0][2].tick for cmds in run.commands_by_guardian.values() if cmds]
    return min(ticks, default=0)


def _done(bar: Any, run: Run, topics: tuple[str, ...], next_part: str) -> None:
    """Count the messages of `topics` as checked; name the part that runs now (and redraw)."""
    bar.update(sum(len(run.samples(t)) for t in topics))
    bar.set_postfix_str(next_part)


def _checks(run: Run, scenario, seed: int | None, mode: str | None, jobs: int, bar: Any
            ) -> tuple[dict, list[dict], dict | None]:
    """Parts 1 to 3: the frames, the agents and (lockstep, with a seed) the world.

    With workers, the frames and the world are checked here while the workers run the agents;
    the world first as if every command re-executed (the world check needs to know those that
    did not, `recomputed`), and again once the agents say some did not. Whatever raises, it is
    the error the parts would raise one after the other (frames, agents, world)."""
    lockstep = mode == "lockstep" and seed is not None
    with AgentChecks(run, scenario, jobs) as pending:
        frames = check_frames(run, scenario, seed, mode)
        guess, failed = None, None
        _done(bar, run, _FRAME_TOPICS, "agents" + (", world" if pending.parallel and lockstep
                                                   else ""))
        if pending.parallel and lockstep:
            try:
                guess = check_world(run, scenario, int(seed), {})
            except Exception as exc:  # raised below, after the agents' error if any
                failed = exc
        agents = pending.results()
    recomputed = {k: v for a in agents for k, v in a["recomputed"].items()}
    if not lockstep:
        _done(bar, run, _AGENT_TOPICS, "done")
        return frames, agents, None
    if pending.parallel and not recomputed:
        _done(bar, run, _AGENT_TOPICS, "done")
        if failed is not None:
            raise failed
        return frames, agents, guess
    _done(bar, run, _AGENT_TOPICS, "world")
    return frames, agents, check_world(run, scenario, int(seed), recomputed)


def verify(log: McapLog, jobs: int = 1, progress: bool | None = False) -> dict[str, Any]:
    """The verification report (see the module docstring); report["ok"] is the verdict.

    jobs: worker processes for the agents; 0 = one per core (up to 4) for a log of more than
    5,000 commands, else 1. progress: a bar on stderr of the messages checked, by part
    (`agent.progress.bar`: None = only on a terminal)."""
    with collector_paused(), progress_bar(None, "verify", "msg", enabled=progress,
                                          leave=False) as bar:
        # the decoded run is ~10^6 objects and verify makes no cycles: no cyclic GC
        return _verify(log, jobs, bar)


def _verify(log: McapLog, jobs: int, bar: Any) -> dict[str, Any]:
    run = Run(log)
    bar.set_postfix_str("decoding")
    run.load(*VERIFIED)  # one pass over the file
    bar.total = sum(len(run.samples(t)) for t in VERIFIED)  # known now: a bar with a percentage
    bar.bar_format = _BAR
    bar.set_postfix_str("frames")
    part = log.metadata.get(PART_METADATA)
    if part is not None and _first_tick(run) > 0:  # a later part of a split recording, alone
        raise LogError(
            f"{log.path} is part {part.get('index', '?')} of a split recording and starts "
            "mid-run: the memory, parameters and world state it starts from are in the parts "
            f"before it; verify the whole run instead: mosquito verify "
            f"{log.path.with_name(part.get('base', log.path.name))}")
    scenario, seed, mode, warnings = _run_facts(run)
    fr = frames_of(run, scenario, mode)
    cores = os.cpu_count() or 1
    if jobs <= 0:
        jobs = min(4, cores) if len(run.samples("cmd")) > 5000 else 1
    jobs = max(1, min(jobs, cores))
    frames, agents, world = _checks(run, scenario, seed, mode, jobs, bar)
    agent_mismatches = [m for a in agents for m in a["mismatches"]]
    report: dict[str, Any] = {
        "path": str(log.path),
        "mode": mode,
        "commands_checked": sum(a["checked"] for a in agents),
        "command_mismatches": 0,
        "commands_unverifiable": sum(a["unverifiable"] for a in agents),
        "agents": sum(1 for a in agents if a["checked"] or a["unverifiable"]),
        "statuses_checked": sum(a["statuses_checked"] for a in agents),
        "status_mismatches": 0,
        "statuses_unverifiable": sum(a["statuses_unverifiable"] for a in agents),
        "poses_checked": frames["poses"],
        "poses_reintegrated": 0,
        "pose_mismatches": 0,
        "clocks_checked": frames["clocks"],
        "clock_mismatches": 0,
        "events_checked": frames["events"],
        "event_mismatches": 0,
        "undecodable_samples": run.undecodable(VERIFIED),
        "warnings": list(warnings),
    }
    world_mismatches: list[dict] = []
    if world is not None:
        world_mismatches = world["mismatches"]
        report["poses_reintegrated"] = world["checked"]
        if world["stopped_at"] is not None:
            report["warnings"].append(
                f"warning: the world is re-integrated up to tick {world['stopped_at']} only: "
                "the log lacks a command the world used there")
    elif mode == "lockstep":
        report["warnings"].append("warning: no seed in the log: the world is not re-integrated")
    else:
        what = "its initial state, " if mode == "realtime" else ""
        report["warnings"].append(f"warning: mode {mode or 'unknown'}: the world is not "
                                  f"re-integrated (only a lockstep run's is); {what}the pose "
                                  "and clock rules, the agents and their statuses are checked "
                                  "(docs/logs.md, Verify)")
    if log.recovered:
        report["warnings"].append("warning: the log was recovered from an unfinished file: "
                                  "what was lost is not checked")
    if fr.gaps:
        report["warnings"].append("warning: the log holds fewer messages than the recorder "
                                  "wrote (a chunk was skipped): what was lost is not checked, "
                                  "nor are the statuses")
    frame_mismatches = frames["mismatches"] + world_mismatches
    own, n_cmd, n_st = _attribute(frame_mismatches, agent_mismatches, run, fr)
    mismatches = frame_mismatches + own
    for m in mismatches:
        m.pop("_deps", None)
    for kind, name in (("command", "command_mismatches"), ("status", "status_mismatches"),
                       ("pose", "pose_mismatches"), ("clock", "clock_mismatches"),
                       ("event", "event_mismatches")):
        report[name] = sum(1 for m in mismatches if m["kind"] == kind)
    report["commands_affected_by_pose_mismatches"] = n_cmd
    report["statuses_affected_by_pose_mismatches"] = n_st
    fields: dict[str, int] = defaultdict(int)
    for m in mismatches:
        fields[f"{m['kind']}.{m['field']}"] += 1
    report["mismatched_fields"] = dict(sorted(fields.items()))
    mismatches.sort(key=lambda m: (m["tick"] if isinstance(m["tick"], int) else 0,
                                   _KINDS[m["kind"]]))
    report["mismatches"] = mismatches[:MAX_REPORTED]
    nothing = report["commands_checked"] + report["poses_checked"] == 0
    report["ok"] = not mismatches and not nothing
    if nothing:
        report["warnings"].append("error: nothing could be checked (no commands or poses)")
    return report


def verify_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito verify`: exit 0 if bit for bit, 1 on a mismatch or if nothing
    could be checked."""
    log = open_log(args.path)
    warn(log.warnings)
    report = verify(log, jobs=args.jobs, progress=wanted(args.progress, json=args.json))
    warn(report["warnings"])
    emit(json.dumps(report, indent=1) if args.json else format_report(report))
    return 0 if report["ok"] else 1

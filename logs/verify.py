"""`mosquito verify`: re-execute a recorded run from the MCAP alone and compare bit for bit.

Without Zenoh, two checks:

1. Agents. Every recorded `Command` names its inputs (provenance): the (cx, cy, tick) of the pose
   cells it was computed from, the (A2) memory before the tick (`known_in`, `target_in`) and the
   live parameters in force (`h_des`, `gains`). `agent.controller.decide` runs again on exactly
   those pose cells (taken from the log) with the scenario of the run metadata; the acceleration
   must be the same float64 bits, and the phase and target the same. The memory chain is checked
   too: the known set a decision leaves must be the next tick's `known_in`.
2. World (lockstep runs). `simulator.model.WorldModel(scenario, seed)` is stepped with the
   recorded commands the world used (those of tick k from the guardians its clock of tick k
   waits for, minus any declared lost during tick k); the positions and velocities of every
   recorded pose cell must be the same bytes.

A real-time run is checked for 1 only: there the world used the latest command it had, which
the log records only by arrival time. Nothing here reads a clock or a network.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
from collections import defaultdict
from typing import Any

import numpy as np

from agent.errors import LogError
from agent.messages import Command, PoseCell
from logs.console import emit, warn
from logs.metadata import version_warnings
from logs.reader import McapLog, open_log
from logs.run import Run, Sample

MAX_REPORTED = 20
#: the wire topics verify decodes
VERIFIED = ("pose", "clock", "cmd", "event")


def cell_bodies(run: Run) -> dict[tuple[int, int, int], Any]:
    """The recorded pose cells as `agent.controller.Bodies`, converted once (a cell feeds ~9
    agents)."""
    from agent.controller import Bodies

    return {k: Bodies.merge([s.msg]) for k, s in run.pose_cells.items()}


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _mismatch(kind: str, key: str, tick: int, fld: str, recorded: Any, recomputed: Any,
              inputs: tuple = ()) -> dict:
    out = {"kind": kind, "key": key, "tick": tick, "field": fld, "recorded": recorded,
           "recomputed": recomputed}
    if inputs:
        out["inputs"] = [list(i) for i in inputs]
    return out


class _Params:
    """LawParams per (h_des, gains) of the commands, built once each (`agent.live`)."""

    def __init__(self, scenario) -> None:
        self.scenario, self.cache = scenario, {}

    def get(self, cmd: Command):
        from agent.live import law_params_for

        key = (cmd.h_des, tuple(sorted(cmd.gains.items())))
        if key not in self.cache:
            self.cache[key] = law_params_for(self.scenario, cmd.h_des, cmd.gains)
        return self.cache[key]


def check_agent(gid: int, cmds: list[Sample], run: Run, bodies: dict, scenario
                ) -> dict[str, Any]:
    """Re-decide every command of guardian `gid` (`bodies`: `cell_bodies(run)`); counts,
    mismatches and, for each mismatched command, the acceleration decide gives (the world check
    may need it)."""
    from agent.controller import MemoryState, decide

    params = _Params(scenario)
    checked, unverifiable, mismatches, recomputed = 0, 0, [], {}
    prev: tuple[int, frozenset[int], tuple] | None = None  # (tick, known after it, inputs)
    for key, _, cmd in cmds:
        cells, missing = [], False
        for cx, cy, tick in cmd.inputs:
            hit = bodies.get((cx, cy, tick))
            if hit is not None:
                cells.append(hit)
            elif (clock := run.clocks.get(tick)) is None or (cx, cy) in clock.cells:
                missing = True  # a named input the log does not hold
        if missing:
            unverifiable += 1
            prev = None
            continue
        inputs = tuple(cmd.inputs)
        known_in = frozenset(cmd.known_in)
        if prev is not None and prev[0] == cmd.tick - 1 and prev[1] != known_in:
            mismatches.append(_mismatch("command", key, cmd.tick, "known_in",
                                        sorted(known_in), sorted(prev[1]), prev[2]))
        d = decide(gid, _merge(cells), MemoryState(known_in, cmd.target_in), scenario,
                   params.get(cmd))
        checked += 1
        ax, ay = float(d.acc[0]), float(d.acc[1])
        if _bits(ax) != _bits(cmd.acc[0]) or _bits(ay) != _bits(cmd.acc[1]):
            mismatches.append(_mismatch("command", key, cmd.tick, "acc", list(cmd.acc),
                                        [ax, ay], inputs))
            recomputed[(gid, cmd.tick)] = (ax, ay)
        if int(d.phase) != cmd.phase:
            mismatches.append(_mismatch("command", key, cmd.tick, "phase", cmd.phase,
                                        int(d.phase), inputs))
        if d.state.target != cmd.target:
            mismatches.append(_mismatch("command", key, cmd.tick, "target", cmd.target,
                                        d.state.target, inputs))
        prev = (cmd.tick, d.state.known, inputs)
    return {"checked": checked, "unverifiable": unverifiable, "mismatches": mismatches,
            "recomputed": recomputed}


def _merge(parts: list):
    """`Bodies.merge` of the cells, from their converted arrays (the same values, in order)."""
    if len(parts) == 1:
        return parts[0]
    from agent.controller import Bodies

    if not parts:
        return Bodies.merge([])
    return Bodies(np.concatenate([b.ids for b in parts]), np.concatenate([b.kinds for b in parts]),
                  np.concatenate([b.pos for b in parts]), np.concatenate([b.vel for b in parts]))


def _compare_cells(model, recorded: list[tuple[str, PoseCell]], k: int,
                   held: dict | None = None) -> list[dict]:
    cells = model.cells()
    if held:  # bodies a freeze fault held (agent.faults): published at their held pose
        from agent.faults import freeze_cells

        cells = freeze_cells(cells, held, model.scenario.cell_size)
    mine = {c.cell: c for c in cells}
    out = []
    for key, pc in recorded:
        new = mine.get(pc.cell)
        if new is None or new.ids != pc.ids:
            out.append(_mismatch("pose", key, k, "ids", list(pc.ids),
                                 None if new is None else list(new.ids)))
            continue
        if new.pos != pc.pos:
            out.append(_mismatch("pose", key, k, "pos", pc.positions.tolist(),
                                 new.positions.tolist()))
        if new.vel != pc.vel:
            out.append(_mismatch("pose", key, k, "vel", pc.velocities.tolist(),
                                 new.velocities.tolist()))
    return out


def check_world(run: Run, scenario, seed: int,
                recomputed: dict[tuple[int, int], tuple[float, float]] | None = None
                ) -> dict[str, Any]:
    """Re-integrate the world from the recorded commands; compare every recorded pose cell.

    Where a recorded command did not re-execute (`recomputed`: (gid, tick) -> the acceleration
    decide gives), the world may have used either value (a damaged log, or an agent that is not
    deterministic): both branches are integrated until the recorded poses tell them apart, and
    the one that reproduces them is kept. A single bad sample is then reported once, not as
    every pose after it.
    """
    import copy

    from agent.perception import Phase
    from simulator.model import WorldModel

    recomputed = recomputed or {}
    by_tick: dict[int, dict[int, Command]] = defaultdict(dict)
    for cmds in run.commands_by_guardian.values():
        for _, _, c in cmds:
            by_tick[c.tick].setdefault(c.id, c)  # the first one the world heard
    lost_at: dict[int, set[int]] = defaultdict(set)
    for ev in run.events:
        if ev.kind == "agent_lost" and isinstance(ev.data.get("guardian"), int):
            lost_at[ev.tick].add(ev.data["guardian"])
    recorded: dict[int, list[tuple[str, PoseCell]]] = defaultdict(list)
    for (_, _, tick), (key, _, pc) in run.pose_cells.items():
        if pc.src == "world":
            recorded[tick].append((key, pc))
    last = max(recorded, default=-1)
    checked, mismatches = 0, []
    models = [WorldModel(scenario, seed)]
    freezes = [(e.data.get("start_tick"), e.data.get("end_tick"), set(e.data.get("bodies", [])))
               for e in run.events if e.kind == "fault" and e.data.get("fault") == "freeze"
               and e.data.get("phase") == "start"]
    held: dict = {}
    for k in range(last + 1):
        cells = recorded.get(k, [])
        checked += len(cells)
        if freezes:
            from agent.faults import held_poses

            frozen = {b for a, z, bodies in freezes if a <= k < z for b in bodies}
            held = {b: v for b, v in held.items() if b in frozen}
            if frozen - held.keys():
                held.update(held_poses(models[0].cells(), frozen - held.keys()))
        results = [_compare_cells(m, cells, k, held) for m in models]
        good = [m for m, r in zip(models, results, strict=True) if not r]
        if good:
            models = good
        else:
            mismatches += results[0]
            models = models[:1]
        if k == last:
            break
        clock = run.clocks.get(k)
        live = set(clock.live) if clock is not None else set(range(models[0].n))
        used = {i: c for i, c in by_tick.get(k, {}).items() if i in live - lost_at[k]}
        pursuit = {i: c.target for i, c in used.items() if c.phase == Phase.PURSUIT}
        acc = {i: c.acc for i, c in used.items()}
        alt = {i: recomputed[(i, k)] for i in used if (i, k) in recomputed}
        branches = []
        for m in models:
            if alt and len(models) + len(branches) < 4:
                other = copy.deepcopy(m)
                other.step({**acc, **alt}, pursuit)
                branches.append(other)
            m.step(acc, pursuit)
        models += branches
    return {"checked": checked, "mismatches": mismatches}


# ---- the whole check ------------------------------------------------------------------------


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


_STATE: dict[str, Any] = {}


def _agent_job(gids: list[int]) -> list[tuple[int, dict]]:
    run, bodies, scenario = _STATE["run"], _STATE["bodies"], _STATE["scenario"]
    return [(g, check_agent(g, run.commands_by_guardian[g], run, bodies, scenario))
            for g in gids]


def _check_agents(run: Run, scenario, jobs: int) -> list[dict]:
    cmds = run.commands_by_guardian
    gids = sorted(cmds)
    bodies = cell_bodies(run)
    if jobs <= 1 or len(gids) < 2:
        return [check_agent(g, cmds[g], run, bodies, scenario) for g in gids]
    import multiprocessing as mp

    _STATE.update(run=run, bodies=bodies, scenario=scenario)  # inherited by the forked workers
    try:
        with mp.get_context("fork").Pool(jobs) as pool:
            parts = pool.map(_agent_job, [gids[i::jobs] for i in range(jobs)])
    finally:
        _STATE.clear()
    by_gid = dict(r for part in parts for r in part)
    return [by_gid[g] for g in gids]


def verify(log: McapLog, jobs: int = 1) -> dict[str, Any]:
    """The verification report (see the module docstring); report["ok"] is the verdict.

    jobs: worker processes for the agents; 0 = one per core (up to 4) for a log of more than
    5,000 commands, else 1."""
    run = Run(log)
    run.load(*VERIFIED)  # one pass over the file
    scenario, seed, mode, warnings = _run_facts(run)
    cores = os.cpu_count() or 1
    if jobs <= 0:
        jobs = min(4, cores) if len(run.samples("cmd")) > 5000 else 1
    jobs = max(1, min(jobs, cores))
    agents = _check_agents(run, scenario, jobs)
    cmd_mismatches = [m for a in agents for m in a["mismatches"]]
    recomputed = {k: v for a in agents for k, v in a["recomputed"].items()}
    report: dict[str, Any] = {
        "path": str(log.path),
        "mode": mode,
        "commands_checked": sum(a["checked"] for a in agents),
        "command_mismatches": len(cmd_mismatches),
        "commands_unverifiable": sum(a["unverifiable"] for a in agents),
        "agents": len(agents),
        "poses_checked": 0,
        "pose_mismatches": 0,
        "undecodable_samples": run.undecodable(VERIFIED),
        "warnings": list(warnings),
    }
    pose_mismatches: list[dict] = []
    if mode == "lockstep" and seed is not None:
        world = check_world(run, scenario, int(seed), recomputed)
        report["poses_checked"] = world["checked"]
        pose_mismatches = world["mismatches"]
    elif mode == "lockstep":
        report["warnings"].append("warning: no seed in the log: the world is not re-integrated")
    else:
        report["warnings"].append(f"warning: mode {mode or 'unknown'}: only the agents are "
                                  "re-executed (the world is checked in lockstep runs)")
    if log.recovered:
        report["warnings"].append("warning: the log was recovered from an unfinished file: "
                                  "what was lost is not checked")
    # a command computed from a pose that does not re-integrate is that pose's consequence
    bad_inputs = {(*_cell_of_key(m["key"]), m["tick"]) for m in pose_mismatches}
    own = [m for m in cmd_mismatches if not bad_inputs & {tuple(i) for i in m.get("inputs", ())}]
    report["command_mismatches"] = len(own)
    report["pose_mismatches"] = len(pose_mismatches)
    report["commands_affected_by_pose_mismatches"] = len(cmd_mismatches) - len(own)
    mismatches = pose_mismatches + own
    report["mismatches"] = mismatches[:MAX_REPORTED]
    nothing = report["commands_checked"] + report["poses_checked"] == 0
    report["ok"] = not mismatches and not nothing
    if nothing:
        report["warnings"].append("error: nothing could be checked (no commands or poses)")
    return report


def _cell_of_key(key: str) -> tuple[int, int]:
    cx, cy = key.rsplit("/", 2)[-2:]
    return int(cx), int(cy)


def format_report(r: dict[str, Any]) -> str:
    lines = [f"verify {r['path']} ({r['mode'] or 'unknown mode'}, {r['agents']} agents)",
             f"  commands: {r['commands_checked']} re-executed, {r['command_mismatches']} "
             f"mismatches, {r['commands_unverifiable']} with inputs missing from the log",
             f"  poses:    {r['poses_checked']} re-integrated, {r['pose_mismatches']} mismatches"]
    if r.get("commands_affected_by_pose_mismatches"):
        lines.append(f"  ({r['commands_affected_by_pose_mismatches']} command mismatches follow "
                     "from those poses: computed from them)")
    for m in r["mismatches"]:
        lines.append(f"  MISMATCH {m['kind']} {m['key']} tick {m['tick']} {m['field']}: "
                     f"recorded {_short(m['recorded'])} recomputed {_short(m['recomputed'])}")
    lines.append("OK: bit for bit" if r["ok"] else "FAILED")
    return "\n".join(lines)


def _short(x: Any) -> str:
    if isinstance(x, float):
        return repr(x) if math.isfinite(x) else str(x)
    text = repr(x)
    return text if len(text) <= 120 else text[:117] + "..."


def verify_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito verify`: exit 0 if bit for bit, 1 on a mismatch or if nothing
    could be checked."""
    log = open_log(args.path)
    warn(log.warnings)
    report = verify(log, jobs=args.jobs)
    warn(report["warnings"])
    emit(json.dumps(report, indent=1) if args.json else format_report(report))
    return 0 if report["ok"] else 1

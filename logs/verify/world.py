"""Part 3 of `logs.verify` (lockstep): the world re-integrated from the recorded commands.

`check_world` steps `simulator.model.WorldModel(scenario, seed)` with the commands the world
used and compares every pose cell, every clock's cells and every ground-truth event; where a
command did not re-execute, both branches are followed until the recorded poses tell them apart.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from agent.faults import FaultPlan, freeze_cells, held_poses
from agent.messages import Command, PoseCell
from agent.perception import Phase
from logs.run import Run
from logs.verify.agents import _cmd_tick
from logs.verify.index import Frames, _live_sets, commands_by_key, frames_of
from logs.verify.report import _compare_event, _json_safe, _mismatch, _same

#: events `simulator.model.WorldModel.step` (and its initial state) produce
MODEL_EVENTS = ("encounter", "pursuit_start", "escape", "capture")


def _world_cells(model, plan: FaultPlan, held: dict) -> list[PoseCell]:
    """The cells the world publishes for the model's state (`World._cells`): the truth, with
    frozen bodies at their held pose (`held` is updated as the world updates its own)."""
    cells = model.cells()
    if not plan:
        return cells
    frozen = plan.frozen(model.tick)
    for b in [b for b in held if b not in frozen]:
        del held[b]
    new = {b for b in frozen if b not in held}
    if new:
        held.update(held_poses(cells, new))
    return freeze_cells(cells, held, model.scenario.cell_size)


def _compare_cells(cells: list[PoseCell], recorded: list, k: int, fr: Frames,
                   complete: bool) -> list[dict]:
    """Recorded pose cells of tick k (key, key cell, message) against the world's; `complete`:
    the log holds the whole tick (a cell the world published and the log lacks is reported)."""
    mine = {c.cell: c for c in cells}
    out = []
    seen = set()
    for key, cell, pc in recorded:
        new = mine.get(cell)
        seen.add(cell)
        if new is None or new.ids != pc.ids:
            out.append(_mismatch("pose", key, k, "ids", list(pc.ids),
                                 None if new is None else list(new.ids)))
            continue
        if new.kinds != pc.kinds:
            out.append(_mismatch("pose", key, k, "kinds", list(pc.kinds), list(new.kinds)))
        if new.pos != pc.pos:
            out.append(_mismatch("pose", key, k, "pos", pc.positions.tolist(),
                                 new.positions.tolist()))
        if new.vel != pc.vel:
            out.append(_mismatch("pose", key, k, "vel", pc.velocities.tolist(),
                                 new.velocities.tolist()))
        if new.valid != pc.valid:
            out.append(_mismatch("pose", key, k, "valid", list(pc.valid), list(new.valid)))
    if complete:
        for cell in sorted(set(mine) - seen):
            out.append(_mismatch("pose", fr.pose_key(cell), k, "missing", None, list(cell)))
    return out


def _world_commands(run: Run, fr: Frames) -> dict[int, dict[int, Command]]:
    """tick -> guardian -> the command the world used: the first one heard for the tick, from
    the guardian its key names (the world drops a command whose id is not its key's)."""
    by_tick: dict[int, dict[int, Command]] = defaultdict(dict)
    for gid, cmds in commands_by_key(run).items():
        for _, _, c in cmds:
            by_tick[_cmd_tick(c, fr)].setdefault(gid, c)
    return by_tick


def _recorded_events(run: Run) -> dict[str, list[tuple[str, Any]]]:
    out: dict[str, list] = defaultdict(list)
    for key, _, e in run.samples("event"):
        kind = key.rsplit("/", 1)[1]
        if kind in MODEL_EVENTS or kind in ("closest_approach", "run_end"):
            out[kind].append((key, e))
    return out


def _events_agree(model, since: int, recorded: dict) -> bool:
    """Whether the model's events from index `since` on are the recorded ones at their places
    (to choose between branches of the world check)."""
    count: dict[str, int] = defaultdict(int)
    for e in model.events[:since]:
        count[e.kind] += 1
    for e in model.events[since:]:
        i = count[e.kind]
        count[e.kind] += 1
        rec = recorded.get(e.kind, [])
        if i >= len(rec):
            return False
        r = rec[i][1]
        if r.tick != e.tick or not _same(r.t, e.t) or not _same(r.data, e.data):
            return False
    return True


def check_world(run: Run, scenario, seed: int,
                recomputed: dict[tuple[int, int], tuple] | None = None) -> dict[str, Any]:
    """Re-integrate the world from the recorded commands; compare every recorded pose cell,
    every clock's cells and the ground-truth events.

    Where a recorded command did not re-execute (`recomputed`: (gid, tick) -> (acc, phase,
    target) as decide gives them, or just acc), the world may have used either (a damaged log,
    or an agent that is not deterministic): both branches are integrated until the recorded
    poses (or events) tell them apart, and the one that reproduces them is kept. A single bad
    sample is then reported once, not as every pose after it.
    """
    import copy

    from simulator.model import WorldModel

    fr = frames_of(run, scenario, "lockstep")
    recomputed = recomputed or {}
    by_tick = _world_commands(run, fr)
    recorded: dict[int, list] = defaultdict(list)
    for key, cell, k, pc in fr.poses:
        recorded[k].append((key, cell, pc))
    last = max(recorded, default=-1)
    live_at, lost_at = _live_sets(run, fr, scenario.swarm.n, last)
    events = _recorded_events(run)
    end = events["run_end"][-1][1].data if events.get("run_end") else {}
    final = end.get("ticks") == last + 1 or (end.get("ticks") != last
                                             and last + 1 == scenario.ticks)
    checked, mismatches = 0, []
    stopped = None
    models = [WorldModel(scenario, seed)]
    helds: list[dict] = [{}]
    for k in range(last + 1):
        cells = recorded.get(k, [])
        checked += len(cells)
        complete = (k < last or final) and not fr.gaps
        published = [_world_cells(m, fr.faults, h) for m, h in zip(models, helds, strict=True)]
        results = [_compare_cells(p, cells, k, fr, complete) for p in published]
        good = [i for i, r in enumerate(results) if not r] or [0]
        if len(good) < len(models):
            models, helds = [models[i] for i in good], [helds[i] for i in good]
            published = [published[i] for i in good]
        mismatches += results[good[0]]
        clock = fr.clock_at.get(k)
        if clock is not None:
            occupied = tuple(sorted(c.cell for c in published[0]))
            if clock.cells != occupied:
                key = next(key for key, kk, c in fr.clocks if kk == k and c is clock)
                mismatches.append(_mismatch("clock", key, k, "cells", _json_safe(clock.cells),
                                            _json_safe(occupied)))
        if k == last and not final:
            break
        live = live_at.get(k, frozenset()) - lost_at.get(k, set())
        used = {i: c for i, c in by_tick.get(k, {}).items() if i in live}
        if live - used.keys():  # the world waited for a command the log does not hold
            if not fr.gaps:
                mismatches += [_mismatch("command", f"mosquito/{fr.swarm}/cmd/{i}", k,
                                         "missing", None, i) for i in sorted(live - used.keys())]
            stopped = k
            break
        acc = {i: c.acc for i, c in used.items()}
        pursuit = {i: c.target for i, c in used.items() if c.phase == Phase.PURSUIT}
        alt = {i: recomputed[(i, k)] for i in used if (i, k) in recomputed}
        branches, held_b = [], []
        since = [len(m.events) for m in models]
        for m, h in zip(list(models), list(helds), strict=True):
            if alt and len(models) + len(branches) < 4:
                other = copy.deepcopy(m)
                a_acc, a_pursuit = dict(acc), dict(pursuit)
                for i, r in alt.items():
                    a_acc[i] = r[0] if len(r) == 3 else r
                    if len(r) == 3:
                        a_pursuit.pop(i, None)
                        if r[1] == Phase.PURSUIT:
                            a_pursuit[i] = r[2]
                other.step(a_acc, a_pursuit)
                branches.append(other)
                held_b.append(dict(h))
                since.append(len(m.events))
            m.step(acc, pursuit)
        models += branches
        helds += held_b
        if len(models) > 1:
            keep = [i for i, m in enumerate(models) if _events_agree(m, since[i], events)]
            if keep and len(keep) < len(models):
                models, helds = [models[i] for i in keep], [helds[i] for i in keep]
    if stopped is not None:  # the ground truth after it is not recomputed
        return {"checked": checked, "mismatches": mismatches, "stopped_at": stopped}
    ev = _compare_model_events(run, fr, models[0], events, final, seed)
    return {"checked": checked, "mismatches": mismatches + ev["mismatches"], "stopped_at": None}


def _compare_model_events(run: Run, fr: Frames, model, events: dict, final: bool,
                          seed: int) -> dict:
    """The world's ground truth against the model's: encounter, pursuit_start, escape and
    capture in order per kind, then closest_approach and the run_end summary (what of it does
    not depend on timing)."""
    out: list[dict] = []
    checked = 0
    mine: dict[str, list] = defaultdict(list)
    for e in model.events:
        mine[e.kind].append(e)
    for kind in MODEL_EVENTS:
        rec, new = events.get(kind, []), mine.get(kind, [])
        for (key, r), e in zip(rec, new, strict=False):
            checked += 1
            _compare_event(out, key, r, e.tick, e.t, e.data)
        for key, r in rec[len(new):]:
            checked += 1
            out.append(_mismatch("event", key, r.tick, "kind", r.kind, None))
        if len(new) > len(rec) and not run.log.recovered and not fr.gaps:
            for e in new[len(rec):]:
                out.append(_mismatch("event", f"mosquito/{fr.swarm}/event/{kind}", e.tick,
                                     "missing", None, _json_safe(e.data)))
    if final:
        for key, r in events.get("closest_approach", []):
            checked += 1
            ca = model.closest_approach()
            _compare_event(out, key, r, ca.tick, ca.t, ca.data)
    for key, r in events.get("run_end", []):
        checked += 1
        want = model.summary()
        rest = _run_end_rest(run, fr, "lockstep", seed)
        want.update({k: v for k, v in rest.items() if k in r.data})
        _compare_event(out, key, r, model.tick, model.t, want, strict=False)
    return {"mismatches": out, "checked": checked}


def _run_end_rest(run: Run, fr: Frames, mode: str | None, seed) -> dict[str, Any]:
    """What of the run_end summary follows from the run's facts and its loss events."""
    lost = {e.data.get("guardian") for e in run.events if e.kind == "agent_lost"
            and e.src == "world"}
    back = {e.data.get("guardian") for e in run.events if e.kind == "agent_rejoined"
            and e.src == "world"}
    return {"mode": mode, "seed": seed, "agents": fr.scenario.swarm.n,
            "agents_lost": sorted(g for g in lost if isinstance(g, int)),
            "agents_rejoined": sorted(g for g in back if isinstance(g, int))}

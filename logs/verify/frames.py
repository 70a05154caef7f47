"""Part 1 of `logs.verify` (every mode): pose cells and clocks against the pose source's rules.

Key, source, tick and time, occupied cells, the live set, the bodies inside their cells, a
real-time run's initial state, and the world's events that follow from the scenario alone
(run_start, the fault schedule, the times of losses and rejoins).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from agent.cells import Cell, cells_of
from agent.messages import INTRUDER_ID, PoseCell
from logs.run import Run
from logs.verify.index import Frames, _live_sets, frames_of
from logs.verify.report import _compare_event, _feq, _json_safe, _mismatch
from logs.verify.world import _compare_cells, _run_end_rest, _world_cells

#: events the world publishes (`simulator.world`)
WORLD_EVENTS = ("run_start", "encounter", "pursuit_start", "escape", "capture", "agent_lost",
                "agent_rejoined", "fault", "closest_approach", "run_end")


def check_frames(run: Run, scenario, seed: int | None, mode: str | None) -> dict[str, Any]:
    """Pose cells and clocks against the pose source (every mode), and the world's events
    that follow from the scenario alone (run_start, faults, the times of losses)."""
    fr = frames_of(run, scenario, mode)
    out: list[dict] = []
    last = max((k for _, _, k, _ in fr.poses), default=-1)
    last = max(last, max((k for _, k, _ in fr.clocks), default=-1))
    lockstep = mode == "lockstep" and seed is not None
    model, kinds = None, None
    if fr.world and not lockstep and seed is not None:  # its initial state, its bodies' kinds
        from simulator.model import WorldModel

        model = WorldModel(scenario, int(seed))
        kinds = dict(zip(model.ids.tolist(), model.kinds.tolist(), strict=True))
    for key, cell, k, pc in fr.poses:
        if pc.cell != cell:
            out.append(_mismatch("pose", key, k, "cell", list(pc.cell), list(cell)))
        if fr.src is not None and pc.src != fr.src:
            out.append(_mismatch("pose", key, k, "src", pc.src, fr.src))
        _tick_and_time(out, "pose", key, k, pc.tick, pc.t, fr)
        if not lockstep:
            _pose_rules(out, key, cell, k, pc, fr, kinds)
    prev = None
    live_at, _ = _live_sets(run, fr, scenario.swarm.n, last) if fr.world else ({}, {})
    by_tick = defaultdict(set)
    for _, cell, k, _pc in fr.poses:
        by_tick[k].add(cell)
    for key, k, c in fr.clocks:
        if fr.src is not None and c.src != fr.src:
            out.append(_mismatch("clock", key, k, "src", c.src, fr.src))
        _tick_and_time(out, "clock", key, k, c.tick, c.t, fr)
        if prev is not None and k <= prev and fr.world:
            out.append(_mismatch("clock", key, k, "tick", c.tick, f"after {prev}"))
        prev = k if prev is None else max(prev, k)
        if not lockstep and not fr.gaps:  # lockstep: against the re-integrated world
            cells = tuple(sorted(by_tick.get(k, ())))
            if c.cells != cells:
                out.append(_mismatch("clock", key, k, "cells", _json_safe(c.cells),
                                     _json_safe(cells)))
        if fr.world:
            live = tuple(sorted(live_at.get(k, ())))
            if c.live != live:
                out.append(_mismatch("clock", key, k, "live", list(c.live), list(live)))
        elif fr.src == "gs":
            live = {i for cl in by_tick.get(k, ()) for i, ok in _flags(fr, cl, k)
                    if ok and i < INTRUDER_ID}
            if sorted(c.live) != sorted(live):
                out.append(_mismatch("clock", key, k, "live", list(c.live), sorted(live)))
    if model is not None:
        out += _initial_state(fr, model)
    events = _check_source_events(run, fr, scenario, seed, mode, last)
    return {"mismatches": out + events["mismatches"], "poses": len(fr.poses),
            "clocks": len(fr.clocks), "events": events["checked"]}


def _flags(fr: Frames, cell: Cell, k: int):
    pc = fr.cell_at[(cell[0], cell[1], k)]
    return zip(pc.ids, pc.valid or (True,) * len(pc.ids), strict=True)


def _tick_and_time(out: list, kind: str, key: str, k: int, tick: int, t: float,
                   fr: Frames) -> None:
    """A sample's tick and time against each other: the tick it belongs to is k."""
    if k != tick:
        out.append(_mismatch(kind, key, k, "tick", tick, k))
        return
    want = fr.time(k)
    if want is not None and not _feq(want, t):
        out.append(_mismatch(kind, key, k, "t", t, want))


def _pose_rules(out: list, key: str, cell: Cell, k: int, pc: PoseCell, fr: Frames,
                kinds: dict | None) -> None:
    """What a pose cell must be without re-integrating the world: its bodies inside it and
    sorted by id; from the world, the kinds `WorldModel` gives its bodies and no valid flags."""
    if pc.ids and not (cells_of(pc.positions, fr.scenario.cell_size) == cell).all():
        out.append(_mismatch("pose", key, k, "pos", pc.positions.tolist(), f"inside {cell}"))
    if list(pc.ids) != sorted(pc.ids):
        out.append(_mismatch("pose", key, k, "ids", list(pc.ids), sorted(pc.ids)))
    if fr.world:
        if kinds is not None and all(i in kinds for i in pc.ids):  # else: an ids mismatch
            want = tuple(kinds[i] for i in pc.ids)
            if pc.kinds != want:
                out.append(_mismatch("pose", key, k, "kinds", list(pc.kinds), list(want)))
        if pc.valid:
            out.append(_mismatch("pose", key, k, "valid", list(pc.valid), []))


def _initial_state(fr: Frames, model) -> list[dict]:
    """A real-time run's tick 0 is `WorldModel(scenario, seed)`'s initial state (`model`), and
    every later tick shows each of its bodies exactly once."""
    recorded = [(key, cell, pc) for key, cell, k, pc in fr.poses if k == 0]
    out = []
    if recorded:
        out = _compare_cells(_world_cells(model, fr.faults, {}), recorded, 0, fr,
                             complete=True)
    bodies = set(model.ids.tolist())
    seen: dict[int, set] = defaultdict(set)
    bad_ticks = set()
    for key, _, k, pc in fr.poses:
        ids = [i for i in pc.ids if i not in bodies or i in seen[k]]
        seen[k].update(pc.ids)
        if ids and k:
            bad_ticks.add(k)
            out.append(_mismatch("pose", key, k, "ids", list(pc.ids), f"not again {ids}"))
    last = max(seen, default=-1)
    for key, k, _c in fr.clocks:
        gone = bodies - seen.get(k, set())
        if gone and 0 < k < last and k not in bad_ticks and not fr.gaps:
            out.append(_mismatch("pose", key, k, "missing", None, sorted(gone)))
    return out


def _check_source_events(run: Run, fr: Frames, scenario, seed, mode, last: int) -> dict:
    """Kinds against keys; from the world: its source, run_start, the fault events of the
    schedule, and the times of losses and rejoins."""
    out: list[dict] = []
    checked = 0
    faults = []
    for key, _, e in run.samples("event"):
        checked += 1
        kind = key.rsplit("/", 1)[1]
        if e.kind != kind:
            out.append(_mismatch("event", key, e.tick, "kind", e.kind, kind))
        if not fr.world or kind not in WORLD_EVENTS:
            continue
        if e.src != "world":
            out.append(_mismatch("event", key, e.tick, "src", e.src, "world"))
        if kind in ("agent_lost", "agent_rejoined") or (
                kind in ("closest_approach", "run_end") and mode != "lockstep"):
            k = fr.corrected(e.tick, e.t)
            _tick_and_time(out, "event", key, k, e.tick, e.t, fr)
            if kind == "run_end":  # what of the summary the world check would recompute
                want = {"ticks": k, "sim_time_s": fr.time(k), "gamma": scenario.gamma,
                        "alpha": scenario.alpha, **_run_end_rest(run, fr, mode, seed)}
                _compare_event(out, key, e, e.tick, e.t, want, strict=False)
        elif kind == "run_start":
            want = {"agents": scenario.swarm.n, "seed": seed, "ticks": scenario.ticks,
                    "realtime": mode == "realtime"}
            _compare_event(out, key, e, 0, fr.time(0), want, strict=False)
        elif kind == "fault":
            faults.append((key, e))
    if fr.world:
        due = [(k, d) for k in range(last + 1) for d in fr.faults.events_at(k)]
        for (key, e), (k, d) in zip(faults, due, strict=False):
            _compare_event(out, key, e, k, fr.time(k), d)
        for key, e in faults[len(due):]:
            out.append(_mismatch("event", key, e.tick, "kind", e.kind, None))
        if len(due) > len(faults) and not run.log.recovered and not fr.gaps:
            for k, d in due[len(faults):]:
                out.append(_mismatch("event", f"mosquito/{fr.swarm}/event/fault", k, "missing",
                                     None, d))
    return {"mismatches": out, "checked": checked}

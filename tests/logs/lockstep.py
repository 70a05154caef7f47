"""An in-process lockstep run written straight to an MCAP, without Zenoh (for fast log tests).

It plays the world (`simulator.model.WorldModel`) and N agents (`agent.controller.decide` on the
cells around each agent, as agent/node.py picks them) tick by tick and pushes the very messages
the processes publish into a `logs.recorder.Recorder`: pose cells, clock, commands, statuses,
events. The multi-process tests record the real thing; this makes verify/analyze/plot tests
cheap and lets a test write a log with a chosen defect.
"""

from __future__ import annotations

from pathlib import Path

from agent.cells import cells_for_disk
from agent.config import Scenario
from agent.controller import Bodies, MemoryState, decide
from agent.keys import Keys
from agent.live import law_params_for
from agent.messages import Clock, Command, Event, Status, encode
from agent.perception import Phase
from logs.recorder import Recorder


def simulate_log(path: Path, scenario: Scenario, seed: int, swarm: str, ticks: int | None = None,
                 chunk_size: int = 1 << 20) -> dict:
    """Write a lockstep run of `ticks` ticks (default: the scenario's); return its summary."""
    from simulator.model import TruthEvent, WorldModel

    keys = Keys(swarm)
    n = scenario.swarm.n
    ticks = scenario.ticks if ticks is None else ticks
    meta = {"scenario": scenario.to_dict(), "seed": seed, "mode": "lockstep", "agents": n}
    rec = Recorder(path, swarm, meta, chunk_size=chunk_size)
    t_ns = [1_700_000_000_000_000_000]

    def put(key: str, msg) -> None:
        t_ns[0] += 100_000
        rec.push(key, encode(msg), t_ns[0])

    def event(ev: TruthEvent) -> None:
        put(keys.event(ev.kind), Event(kind=ev.kind, tick=ev.tick, t=ev.t, src="world",
                                            data=ev.data, stamp=t_ns[0]))

    model = WorldModel(scenario, seed)
    law = law_params_for(scenario, scenario.gains.h_des, {})
    memory = {g: MemoryState() for g in range(n)}
    event(TruthEvent("run_start", 0, 0.0, {"agents": n, "seed": seed, "ticks": ticks,
                                            "realtime": False}))
    for ev in model.events:
        event(ev)
    for k in range(ticks):
        cells = {c.cell: c for c in model.cells()}
        for cell, pc in cells.items():
            put(keys.pose(*cell), pc)
        put(keys.clock(), Clock(src="world", tick=k, t=model.t, cells=tuple(sorted(cells)),
                                     live=tuple(range(n)), stamp=t_ns[0]))
        cmds = {}
        for g in range(n):
            own = next(pc for pc in cells.values() if g in pc.ids)
            pos = own.positions[own.ids.index(g)]
            needed = (set(cells_for_disk(pos, scenario.sense_range, scenario.cell_size))
                      & set(cells)) | {own.cell}
            used = [cells[c] for c in sorted(needed)]
            before = memory[g]
            d = decide(g, Bodies.merge(used), before, scenario, law)
            cmds[g] = Command(
                id=g, tick=k, t=model.t, acc=(float(d.acc[0]), float(d.acc[1])),
                phase=int(d.phase), target=d.state.target,
                inputs=tuple((pc.cell[0], pc.cell[1], pc.tick) for pc in used),
                known_in=tuple(sorted(before.known)), target_in=before.target, param_seq=0,
                h_des=scenario.gains.h_des, stamp=t_ns[0])
            put(keys.cmd(g), cmds[g])
            if d.phase != Phase.SWARMING and before.target is None or k % 25 == 0:
                put(keys.status(g), Status(id=g, tick=k, phase=int(d.phase),
                                                target=d.state.target, cells=tuple(sorted(needed)),
                                                counters={"received": k, "dropped": 0},
                                                stamp=t_ns[0]))
            memory[g] = d.state
        pursuit = {i: c.target for i, c in cmds.items() if c.phase == Phase.PURSUIT}
        for ev in model.step({i: c.acc for i, c in cmds.items()}, pursuit):
            event(ev)
    event(model.closest_approach())
    summary = model.summary()
    summary.update({"mode": "lockstep", "seed": seed, "agents": n})
    event(TruthEvent("run_end", model.tick, model.t, summary))
    rec.close("simulated")
    return summary

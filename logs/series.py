"""Time series of a recorded run, from its MCAP: what `analyze` and `plot` compute with. Pure.

`load_series(log)` decodes the pose cells (one row per tick or mocap frame, one column per body),
the commands (phase, target and h_des per guardian per tick), the statuses and the events. Bodies
missing from a tick are NaN. Speeds are split as in Fig. 8b: radial v_r = (r . v) / |r| and
tangential v_t = (r x v) / |r| [m/s], r and v relative to the protected point O (the origin).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent import wire
from agent.config import Scenario, scenario_from_dict
from agent.errors import ConfigError
from agent.perception import Kind, Phase
from logs.reader import McapLog


@dataclass
class RunSeries:
    ticks: np.ndarray
    """(T,) tick (lockstep, world) or mocap frame numbers, ascending"""
    t: np.ndarray
    """(T,) simulation or mocap time [s]"""
    ids: np.ndarray
    """(B,) body ids, ascending"""
    kinds: np.ndarray
    """(B,) perception.Kind of each body"""
    pos: np.ndarray
    """(T, B, 2) positions [m], NaN where a body was not in the tick's cells"""
    vel: np.ndarray
    """(T, B, 2) velocities [m/s]"""
    phase: np.ndarray
    """(T, G) commanded phase per guardian (perception.Phase), -1 without a command"""
    target: np.ndarray
    """(T, G) commanded target id, -1 for none"""
    h_des: np.ndarray
    """(T,) h_des in force (from the commands) [m^2/s], NaN where none"""
    guardian_ids: np.ndarray
    """(G,) the guardians' ids (columns of phase and target)"""
    scenario: Scenario | None
    events: list[wire.Event] = field(default_factory=list)
    statuses: dict[int, wire.Status] = field(default_factory=dict)
    """the last status of each guardian"""
    params: list[wire.Param] = field(default_factory=list)
    undecodable: int = 0

    @property
    def guardians(self) -> np.ndarray:
        """column indices (into ids) of the guardians"""
        return np.flatnonzero(self.kinds == Kind.GUARDIAN)

    @property
    def intruder(self) -> int | None:
        """column index of the (first) intruder, or None"""
        idx = np.flatnonzero(self.kinds == Kind.INTRUDER)
        return int(idx[0]) if idx.size else None

    @property
    def dt(self) -> float:
        if self.scenario is not None:
            return self.scenario.timing.dt
        return float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.0

    def column(self, body_id: int) -> int | None:
        idx = np.flatnonzero(self.ids == body_id)
        return int(idx[0]) if idx.size else None

    def speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, G) radial and tangential speed of each guardian [m/s] (Fig. 8b)."""
        r = self.pos[:, self.guardians]
        v = self.vel[:, self.guardians]
        n = np.sqrt(np.sum(r * r, axis=-1))
        n = np.where(n > 0, n, np.nan)
        v_r = np.sum(r * v, axis=-1) / n
        v_t = (r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]) / n
        return v_r, v_t

    def distance(self, a: int, b: int) -> np.ndarray:
        """(T,) distance between the bodies of columns a and b [m]."""
        d = self.pos[:, a] - self.pos[:, b]
        return np.sqrt(np.sum(d * d, axis=-1))


def load_series(log: McapLog) -> RunSeries:
    """Decode a log into time series; the scenario comes from the run metadata if it has one."""
    run = log.require_run()
    scenario = None
    if run.scenario is not None:
        try:
            scenario = scenario_from_dict(run.scenario)
        except ConfigError:
            scenario = None
    drops = wire.DropCounter()
    poses: list[wire.PoseCell] = []
    cmds: list[wire.Command] = []
    out_events, statuses, params = [], {}, []
    for topic, _args, msg in log.wire_messages(("pose", "cmd", "event", "status", "param")):
        m = drops.decode_or_count(topic, msg.data)
        if m is None:
            continue
        if topic == "pose":
            poses.append(m)
        elif topic == "cmd":
            cmds.append(m)
        elif topic == "event":
            out_events.append(m)
        elif topic == "status":
            statuses[m.id] = m
        else:
            params.append(m)
    ticks = np.array(sorted({p.tick for p in poses}), dtype=np.int64)
    ids = np.array(sorted({i for p in poses for i in p.ids}), dtype=np.int64)
    row = {int(k): i for i, k in enumerate(ticks)}
    col = {int(b): j for j, b in enumerate(ids)}
    kinds = np.full(ids.size, int(Kind.UNKNOWN), dtype=np.int64)
    t = np.full(ticks.size, np.nan)
    pos = np.full((ticks.size, ids.size, 2), np.nan)
    vel = np.full_like(pos, np.nan)
    for p in poses:
        i = row[p.tick]
        t[i] = p.t
        js = [col[b] for b in p.ids]
        pos[i, js] = p.positions
        vel[i, js] = p.velocities
        kinds[js] = p.kinds
    g_ids = np.array(sorted({c.id for c in cmds} | set(ids[kinds == Kind.GUARDIAN].tolist())),
                     dtype=np.int64)
    gcol = {int(g): j for j, g in enumerate(g_ids)}
    phase = np.full((ticks.size, g_ids.size), -1, dtype=np.int64)
    target = np.full_like(phase, -1)
    h_des = np.full(ticks.size, np.nan)
    for c in cmds:
        i = row.get(c.tick)
        if i is None:
            continue
        phase[i, gcol[c.id]] = c.phase
        target[i, gcol[c.id]] = -1 if c.target is None else c.target
        if c.h_des is not None:
            h_des[i] = c.h_des
    return RunSeries(ticks=ticks, t=t, ids=ids, kinds=kinds, pos=pos, vel=vel, phase=phase,
                     target=target, h_des=h_des, guardian_ids=g_ids, scenario=scenario,
                     events=out_events, statuses=statuses, params=params,
                     undecodable=drops.total)


def pursuit_intervals(s: RunSeries) -> list[dict[str, Any]]:
    """Every stretch of ticks a guardian commanded the pursuit phase, with its target."""
    out = []
    for j, gid in enumerate(s.guardian_ids):
        on = s.phase[:, j] == Phase.PURSUIT
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            out.append({"guardian": int(gid), "start": int(a), "end": int(b),
                        "target": int(s.target[a, j]), "t_start_s": float(s.t[a]),
                        "t_end_s": float(s.t[b - 1])})
    return out

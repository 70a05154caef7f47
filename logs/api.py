"""The Python way into a recorded run, for notebooks and scripts: `open_run(path)`.

`RunData` is `logs.run.Run`, the one decoded model of a recording, with its contents as numpy
arrays, the analyses `mosquito analyze` prints as methods (the same dicts), and `to_pandas()`
(the `[notebook]` extra). Arrays have one row per tick (T, ascending) and one column per body
(B: `body_ids`, the guardians then the intruders), per guardian (G: `guardian_ids`) or per
intruder (K: `intruder_ids`, 1000 on); NaN (or -1 for integers) where a row has no pose or no
command. With several intruders the analyses name the intruder of each capture, pursuit and
escape, and add each intruder's outcome (`intruder_outcomes()`). `mosquito analyze` and
`mosquito plot` are built on it; docs/api.md shows it at work.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from agent.errors import WireError
from agent.extras import require
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Event
from agent.perception import Kind, Phase
from logs.reader import recorder_summary
from logs.run import Run
from logs.series import pursuit_intervals, radial_tangential
from logs.series import speeds as speed_split

#: the wire topics the analyses decode (`open_run` decodes them in one pass)
ANALYZED = ("pose", "cmd", "event", "status", "param")
_KIND_NAMES = {int(k): k.name.lower() for k in Kind}
_PHASE_NAMES = {int(p): p.name.lower() for p in Phase}


def open_run(path: str | Path) -> RunData:
    """The recording at `path` (a split one by its base name, `RUN.mcap`), its poses,
    commands, events, statuses and parameters decoded in one pass. Raises `LogError` for a
    file that is not a mosquito recording; what a damaged file lost is in `warnings`."""
    run = RunData.open(path)
    run.load(*ANALYZED)
    return run


def _f(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _who(e: Event) -> dict[str, Any]:
    """The guardian an event names, and its intruder where the world names one (K > 1)."""
    out = {"guardian": e.data.get("guardian")}
    if "intruder" in e.data:
        out["intruder"] = e.data["intruder"]
    return out


class RunData(Run):
    """A recorded run as arrays, with the analyses of `mosquito analyze` as methods.

    Also (from `logs.run.Run`): `info` (the `mosquito.run` record, typed: swarm, seed, mode,
    git revision, ...), `scenario` (`agent.config.Scenario`, None if it does not load here:
    `scenario_error` says why), `events` (`agent.messages.Event`: kind, tick, t [s], src, data),
    `dt` [s], `path`, and `tracks` / `commanded`, the arrays below before any re-indexing.
    """

    # ---- arrays ------------------------------------------------------------------------------
    @property
    def warnings(self) -> list[str]:
        """what the reader could not read (a torn chunk, a missing part, ...)"""
        return self.log.warnings

    @property
    def metadata(self) -> dict[str, str]:
        """the `mosquito.run` record as recorded (strings; `info` has the fields typed)"""
        return dict(self.info.raw)

    @property
    def ticks(self) -> np.ndarray:
        """(T,) tick (lockstep or real-time world) or mocap frame numbers"""
        return self.tracks.ticks

    @property
    def t(self) -> np.ndarray:
        """(T,) simulation or mocap time [s]"""
        return self.tracks.t

    @property
    def body_ids(self) -> np.ndarray:
        """(B,) the recorded bodies' ids, ascending: the guardians, then the intruders (1000,
        1001, ...)"""
        return self.tracks.ids

    @cached_property
    def body_kinds(self) -> np.ndarray:
        """(B,) "guardian", "intruder" (or "unknown") for each body"""
        return np.array([_KIND_NAMES.get(int(k), str(k)) for k in self.tracks.kinds], dtype=str)

    @property
    def pos(self) -> np.ndarray:
        """(T, B, 2) positions [m, world frame]"""
        return self.tracks.pos

    @property
    def vel(self) -> np.ndarray:
        """(T, B, 2) velocities [m/s, world frame]"""
        return self.tracks.vel

    @property
    def guardian_ids(self) -> np.ndarray:
        """(G,) the guardians' ids, ascending: those that sent commands or have poses"""
        return self.commanded.guardian_ids

    @cached_property
    def guardian_pos(self) -> np.ndarray:
        """(T, G, 2) the guardians' positions [m] (the columns of `pos` for `guardian_ids`)"""
        return self._columns(self.guardian_ids, self.pos)

    @cached_property
    def guardian_vel(self) -> np.ndarray:
        """(T, G, 2) the guardians' velocities [m/s]"""
        return self._columns(self.guardian_ids, self.vel)

    @property
    def intruder_id(self) -> int | None:
        """the (first) intruder's id, None in a run without one"""
        j = self.tracks.intruder
        return None if j is None else int(self.body_ids[j])

    @property
    def intruder_pos(self) -> np.ndarray | None:
        """(T, 2) the (first) intruder's position [m], None in a run without one"""
        j = self.tracks.intruder
        return None if j is None else self.pos[:, j]

    @property
    def intruder_vel(self) -> np.ndarray | None:
        """(T, 2) the (first) intruder's velocity [m/s], None in a run without one"""
        j = self.tracks.intruder
        return None if j is None else self.vel[:, j]

    @property
    def intruder_ids(self) -> np.ndarray:
        """(K,) every recorded intruder's id, ascending (1000, 1001, ...)"""
        return self.body_ids[self.tracks.intruders]

    @property
    def intruders_pos(self) -> np.ndarray:
        """(T, K, 2) every intruder's position [m] (the columns of `pos` for `intruder_ids`)"""
        return self.pos[:, self.tracks.intruders]

    @property
    def intruders_vel(self) -> np.ndarray:
        """(T, K, 2) every intruder's velocity [m/s]"""
        return self.vel[:, self.tracks.intruders]

    @cached_property
    def intruder_strategies(self) -> dict[int, str]:
        """intruder id -> its strategy's name, from the recorded scenario (empty if it does not
        load, or names a plug-in not installed here)"""
        if self.scenario is None:
            return {}
        from agent.errors import ConfigError
        from agent.intruders import intruder_specs

        try:
            specs = intruder_specs(self.scenario)
        except ConfigError:
            return {}
        return {INTRUDER_ID + s.index: s.strategy.name for s in specs}

    @property
    def acc(self) -> np.ndarray:
        """(T, G, 2) commanded acceleration [m/s^2, world frame] (eq. 13, before saturation)"""
        return self.commanded.acc

    @property
    def phase(self) -> np.ndarray:
        """(T, G) commanded phase (`agent.perception.Phase`: 0 swarming, 1 pursuit, ...), -1
        without a command; lambda of eq. (13) is phase == 1"""
        return self.commanded.phase

    @property
    def target(self) -> np.ndarray:
        """(T, G) the body each guardian pursues, -1 for none"""
        return self.commanded.target

    @property
    def h_des(self) -> np.ndarray:
        """(T,) h_des in force [m^2/s], NaN where the scenario has none (F_angular off)"""
        return self.commanded.h_des

    def column(self, body_id: int) -> int | None:
        """The index of a body on the B axis, None if it was never recorded."""
        return self.tracks.column(body_id)

    def distance(self, a: int, b: int) -> np.ndarray:
        """(T,) distance between the bodies with ids a and b [m]; KeyError if one was never
        recorded."""
        cols = [self.column(i) for i in (a, b)]
        if None in cols:
            raise KeyError(f"body {(a, b)[cols.index(None)]} is not in this recording "
                           f"(bodies: {self.body_ids.tolist()})")
        return self.tracks.distance(*cols)

    def speed_split(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, G) radial and tangential speed of each guardian, v_r = (r . v) / |r| and
        v_t = (r x v) / |r| [m/s] about O (Fig. 8b)."""
        return radial_tangential(self.guardian_pos, self.guardian_vel)

    def pursuit_intervals(self) -> list[dict[str, Any]]:
        """Every stretch of ticks a guardian commanded pursuit: guardian, target, start and
        end (row indices, end excluded), t_start_s and t_end_s [s]."""
        return pursuit_intervals(self)

    def _columns(self, ids: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The columns of a (T, B, ...) array for these body ids, NaN for one never recorded."""
        out = np.full((a.shape[0], ids.size, *a.shape[2:]), np.nan)
        for n, i in enumerate(ids.tolist()):
            j = self.column(i)
            if j is not None:
                out[:, n] = a[:, j]
        return out

    # ---- the analyses `mosquito analyze` prints ------------------------------------------------
    def _events(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]

    def capture(self) -> dict[str, Any]:
        """The outcome, from the world's ground-truth events (Definition 1): captured,
        capturer, t_capture_s [s] (the first capture), every capture, pursuit start and escape,
        and the world's run_end summary. With several intruders each capture, pursuit start
        and escape names its `intruder`, and `intruders` (`intruder_outcomes()`) and
        `captured_count` are added, as in the run_end summary."""
        captures = [{**_who(e), "t_s": e.t, "tick": e.tick} for e in self._events("capture")]
        end = self._events("run_end")
        out = {"captured": bool(captures), "captures": captures,
               "capturer": captures[0]["guardian"] if captures else None,
               "t_capture_s": captures[0]["t_s"] if captures else None,
               "pursuit_starts": [{**_who(e), "t_s": e.t} for e in self._events("pursuit_start")],
               "escapes": [{**_who(e), "t_s": e.t} for e in self._events("escape")],
               "run_end": end[-1].data if end else None}
        if self.several_intruders:
            per = self.intruder_outcomes()
            out["intruders"] = per
            out["captured_count"] = sum(1 for o in per if o["captured"])
        return out

    @cached_property
    def several_intruders(self) -> bool:
        """whether more than one intruder flew (in the poses, or named by the events)"""
        return len(self._all_intruder_ids()) > 1

    def _all_intruder_ids(self) -> list[int]:
        named = {e.data["intruder"] for e in self.events if isinstance(e.data.get("intruder"), int)}
        return sorted(set(self.intruder_ids.tolist()) | named)

    def intruder_outcomes(self) -> list[dict[str, Any]]:
        """Per intruder, by id, what the run_end summary's `intruders` holds, from the world's
        events: id, strategy (the scenario's), captured, capturer (the first guardian to capture
        it), t_capture_s [s], closest_approach_m (the nearest any guardian came [m], from the
        closest_approach event, else from the recorded poses)."""
        ids = self._all_intruder_ids()
        first = ids[0] if ids else INTRUDER_ID
        caps: dict[int, Event] = {}
        for e in self._events("capture"):
            caps.setdefault(e.data.get("intruder", first), e)  # in the world's order
        closest: dict[int, Any] = {}
        for e in self._events("closest_approach"):
            for c in e.data.get("intruders", [dict(e.data, intruder=first)]):
                closest[c.get("intruder")] = c.get("closest_m")
        poses = {c["intruder"]: c["closest_m"] for c in self._closest_each()}
        out = []
        for i in ids:
            e = caps.get(i)
            out.append({"id": i, "strategy": self.intruder_strategies.get(i),
                        "captured": e is not None,
                        "capturer": None if e is None else e.data.get("guardian"),
                        "t_capture_s": None if e is None else e.data.get("t_capture_s", e.t),
                        "closest_approach_m": closest.get(i, poses.get(i))})
        return out

    def closest_approach(self) -> dict[str, Any]:
        """The (first) intruder's closest approach to O and to each guardian [m], and when [s],
        from the recorded poses; with several intruders, `intruders` lists the same for each."""
        each = self._closest_each()
        if not each:
            return {"intruder": None}
        out = dict(each[0])
        if len(each) > 1:
            out["intruders"] = each
        return out

    def _closest_each(self) -> list[dict[str, Any]]:
        s = self.tracks
        return [] if s.ticks.size == 0 else [self._closest(int(j)) for j in s.intruders]

    def _closest(self, j: int) -> dict[str, Any]:
        """The closest approach of the intruder in column j (of `tracks`)."""
        s = self.tracks
        r_t = s.pos[:, j]
        to_o = np.sqrt(np.sum(r_t * r_t, axis=-1))
        i_o = int(np.nanargmin(to_o)) if np.isfinite(to_o).any() else None
        per = {}
        for g in s.guardians:
            d = s.distance(j, g)
            if np.isfinite(d).any():
                i = int(np.nanargmin(d))
                per[str(int(s.ids[g]))] = {"m": _f(d[i]), "t_s": _f(s.t[i])}
        best = min(per.items(), key=lambda kv: kv[1]["m"]) if per else None
        return {"intruder": int(s.ids[j]),
                "to_origin_m": None if i_o is None else _f(to_o[i_o]),
                "t_origin_s": None if i_o is None else _f(s.t[i_o]),
                "to_guardian": per,
                "nearest_guardian": int(best[0]) if best else None,
                "closest_m": best[1]["m"] if best else None}

    def speeds(self, series: bool = False) -> dict[str, Any]:
        """Mean |v_r|, mean |v_t| and mean signed v_t [m/s] per guardian and over all (Fig.
        8b); with `series`, the per-tick series and h_des as lists (`speed_split()` gives
        them as arrays)."""
        s = self.tracks
        v_r, v_t = speed_split(s)
        per = {}
        for k, g in enumerate(s.guardians):
            per[str(int(s.ids[g]))] = {"mean_abs_radial": _f(np.nanmean(np.abs(v_r[:, k]))),
                                       "mean_abs_tangential": _f(np.nanmean(np.abs(v_t[:, k]))),
                                       "mean_tangential": _f(np.nanmean(v_t[:, k]))}
        out: dict[str, Any] = {
            "per_guardian": per,
            "mean_abs_radial": _f(np.nanmean(np.abs(v_r))) if v_r.size else None,
            "mean_abs_tangential": _f(np.nanmean(np.abs(v_t))) if v_t.size else None}
        if series:
            out["series"] = {"t": [_f(x) for x in s.t],
                             "radial": {gid: [_f(x) for x in v_r[:, k]] for k, gid in
                                        enumerate(per)},
                             "tangential": {gid: [_f(x) for x in v_t[:, k]] for k, gid in
                                            enumerate(per)},
                             "h_des": [_f(x) for x in self.h_des]}
        return out

    def pursuit(self) -> dict[str, Any]:
        """Time in pursuit per guardian [s] (ticks with commanded phase pursuit, times dt)
        and the pursuit intervals; with several intruders, `by_intruder`: who chased whom,
        intruder id -> {guardian id: time pursuing it [s]}."""
        dt, c = self.dt, self.commanded
        on = c.phase == Phase.PURSUIT
        time_in = {str(int(g)): round(float(np.count_nonzero(on[:, j])) * dt, 6)
                   for j, g in enumerate(c.guardian_ids)}
        out: dict[str, Any] = {"time_in_pursuit_s": time_in, "intervals": self.pursuit_intervals()}
        if self.several_intruders:
            out["by_intruder"] = {str(i): {str(int(g)): round(float(n) * dt, 6) for g, n in zip(
                c.guardian_ids, np.count_nonzero(on & (c.target == i), axis=0), strict=True)
                if n} for i in self._all_intruder_ids()}
        return out

    def traffic(self) -> dict[str, Any]:
        """Message rates per key and per topic [1/s of the recording], per simulated second,
        and the publish-to-receive latency per topic [ms] (log_time - publish_time: sender
        and recorder clocks, meaningful on one host or with synchronized clocks). Reads every
        message of the file."""
        log, t = self.log, self.t
        sim_s = (float(t[-1]) + self.dt) if t.size else None
        keys = Keys(self.info.swarm)
        dur = log.duration_s
        rates = {ch.topic: round(log.counts.get(cid, 0) / dur, 3) if dur else None
                 for cid, ch in sorted(log.channels.items(), key=lambda kv: kv[1].topic)}
        lat: dict[str, list[int]] = defaultdict(list)
        per_topic: Counter[str] = Counter()
        for m in log.messages():
            try:
                topic, _ = keys.parse(m.topic)
            except WireError:
                topic = "foreign"
            per_topic[topic] += 1
            lat[topic].append(m.log_time - m.publish_time)
        latency = {}
        for topic, values in sorted(lat.items()):
            ms = np.asarray(values, dtype=float) / 1e6
            p50, p90, p99 = np.percentile(ms, [50, 90, 99])
            latency[topic] = {"n": int(ms.size), "p50_ms": _f(p50), "p90_ms": _f(p90),
                              "p99_ms": _f(p99), "max_ms": _f(ms.max())}
        return {"duration_s": round(dur, 3), "messages": log.message_count,
                "rate_per_key_hz": rates,
                "rate_per_topic_hz": {k: round(v / dur, 3) if dur else None
                                      for k, v in sorted(per_topic.items())},
                "per_sim_second": {k: round(v / sim_s, 3) for k, v in sorted(per_topic.items())}
                if sim_s else None,
                "latency": latency}

    def latency(self) -> dict[str, dict[str, Any]]:
        """Per topic: n, p50_ms, p90_ms, p99_ms, max_ms (the latency part of `traffic()`)."""
        return self.traffic()["latency"]

    def dropped(self) -> dict[str, Any]:
        """What was lost: the agents' last status counters, the world's run_end counts, the
        recorder's own counts, and the samples in the file that do not decode."""
        agents = {}
        for gid, st in sorted(self.statuses.items()):
            c = st.counters
            agents[str(gid)] = {k: v for k, v in c.items() if k.startswith("dropped") or k in (
                "out_of_range_samples", "ticks_dropped", "ticks_skipped", "fetch_failed")}
        end = self._events("run_end")
        world = None
        if end:
            d = end[-1].data
            world = {k: d.get(k) for k in ("samples_dropped", "dropped", "late_commands",
                                           "stale_commands", "agents_lost") if k in d}
        rec = recorder_summary(self.log)
        recorder = None if rec is None else {
            "received": rec.get("received"), "written": rec.get("written"),
            "lost": (rec.get("received", 0) or 0) - (rec.get("written", 0) or 0),
            "no_stamp": rec.get("no_stamp"), "queue_high_water": rec.get("queue_high_water")}
        return {"agents": agents, "agents_total": int(sum(v.get("dropped", 0) for v in
                                                          agents.values())),
                "world": world, "recorder": recorder,
                "recorder_state": "finished" if self.log.finished else "killed (file recovered)",
                "undecodable_in_log": self.undecodable(ANALYZED)}

    def analyze(self, series: bool = True) -> dict[str, Any]:
        """Everything `mosquito analyze --json` prints (the speed series when `series`)."""
        self.load(*ANALYZED)  # one pass over the file
        info, sc, t = self.info, self.scenario, self.t
        return {
            "path": str(self.path),
            "run": {"swarm": info.swarm, "mode": info.mode, "seed": info.seed,
                    "scenario": sc.name if sc else None,
                    "agents": int(self.guardian_ids.size),
                    "ticks": int(self.ticks.size), "sim_time_s": _f(t[-1]) if t.size else None,
                    "rho_p": sc.perception.rho_p if sc else None,
                    "rho_a": sc.perception.rho_a if sc else None},
            "outcome": self.capture(),
            "closest_approach": self.closest_approach(),
            "pursuit": self.pursuit(),
            "speeds": self.speeds(series=series),
            "traffic": self.traffic(),
            "drops": self.dropped(),
        }

    # ---- pandas --------------------------------------------------------------------------------
    def to_pandas(self):
        """A tidy `pandas.DataFrame`, one row per tick and body that has a pose or a command:
        t [s], tick, body (id), kind, x, y [m], vx, vy [m/s], phase ("swarming", "pursuit",
        ...; missing for the intruder), target (<NA> for none), ax, ay [m/s^2] (NaN for the
        intruder). Needs the `[notebook]` extra (pandas)."""
        pd = require("pandas", "notebook")
        ids = np.array(sorted(set(self.body_ids.tolist()) | set(self.guardian_ids.tolist())),
                       dtype=np.int64)
        n_t, n_b = self.ticks.size, ids.size
        pos, vel = self._columns(ids, self.pos), self._columns(ids, self.vel)
        acc = np.full((n_t, n_b, 2), np.nan)
        phase = np.full((n_t, n_b), -1, dtype=np.int64)
        target = np.full_like(phase, -1)
        g = np.searchsorted(ids, self.guardian_ids)
        acc[:, g], phase[:, g], target[:, g] = self.acc, self.phase, self.target
        kinds = np.array(["guardian"] * n_b, dtype=object)
        for j, i in enumerate(ids.tolist()):
            col = self.column(i)
            if col is not None:
                kinds[j] = self.body_kinds[col]
        keep = (np.isfinite(pos[..., 0]) | (phase >= 0)).ravel()
        names = [_PHASE_NAMES.get(p, str(p)) if p >= 0 else None for p in phase.ravel().tolist()]
        known = list(_PHASE_NAMES.values())
        order = [*known, *sorted({x for x in names if x} - set(known))]
        frame = pd.DataFrame({
            "t": np.repeat(self.t, n_b), "tick": np.repeat(self.ticks, n_b),
            "body": np.tile(ids, n_t), "kind": pd.Categorical(np.tile(kinds, n_t)),
            "x": pos[..., 0].ravel(), "y": pos[..., 1].ravel(),
            "vx": vel[..., 0].ravel(), "vy": vel[..., 1].ravel(),
            "phase": pd.Categorical(names, categories=order),
            "target": pd.arrays.IntegerArray(target.ravel(), target.ravel() < 0),
            "ax": acc[..., 0].ravel(), "ay": acc[..., 1].ravel()})
        return frame[keep].reset_index(drop=True)

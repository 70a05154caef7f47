"""`mosquito analyze`: the numbers of a recorded run (numpy).

- outcome: capture (who, when) from the world's ground-truth events, and the run_end summary;
- closest approach of the intruder to O and to each guardian, from the recorded poses [m];
- time in pursuit per guardian, from the commanded phase (lambda of eq. 13) [s];
- per-guardian radial and tangential speed (Fig. 8b): mean |v_r|, mean |v_t|, mean signed v_t
  [m/s]; the full series with `--json` (or `logs.run.Run` and `logs.series` in Python);
- message rates per key [1/s] and per topic, over the recording's duration;
- publish-to-receive latency percentiles per topic: log_time - publish_time [ms] (sender and
  recorder clocks: only meaningful on one host or with synchronized clocks);
- drops: the agents' last status counters, the world's run_end, the recorder's own counts and
  samples in the log that do not decode.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from typing import Any

import numpy as np

from agent.errors import WireError
from agent.keys import Keys
from agent.messages import Event
from agent.perception import Phase
from logs.console import emit, warn
from logs.reader import McapLog, open_log, recorder_summary
from logs.run import Run
from logs.series import pursuit_intervals
from logs.series import speeds as speed_split

#: the wire topics the analysis decodes
ANALYZED = ("pose", "cmd", "event", "status", "param")


def _f(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def traffic(log: McapLog, sim_s: float | None = None) -> dict[str, Any]:
    """Rates per key (per wall-clock second of the recording) and per topic (also per simulated
    second: a lockstep run's wall-clock pace is whatever the processes reached), latency
    percentiles per topic."""
    run = log.require_run()
    keys = Keys(run.swarm)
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


def _events(run: Run, kind: str) -> list[Event]:
    return [e for e in run.events if e.kind == kind]


def outcome(s: Run) -> dict[str, Any]:
    captures = [{"guardian": e.data.get("guardian"), "t_s": e.t, "tick": e.tick}
                for e in _events(s, "capture")]
    end = _events(s, "run_end")
    out = {"captured": bool(captures), "captures": captures,
           "capturer": captures[0]["guardian"] if captures else None,
           "t_capture_s": captures[0]["t_s"] if captures else None,
           "pursuit_starts": [{"guardian": e.data.get("guardian"), "t_s": e.t}
                              for e in _events(s, "pursuit_start")],
           "escapes": [{"guardian": e.data.get("guardian"), "t_s": e.t}
                       for e in _events(s, "escape")],
           "run_end": end[-1].data if end else None}
    return out


def closest_approach(run: Run) -> dict[str, Any]:
    s = run.tracks
    j = s.intruder
    if j is None or s.ticks.size == 0:
        return {"intruder": None}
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


def speeds(run: Run, series: bool = False) -> dict[str, Any]:
    s = run.tracks
    v_r, v_t = speed_split(s)
    per = {}
    for k, g in enumerate(s.guardians):
        per[str(int(s.ids[g]))] = {"mean_abs_radial": _f(np.nanmean(np.abs(v_r[:, k]))),
                                   "mean_abs_tangential": _f(np.nanmean(np.abs(v_t[:, k]))),
                                   "mean_tangential": _f(np.nanmean(v_t[:, k]))}
    out: dict[str, Any] = {"per_guardian": per,
                           "mean_abs_radial": _f(np.nanmean(np.abs(v_r))) if v_r.size else None,
                           "mean_abs_tangential": _f(np.nanmean(np.abs(v_t))) if v_t.size
                           else None}
    if series:
        out["series"] = {"t": [_f(x) for x in s.t],
                         "radial": {gid: [_f(x) for x in v_r[:, k]] for k, gid in
                                    enumerate(per)},
                         "tangential": {gid: [_f(x) for x in v_t[:, k]] for k, gid in
                                        enumerate(per)},
                         "h_des": [_f(x) for x in run.commanded.h_des]}
    return out


def pursuit(run: Run) -> dict[str, Any]:
    dt, c = run.dt, run.commanded
    time_in = {str(int(g)): round(float(np.count_nonzero(c.phase[:, j] == Phase.PURSUIT)) * dt,
                                  6) for j, g in enumerate(c.guardian_ids)}
    return {"time_in_pursuit_s": time_in, "intervals": pursuit_intervals(run)}


def drops(log: McapLog, s: Run) -> dict[str, Any]:
    agents = {}
    for gid, st in sorted(s.statuses.items()):
        c = st.counters
        agents[str(gid)] = {k: v for k, v in c.items() if k.startswith("dropped") or k in (
            "out_of_range_samples", "ticks_dropped", "ticks_skipped", "fetch_failed")}
    end = _events(s, "run_end")
    world = None
    if end:
        d = end[-1].data
        world = {k: d.get(k) for k in ("samples_dropped", "dropped", "late_commands",
                                       "stale_commands", "agents_lost") if k in d}
    rec = recorder_summary(log)
    recorder = None if rec is None else {
        "received": rec.get("received"), "written": rec.get("written"),
        "lost": (rec.get("received", 0) or 0) - (rec.get("written", 0) or 0),
        "no_stamp": rec.get("no_stamp"), "queue_high_water": rec.get("queue_high_water")}
    return {"agents": agents, "agents_total": int(sum(v.get("dropped", 0) for v in
                                                      agents.values())),
            "world": world, "recorder": recorder,
            "recorder_state": "finished" if log.finished else "killed (file recovered)",
            "undecodable_in_log": s.undecodable(ANALYZED)}


def analyze(log: McapLog, series: bool = True) -> dict[str, Any]:
    """Everything `mosquito analyze` reports (with the speed series when `series`)."""
    r = Run(log)
    r.load(*ANALYZED)  # one pass over the file
    run, sc, t = r.info, r.scenario, r.tracks.t
    return {
        "path": str(log.path),
        "run": {"swarm": run.swarm, "mode": run.mode, "seed": run.seed,
                "scenario": sc.name if sc else None,
                "agents": int(r.commanded.guardian_ids.size),
                "ticks": int(r.tracks.ticks.size), "sim_time_s": _f(t[-1]) if t.size else None,
                "rho_p": sc.perception.rho_p if sc else None,
                "rho_a": sc.perception.rho_a if sc else None},
        "outcome": outcome(r),
        "closest_approach": closest_approach(r),
        "pursuit": pursuit(r),
        "speeds": speeds(r, series=series),
        "traffic": traffic(log, (float(t[-1]) + r.dt) if t.size else None),
        "drops": drops(log, r),
    }


def _g(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def format_analysis(a: dict[str, Any]) -> str:
    r, o, c = a["run"], a["outcome"], a["closest_approach"]
    lines = [f"run       {r['swarm']}: {r['scenario']} ({r['mode']}, seed {r['seed']}), "
             f"{r['agents']} guardians, {r['ticks']} ticks, {r['sim_time_s']} s"]
    if o["captured"]:
        lines.append(f"capture   guardian {o['capturer']} at t = {o['t_capture_s']:.2f} s")
    else:
        lines.append("capture   none")
    for p in o["pursuit_starts"]:
        lines.append(f"pursuit   guardian {p['guardian']} from t = {p['t_s']:.2f} s")
    if c.get("intruder") is not None:
        lines.append(f"closest   intruder to O {_g(c['to_origin_m'])} m at {_g(c['t_origin_s'])} "
                     f"s; to guardian {c['nearest_guardian']} {_g(c['closest_m'])} m")
    tp = [f"guardian {g} {t:.2f} s" for g, t in a["pursuit"]["time_in_pursuit_s"].items()
          if t > 0]
    lines.append(f"in pursuit {', '.join(tp) or 'nobody'}")
    sp = a["speeds"]
    lines.append(f"speeds    mean |v_r| {_g(sp['mean_abs_radial'])} m/s, mean |v_t| "
                 f"{_g(sp['mean_abs_tangential'])} m/s (over guardians and time)")
    for g, v in sp["per_guardian"].items():
        lines.append(f"  guardian {g:>3}: |v_r| {_g(v['mean_abs_radial'])}  |v_t| "
                     f"{_g(v['mean_abs_tangential'])}  v_t {_g(v['mean_tangential'])} m/s")
    t = a["traffic"]
    lines.append(f"traffic   {t['messages']} messages over {t['duration_s']} s: " + ", ".join(
        f"{k} {_g(v)}/s" for k, v in t["rate_per_topic_hz"].items()))
    if t["per_sim_second"]:
        lines.append("  per simulated second: " + ", ".join(
            f"{k} {_g(v)}" for k, v in t["per_sim_second"].items()))
    for topic, q in t["latency"].items():
        lines.append(f"  latency {topic:<7} p50 {_g(q['p50_ms'])} ms  p90 {_g(q['p90_ms'])} ms  "
                     f"p99 {_g(q['p99_ms'])} ms  max {_g(q['max_ms'])} ms  (n = {q['n']})")
    d = a["drops"]
    lines.append(f"drops     agents {d['agents_total']}, world "
                 f"{(d['world'] or {}).get('samples_dropped')}, recorder "
                 f"{(d['recorder'] or {}).get('lost')} ({d['recorder_state']}), undecodable in "
                 f"log {d['undecodable_in_log']}")
    return "\n".join(lines)


def analyze_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito analyze`."""
    log = open_log(args.path)
    warn(log.warnings)
    result = analyze(log, series=args.json)
    emit(json.dumps(result, indent=1) if args.json else format_analysis(result))
    return 0

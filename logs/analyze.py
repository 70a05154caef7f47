"""`mosquito analyze`: the numbers of a recorded run, as `logs.api.RunData` computes them.

- outcome: capture (who, when) from the world's ground-truth events, and the run_end summary;
  with several intruders, each one's (captured, by whom, when, closest guardian) and how many
  were captured;
- closest approach of each intruder to O and to each guardian, from the recorded poses [m];
- time in pursuit per guardian, from the commanded phase (lambda of eq. 13) [s], and with several
  intruders who chased whom;
- per-guardian radial and tangential speed (Fig. 8b): mean |v_r|, mean |v_t|, mean signed v_t
  [m/s]; the full series with `--json` (or `RunData.speed_split()` in Python);
- message rates per key [1/s] and per topic, over the recording's duration;
- publish-to-receive latency percentiles per topic: log_time - publish_time [ms] (sender and
  recorder clocks: only meaningful on one host or with synchronized clocks);
- drops: the agents' last status counters, the world's run_end, the recorder's own counts and
  samples in the log that do not decode.

Each is a method of `RunData` (`capture()`, `closest_approach()`, `pursuit()`, `speeds()`,
`traffic()`, `dropped()`); this module formats them and is the command's handler.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from logs.api import RunData
from logs.console import emit, warn
from logs.reader import McapLog, open_log


def analyze(log: McapLog, series: bool = True) -> dict[str, Any]:
    """Everything `mosquito analyze` reports (with the speed series when `series`)."""
    return RunData(log).analyze(series=series)


def _g(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def format_analysis(a: dict[str, Any]) -> str:
    r, o, c = a["run"], a["outcome"], a["closest_approach"]
    lines = [f"run       {r['swarm']}: {r['scenario']} ({r['mode']}, seed {r['seed']}), "
             f"{r['agents']} guardians, {r['ticks']} ticks, {r['sim_time_s']} s"]
    per = o.get("intruders")
    if per:  # several intruders: one line each
        for i in per:
            how = (f"guardian {i['capturer']} at t = {i['t_capture_s']:.2f} s" if i["captured"]
                   else "none")
            lines.append(f"capture   intruder {i['id']} ({i['strategy'] or '?'}): {how}")
        lines.append(f"captured  {o['captured_count']} of {len(per)} intruders")
    elif o["captured"]:
        lines.append(f"capture   guardian {o['capturer']} at t = {o['t_capture_s']:.2f} s")
    else:
        lines.append("capture   none")
    for p in o["pursuit_starts"]:
        whom = f" (intruder {p['intruder']})" if "intruder" in p else ""
        lines.append(f"pursuit   guardian {p['guardian']} from t = {p['t_s']:.2f} s{whom}")
    for q in c.get("intruders", [c]):
        if q.get("intruder") is None:
            continue
        name = f"intruder {q['intruder']}" if "intruders" in c else "intruder"
        lines.append(f"closest   {name} to O {_g(q['to_origin_m'])} m at {_g(q['t_origin_s'])} "
                     f"s; to guardian {q['nearest_guardian']} {_g(q['closest_m'])} m")
    tp = [f"guardian {g} {t:.2f} s" for g, t in a["pursuit"]["time_in_pursuit_s"].items()
          if t > 0]
    lines.append(f"in pursuit {', '.join(tp) or 'nobody'}")
    for i, by in a["pursuit"].get("by_intruder", {}).items():
        chasers = ", ".join(f"guardian {g} {t:.2f} s" for g, t in by.items())
        lines.append(f"  intruder {i} chased by {chasers or 'nobody'}")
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

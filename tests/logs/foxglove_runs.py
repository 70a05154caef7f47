"""Small recordings for the Foxglove tests: real wire messages written by the real recorder.

`synthetic_run` plays a scripted lockstep run (guardians on circles around O, an intruder on a
straight line, the nearest guardian pursuing once the intruder is within rho_p, a capture after
capture_hold_s) and publishes it in the world's order: the cells of tick k, the clock of tick k,
then every guardian's command and status. It is not the simulator (that is tested through
`mosquito run`); it is a run whose every pose, phase and event the test knows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.cells import cell_of
from agent.config import load_scenario
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Clock, Command, Event, Param, PoseCell, Status, encode
from agent.perception import Kind, Phase
from logs.recorder import Recorder

INTRUDER = INTRUDER_ID
T0_NS = 1_700_000_000_000_000_000


@dataclass
class Truth:
    """What the test knows about a synthetic run."""

    swarm: str
    ticks: int
    dt: float
    log_time: dict[int, int] = field(default_factory=dict)
    """tick -> log time of its last pose cell [ns]"""
    pos: dict[int, dict[int, tuple[float, float]]] = field(default_factory=dict)
    """tick -> body id -> position [m]"""
    pursuit_tick: int | None = None
    capture_tick: int | None = None
    pursuer: int | None = None


def synthetic_run(path: Path, swarm: str, n: int = 4, ticks: int = 300,
                  scenario_name: str = "fig5", wall_dt_ns: int = 2_000_000,
                  chunk_size: int = 1 << 20,
                  h_des_change: tuple[int, float] | None = None) -> Truth:
    scenario = load_scenario(scenario_name, {"swarm.n": n})
    dt, rho_p, rho_a = scenario.timing.dt, scenario.perception.rho_p, scenario.perception.rho_a
    hold = scenario.timing.capture_hold_s
    size = scenario.cell_size
    keys = Keys(swarm)
    rec = Recorder(path, swarm, {"scenario": scenario.to_dict(), "seed": 1, "mode": "lockstep"},
                   flush_s=0.5, chunk_size=chunk_size)
    truth = Truth(swarm, ticks, dt)
    radius, omega = 1.5, 0.8
    phase0 = 2 * math.pi * np.arange(n) / n
    v_int = np.array([1.0, 0.0])
    p_int0 = np.array([-3.0, 0.0])
    pursuer: int | None = None
    held = 0.0
    captured = False
    now = T0_NS
    phases = {i: Phase.SWARMING for i in range(n)}
    h_des = scenario.gains.h_des

    def push(key: str, msg) -> None:
        nonlocal now
        now += 1000
        rec.push(key, encode(msg), now)

    for k in range(ticks):
        t = k * dt
        now = T0_NS + k * wall_dt_ns
        ang = phase0 + omega * t
        pos = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
        vel = np.stack([-radius * omega * np.sin(ang), radius * omega * np.cos(ang)], axis=1)
        p_int = p_int0 + v_int * t
        if pursuer is not None:  # the pursuer rides along, 0.3 m behind the intruder
            pos[pursuer] = p_int - np.array([0.3, 0.0])
            vel[pursuer] = v_int
        ids = [*range(n), INTRUDER]
        kinds = [Kind.GUARDIAN] * n + [Kind.INTRUDER]
        allpos = np.vstack([pos, p_int])
        allvel = np.vstack([vel, v_int])
        truth.pos[k] = {i: (float(allpos[j, 0]), float(allpos[j, 1])) for j, i in enumerate(ids)}
        cells: dict[tuple[int, int], list[int]] = {}
        for j in range(len(ids)):
            cells.setdefault(cell_of(allpos[j], size), []).append(j)
        for cell, js in sorted(cells.items()):
            push(keys.pose(*cell), PoseCell.build(
                "world", k, t, cell, [ids[j] for j in js], [kinds[j] for j in js],
                allpos[js], allvel[js], stamp=now))
        truth.log_time[k] = now
        push(keys.clock(), Clock("world", k, t, tuple(sorted(cells)), tuple(range(n)),
                                      stamp=now))
        # the guardians decide (phase after this tick)
        d = np.linalg.norm(pos - p_int, axis=1)
        if pursuer is None and d.min() <= rho_p:
            pursuer = int(np.argmin(d))
            truth.pursuit_tick, truth.pursuer = k, pursuer
            push(keys.event("pursuit_start"), Event("pursuit_start", k, t, "world",
                                                         {"id": pursuer, "target": INTRUDER}))
        if pursuer is not None and not captured:
            held += dt
            if held >= hold - 1e-9:
                captured = True
                truth.capture_tick = k
                push(keys.event("capture"), Event(
                    "capture", k, t, "world", {"id": pursuer, "target": INTRUDER,
                                               "hold_s": hold, "rho_a": rho_a}))
        if h_des_change is not None and k == h_des_change[0]:  # an operator's live change
            push(keys.param("h_des"), Param("h_des", h_des_change[1], 1, stamp=now))
        for i in range(n):
            ph = Phase.PURSUIT if i == pursuer else Phase.SWARMING
            tgt = INTRUDER if i == pursuer else None
            # guardian i applies the change from tick P + 1 + i (they do not all hear it at once)
            seq = int(h_des_change is not None and k >= h_des_change[0] + 1 + i)
            push(keys.cmd(i), Command(i, k, t, (0.0, 0.0), int(ph), tgt, (), (), None, seq,
                                           h_des_change[1] if seq else h_des, stamp=now))
            if ph != phases[i] or k % 25 == 0:
                phases[i] = ph
                push(keys.status(i), Status(i, k, int(ph), tgt, (), {"received": k},
                                                 stamp=now))
    rec.close("synthetic")
    return truth


# ---- reading an export back ------------------------------------------------------------------


class _JsonDecoderFactory:
    """mcap DecoderFactory for the JSON series channels."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json":
            return None
        import json

        return lambda data: json.loads(data)


def read_export(path: Path) -> tuple[dict, dict, dict]:
    """(messages by topic as [(log_time, decoded)], channel -> (encoding, schema name),
    metadata by name) of an exported MCAP, decoded with mcap-protobuf-support."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoderFactory()])
        summary = reader.get_summary()
        chans = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name)
                 for c in summary.channels.values()}
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out, chans, meta


def entity(scene, ident: str):
    """The SceneEntity `ident` of a decoded SceneUpdate, or None."""
    return next((e for e in scene.entities if e.id == ident), None)


def meta_of(ent) -> dict[str, str]:
    return {kv.key: kv.value for kv in ent.metadata}


# ---- real multi-process runs -----------------------------------------------------------------


def wait_token(session, key: str, timeout: float, what: str, proc=None) -> None:
    """Block until a liveliness token matching `key` is up (AssertionError after timeout)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what} exited with {proc.returncode}: "
                                 f"{proc.stderr.read().decode() if proc.stderr else ''}")
        if any(r.ok is not None for r in session.liveliness().get(key, timeout=0.5)):
            return
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def start_swarm(procs, router, ep: str, swarm: str, out: Path, scenario: str = "static",
                n: int = 4, seed: int = 1, duration: float = 8.0, before_world=None):
    """Start a recorded lockstep run as real processes: recorder, N agents, then the world.

    `before_world()` runs once the recorder is up (start a viewer there). Returns the world's
    Popen; its last stdout line is the run summary (JSON)."""
    import json

    from agent.config import load_scenario

    keys = Keys(swarm)
    sc = load_scenario(scenario, {"swarm.n": n, "timing.duration_s": duration})
    meta = out.with_suffix(".json")
    meta.write_text(json.dumps({"scenario": sc.to_dict(), "seed": seed, "mode": "lockstep"}))
    rec = procs.start(["logs.recorder", "--swarm", swarm, "--out", str(out), "--connect", ep,
                       "--metadata-json", str(meta)])
    wait_token(router, keys.alive("recorder", 0), 30, "the recorder", rec)
    if before_world is not None:
        before_world()
    for i in range(n):
        procs.start(["agent", "--id", str(i), "--swarm", swarm, "--config", scenario,
                     "--connect", ep], stderr=None, stdout=None)
    world = procs.start(["simulator", "--swarm", swarm, "--config", scenario, "--agents", str(n),
                         "--seed", str(seed), "--duration", str(duration), "--connect", ep])
    return world, rec

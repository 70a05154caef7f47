"""logs.run: a recorded run decoded once, its counts and values those that were published."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from agent.cells import cell_of
from agent.config import load_scenario
from agent.messages import INTRUDER_ID, Clock, Command, PoseCell, Status
from agent.perception import Kind, Phase
from logs.reader import open_log
from logs.recorder import Recorder
from logs.run import Run, Tracks
from tests.logs.conftest import rewrite_log
from tests.logs.foxglove_runs import synthetic_run

N, TICKS = 3, 250


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """A scripted lockstep run whose every pose, command and event the test knows."""
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    truth = synthetic_run(path, "run-model", n=N, ticks=TICKS, h_des_change=(60, -0.8))
    return path, truth


def _cells_published(truth) -> int:
    size = load_scenario("fig5", {"swarm.n": N}).cell_size
    return sum(len({cell_of(np.array(p), size) for p in truth.pos[k].values()})
               for k in range(truth.ticks))


def test_counts_are_those_published(scripted):
    path, truth = scripted
    run = Run.open(path)
    assert run.info.swarm == "run-model" and run.info.mode == "lockstep" and run.info.seed == 1
    assert run.scenario is not None and run.scenario.swarm.n == N
    assert run.scenario_error is None
    assert len(run.poses) == _cells_published(truth)
    assert all(isinstance(p, PoseCell) for p in run.poses)
    assert sorted(run.clocks) == list(range(TICKS))
    assert all(isinstance(c, Clock) and c.live == tuple(range(N)) for c in run.clocks.values())
    assert len(run.samples("cmd")) == N * TICKS
    assert sorted(run.commands_by_guardian) == list(range(N))
    for gid, cmds in run.commands_by_guardian.items():
        assert [s.msg.tick for s in cmds] == list(range(TICKS))  # receive order kept
        assert all(s.key == f"mosquito/run-model/cmd/{gid}" for s in cmds)
        assert all(isinstance(s.msg, Command) and s.msg.id == gid for s in cmds)
    assert [(e.kind, e.tick) for e in run.events] == [
        ("pursuit_start", truth.pursuit_tick), ("capture", truth.capture_tick)]
    assert [(p.name, p.value, p.seq) for p in run.params] == [("h_des", -0.8, 1)]
    last = run.statuses
    assert set(last) == set(range(N)) and all(isinstance(s, Status) for s in last.values())
    assert last[truth.pursuer].phase == Phase.PURSUIT and last[truth.pursuer].target == INTRUDER_ID
    assert run.undecodable(("pose", "clock", "cmd", "event", "status", "param")) == 0
    times = [s.log_time for s in run.samples("pose")]
    assert times == sorted(times)
    assert run.pose_cells[(*run.poses[-1].cell, TICKS - 1)].msg is run.poses[-1]


def test_tracks_hold_every_recorded_position_exactly(scripted):
    path, truth = scripted
    run = Run.open(path)
    tr = run.tracks
    assert tr.ticks.tolist() == list(range(TICKS))
    assert np.allclose(tr.t, np.arange(TICKS) * truth.dt, rtol=0, atol=1e-12)
    assert tr.ids.tolist() == [*range(N), INTRUDER_ID]
    assert tr.kinds.tolist() == [Kind.GUARDIAN] * N + [Kind.INTRUDER]
    assert tr.guardians.tolist() == list(range(N)) and tr.intruder == N
    assert tr.is_intruder.tolist() == [False] * N + [True]
    for k in range(TICKS):
        for body, xy in truth.pos[k].items():
            assert tuple(tr.pos[k, tr.column(body)]) == xy  # float64 end to end
    assert not np.isnan(tr.pos).any()
    # a guardian on its circle (r = 1.5 m, omega = 0.8 rad/s) moves at 1.2 m/s
    other = (truth.pursuer + 1) % N
    assert np.allclose(np.linalg.norm(tr.vel[:, other], axis=-1), 1.2, rtol=1e-12)
    d = tr.distance(tr.column(truth.pursuer), tr.intruder)
    assert np.allclose(d[truth.pursuit_tick + 1:], 0.3, rtol=1e-9)  # rides 0.3 m behind it
    assert run.dt == truth.dt


def test_commanded_phase_target_and_h_des_per_tick(scripted):
    path, truth = scripted
    c = Run.open(path).commanded
    assert c.guardian_ids.tolist() == list(range(N))
    assert c.phase.shape == c.target.shape == (TICKS, N)
    k0, who = truth.pursuit_tick, truth.pursuer
    assert (c.phase[:k0, who] == Phase.SWARMING).all()
    assert (c.phase[k0:, who] == Phase.PURSUIT).all()
    assert (c.target[k0:, who] == INTRUDER_ID).all() and (c.target[:k0, who] == -1).all()
    others = [j for j in range(N) if j != who]
    assert (c.phase[:, others] == Phase.SWARMING).all() and (c.target[:, others] == -1).all()
    # fig5 has no h_des; guardian 0 applies the change from tick 61, the others later
    assert np.isnan(c.h_des[:61]).all() and (c.h_des[61:] == -0.8).all()


def test_topics_asked_together_are_decoded_in_one_pass_and_kept(scripted, monkeypatch):
    path, _ = scripted
    run = Run.open(path)
    passes = []
    real = run.log.wire_messages

    def counted(topics=None, **kw):
        passes.append(tuple(topics))
        return real(topics, **kw)

    monkeypatch.setattr(run.log, "wire_messages", counted)
    run.load("pose", "clock", "cmd", "event")
    assert passes == [("pose", "clock", "cmd", "event")]
    first = run.samples("pose")
    run.load("pose", "cmd")
    assert run.samples("pose") is first and run.tracks is run.tracks
    assert len(passes) == 1  # nothing decoded twice
    assert run.statuses and passes[1:] == [("status",)]


def test_stream_keeps_receive_order_and_skips_what_keep_refuses(scripted):
    path, _ = scripted
    run = Run.open(path)
    raw = [m.log_time for m in run.log.messages()]
    got = list(run.stream(("pose", "clock", "cmd", "status", "event", "param")))
    assert [t for _, t, _ in got] == raw  # every sample, in file order
    no_cmd = list(run.stream(("pose", "clock", "cmd"), keep=lambda topic: topic != "cmd"))
    assert {topic for topic, _, _ in no_cmd} == {"pose", "clock"}
    assert len(no_cmd) == len(run.poses) + len(run.clocks)


def test_bad_payloads_are_counted_per_topic(scripted, tmp_path):
    path, _ = scripted
    bad = tmp_path / "bad.mcap"
    n_status = sum(1 for m in open_log(path).messages() if "/status/" in m.topic)

    def bump(m):
        if "/status/" in m.topic:
            d = msgpack.unpackb(m.data)
            d["v"] = 99  # a schema from the future
            return msgpack.packb(d, use_bin_type=True)
        return None

    rewrite_log(path, bad, bump)
    run = Run.open(bad)
    run.load("pose", "cmd", "status")
    assert run.statuses == {}
    assert run.undecodable(("status",)) == n_status > 0
    assert run.undecodable(("pose", "cmd")) == 0
    assert run.drops.counts["dropped_future_schema"] == n_status
    assert len(run.samples("cmd")) == N * TICKS


def test_a_scenario_that_does_not_load_is_kept_as_an_error(tmp_path):
    sc = load_scenario("fig5").to_dict()
    sc["perception"]["rho_p"] = -1.0
    Recorder(tmp_path / "x.mcap", "run-bad-sc", {"scenario": sc, "mode": "lockstep"}).close()
    run = Run.open(tmp_path / "x.mcap")
    assert run.info.scenario == sc and run.scenario is None
    assert run.scenario_error and "rho_p" in run.scenario_error
    assert run.tracks.ticks.size == 0 and run.dt == 0.0


def test_tracks_from_frames_take_the_phase_each_frame_shows(scripted):
    from logs.foxglove_export import frames_and_notes
    from logs.frames import Frame

    path, truth = scripted
    frames = [f for f in frames_and_notes(Run.open(path)) if isinstance(f, Frame)]
    tr = Tracks.from_frames(frames)
    assert tr.ticks.tolist() == list(range(TICKS)) and tr.ids.tolist() == [*range(N), INTRUDER_ID]
    for k in (0, truth.pursuit_tick, truth.pursuit_tick + 1, TICKS - 1):
        for body, xy in truth.pos[k].items():
            assert tuple(tr.pos[k, tr.column(body)]) == xy
    who = tr.column(truth.pursuer)
    # the tick-k command says "pursuit after tick k": shown from the frame of tick k + 1
    assert tr.phase[truth.pursuit_tick, who] == Phase.SWARMING
    assert tr.phase[truth.pursuit_tick + 1, who] == Phase.PURSUIT
    assert (tr.phase[:, tr.intruder] == -1).all()
    assert math.isclose(tr.t[-1], (TICKS - 1) * truth.dt, rel_tol=1e-12)


@pytest.mark.slow
def test_a_real_run_decodes_to_what_the_world_and_agents_published(recorded_run):
    s = recorded_run.summary
    run = Run.open(recorded_run.path)
    run.load("pose", "clock", "cmd", "event", "status")
    assert len(run.samples("cmd")) == s["agent_totals"]["published"] == 4 * 200
    assert {str(g): len(c) for g, c in run.commands_by_guardian.items()} == {
        g: a["published"] for g, a in s["per_agent"].items()}
    assert len(run.poses) == s["published"]["pose"]
    assert len(run.clocks) == s["published"]["clock"] == 200
    assert len(run.events) == s["published"]["event"]
    assert run.undecodable(("pose", "clock", "cmd", "event", "status")) == 0
    tr = run.tracks
    assert tr.ticks.tolist() == list(range(200)) and tr.guardians.size == 4
    assert tr.intruder is not None and int(tr.ids[tr.intruder]) == INTRUDER_ID
    assert not np.isnan(tr.pos[:, tr.guardians]).any()  # every guardian in every tick
    capture = next(e for e in run.events if e.kind == "capture")
    assert capture.data["guardian"] == s["capturer"] == 1
    c = run.commanded
    assert c.phase[capture.tick, list(c.guardian_ids).index(1)] == Phase.PURSUIT

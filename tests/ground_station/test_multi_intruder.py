"""The ground station's K virtual intruders: drawn as the simulator draws them, flown by their
strategies from the mocap-measured guardians, refereed per (guardian, intruder) pair.

The pure tests feed `Referee` synthetic frames; the flight test runs the station in this
process with its real parts around it (fake Motive on UDP, fake Arduinos on ptys, a Zenoh
router; `test_station.Plant` streams three hovering bodies) and re-derives, from the poses it
published, the intruders' motion and every capture with a model-style bookkeeping of its own."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from agent.config import load_scenario, with_overrides
from agent.errors import ConfigError
from agent.faults import plan_from_dict
from agent.intruders import Intruders
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Command, decode, encode
from agent.perception import Kind, Phase
from agent.transport import make_config, open_session
from ground_station.hil.fake_arduino import FakeArduino, PtyPort
from ground_station.hil.fake_motive import FakeMotive
from ground_station.referee import Referee, draw_intruders
from ground_station.station import Station, StationOptions
from ground_station.vehicles import vehicles_from_dict
from simulator.initial import initial_guardians, intruder_line
from simulator.outcome import CaptureTracker
from tests.ground_station.test_station import HOVER, N, Plant, loopback_vehicles
from tests.support import endpoint, wait_for

SEED = 13
REFEREE_KINDS = ("encounter", "pursuit_start", "escape", "capture")


def _scenario(intruders: list[dict] | None = None, **extra):
    over = {"swarm.n": N, "seed": SEED, **extra}
    if intruders is not None:
        over["intruder"] = intruders
    return with_overrides(load_scenario("testbed"), over)


# three intruders, every course fixed: 1000 straight through guardian 0 (slow: it stays within
# rho_a = 0.6 m of it for 3 s, and guardian 0 pursues it: a capture after capture_hold_s =
# 1.5 s); 1001 evasive, passing 0.1 m from guardian 1, sensing 0.9 m (it starts 1.0 m away);
# 1002 straight
# and fast through guardian 2 (1.2 s within rho_a: pursued, then it escapes)
THREE = [dict(v_t=0.4, heading_deg=90.0, aim="guardian", aim_guardian=0, arrival_s=1.6),
         dict(v_t=0.4, heading_deg=0.0, aim="guardian", aim_guardian=1, arrival_s=2.5,
              miss_distance=0.1, strategy="evasive", sense_range=0.9),
         dict(v_t=1.0, heading_deg=0.0, aim="guardian", aim_guardian=2, arrival_s=1.5)]
SENSE = 0.9


# ---- an independent bookkeeping, in the world model's style ----------------------------------


def bookkeeping(scenario, frames):
    """Events and per-intruder outcomes of `frames`: (tick, t, guardians' (N, 2) positions,
    (N,) valid, (N, K) chasing, intruders' (K, 2) positions), pair by pair in plain loops."""
    p = scenario.perception
    n, k = frames[0][2].shape[0], frames[0][5].shape[0]
    tracker = CaptureTracker.zeros((n, k), scenario.timing.capture_hold_s)
    encountered, pursued = np.zeros((n, k), bool), np.zeros((n, k), bool)
    pursuing = np.zeros((n, k), bool)
    events, d_prev, t_prev = [], None, None
    for tick, t, g, valid, chasing, r in frames:
        d = np.full((n, k), math.inf)
        for i in range(n):
            for j in range(k):
                if valid[i]:
                    dx, dy = g[i, 0] - r[j, 0], g[i, 1] - r[j, 1]
                    d[i, j] = math.sqrt(dx * dx + dy * dy)
        for i in range(n):
            for j in range(k):
                if d[i, j] <= p.rho_p and not encountered[i, j]:
                    encountered[i, j] = True
                    events.append(("encounter", tick, i, j))
        for i in range(n):
            for j in range(k):
                if chasing[i, j] and valid[i] and not pursued[i, j]:
                    pursued[i, j] = True
                    events.append(("pursuit_start", tick, i, j))
        if t_prev is not None and t > t_prev:
            holding = chasing & valid[:, None] & (d_prev <= p.rho_a) & (d <= p.rho_a)
            new = tracker.update(holding, t, t - t_prev)
            for i in range(n):
                for j in range(k):
                    if pursuing[i, j] and not holding[i, j] and not tracker.captured[i, j]:
                        events.append(("escape", tick, i, j))
            for i in range(n):
                for j in range(k):
                    if new[i, j]:
                        events.append(("capture", tick, i, j))
            pursuing = holding
        d_prev, t_prev = d, t
    outcomes = []
    for j in range(k):
        caps = [(tracker.t_capture[i, j], i) for i in range(n) if tracker.captured[i, j]]
        t_cap, who = min(caps) if caps else (None, None)
        outcomes.append({"captured": who is not None, "capturer": who, "t_capture_s": t_cap})
    return events, outcomes


def _referee_events(ref_events, tick):
    out = []
    for e in ref_events:
        j = e.data.get("intruder", INTRUDER_ID) - INTRUDER_ID
        out.append((e.kind, tick, e.data["guardian"], j))
    return out


# ---- pure tests -----------------------------------------------------------------------------


def test_one_straight_intruder_is_todays_referee():
    """The default scenario's one straight intruder: the simulator's draws, r_T(0) + v_T t to
    the bit at every frame time, events without an `intruder` key, today's summary keys (plus
    the per-intruder list of one)."""
    sc = _scenario()
    pos0 = np.array([h[:2] for h in HOVER])
    ref = Referee.draw(sc, SEED, pos0, np.zeros((N, 2)), np.ones(N, bool))
    rng = np.random.default_rng(SEED)
    initial_guardians(sc, rng)
    r0, v = intruder_line(sc, rng, pos0)
    assert ref.k == 1 and np.array_equal(ref.course[0][0], r0)
    # guardian 0 flies onto the intruder's line and rides along it 0.3 m ahead, pursuing;
    # guardian 1 pursues from 0.5 m for 0.4 s, then drops back (an escape); 2 stays put
    rng = np.random.default_rng(3)
    t, frames, got = 0.0, [], []
    unit = v / np.linalg.norm(v)
    for tick in range(150):
        t += 0.02 + 0.004 * rng.standard_normal()  # mocap intervals are not exactly 1 / rate
        r_t = r0 + v * t
        g = pos0.copy()
        g[0] = r_t + 0.3 * unit
        g[1] = r_t + (0.5 if tick < 20 else 0.9) * np.array([-unit[1], unit[0]])
        chasing = np.array([True, tick >= 0, False])[:, None]
        assert np.array_equal(ref.intruder(t)[0], r_t)  # bit for bit
        evs = ref.update(t, g, np.zeros((N, 2)), np.ones(N, bool), chasing[:, 0])
        assert all("intruder" not in e.data for e in evs)
        got += _referee_events(evs, tick)
        frames.append((tick, t, g, np.ones(N, bool), chasing, r_t[None, :]))
    want, outcomes = bookkeeping(sc, frames)
    assert got == want
    kinds = [e[0] for e in got]
    assert kinds.count("capture") == 1 and kinds.count("escape") == 1
    s = ref.summary()
    assert {"captured", "capturer", "t_capture_s", "closest_approach_m", "closest_to_origin_m",
            "encounters", "pursuers", "gamma", "alpha", "intruder_id"} <= set(s)
    assert s["captured"] and s["capturer"] == 0 and s["intruder_id"] == INTRUDER_ID
    assert s["t_capture_s"] == outcomes[0]["t_capture_s"]
    assert 1.5 <= s["t_capture_s"] <= 1.6  # capture_hold_s after the first frame
    assert s["closest_approach_m"] == pytest.approx(0.3)
    assert s["captured_count"] == 1 and len(s["intruders"]) == 1
    assert s["intruders"][0] == {"id": INTRUDER_ID, "strategy": "straight", "captured": True,
                                 "capturer": 0, "t_capture_s": s["t_capture_s"],
                                 "closest_approach_m": s["closest_approach_m"]}


def test_the_evasive_intruder_senses_only_tracked_guardians_in_its_range():
    """Straight while every tracked guardian is farther than sense_range (here 0.5 m, not
    rho_a = 0.6 m): guardian 0 is 0.55 m from its line, guardian 1 0.1 m from it, untracked;
    once 1 is tracked the intruder turns away at the next frame, as Intruders.step does over
    each frame's own interval from the previous frame's guardians."""
    sc = _scenario([dict(v_t=0.4, heading_deg=0.0, arrival_s=2.0, strategy="evasive",
                         sense_range=0.5)])
    pos0 = np.array([[0.0, 0.55], [0.0, -0.1], [0.0, -2.0]])
    vel0 = np.zeros((N, 2))
    ref = Referee.draw(sc, SEED, pos0, vel0, np.array([True, False, True]))
    fleet, state = draw_intruders(sc, SEED, None)
    r0, v = state.course.r0[0], state.course.v[0]
    assert np.array_equal(r0, [-0.8, 0.0]) and np.array_equal(v, [0.4, 0.0])
    t, t_prev, on_line, valid = 0.0, 0.0, [], np.array([True, False, True])
    for tick in range(120):
        t += (0.015, 0.025)[tick % 2]
        pos, _ = ref.intruders(t)
        state = fleet.step(state, t, pos0, vel0, valid, dt=t - t_prev)  # what it must be
        assert np.array_equal(pos, state.pos)
        on_line.append(bool(np.array_equal(pos[0], r0 + v * t)))
        if tick == 80:
            valid = np.array([True, True, True])  # guardian 1 is tracked from this frame
        ref.update(t, pos0, vel0, valid, np.zeros(N, bool))
        t_prev = t
    # 0.55 m > 0.5 m the whole way, and the untracked guardian 1 is never sensed
    assert all(on_line[:81]) and not any(on_line[81:])
    assert np.linalg.norm(ref.state.pos[0] - (r0 + v * t)) > 0.1


def test_faults_may_name_every_intruder_of_a_run():
    """In `mosquito run`'s context a body fault names any of the K intruders, and no more."""
    sc = _scenario(THREE)

    def plan(bodies):
        return plan_from_dict({"fault": [{"kind": "freeze", "bodies": bodies, "at_s": 1.0,
                                          "until_s": 2.0}]}, sc)

    assert plan([1, INTRUDER_ID + 2]).faults[0].bodies == (1, INTRUDER_ID + 2)
    with pytest.raises(ConfigError, match=r"1000\.\.1002"):
        plan([INTRUDER_ID + 3])


# ---- a flight with three intruders ----------------------------------------------------------


@pytest.fixture
def rig(swarm_name):

    motive = FakeMotive(command_port=0, multicast=False)
    boards, ports, threads = [], [], []
    for _ in range(N):
        port = PtyPort()
        board = FakeArduino(port, on_frame=lambda f: None)
        th = threading.Thread(target=board.run, daemon=True)
        th.start()
        boards.append(board)
        ports.append(port)
        threads.append(th)
    data = loopback_vehicles(motive, ports)
    scenario = _scenario(THREE)
    ep = endpoint()
    router = open_session(make_config("router", [], [ep]))
    client = open_session(make_config("client", [ep]))
    keys = Keys(swarm_name)
    station = Station(router, keys, scenario, vehicles_from_dict(data),
                      StationOptions(seed=SEED, duration_s=3.0, wait_agents=False))
    plant = Plant(motive)
    yield dict(station=station, client=client, keys=keys, scenario=scenario)
    plant.stop()
    station.close()
    for b, th, p in zip(boards, threads, ports, strict=True):
        b.stop()
        th.join(2)
        p.close()
    motive.close()
    client.close()
    router.close()


def test_a_flight_with_three_intruders(rig):
    st, client, keys, sc = rig["station"], rig["client"], rig["keys"], rig["scenario"]
    k = 3
    bodies: dict[int, dict[int, tuple]] = {}  # tick -> body id -> (t, kind, pos, vel, valid)
    clocks, events, lock = [], [], threading.Lock()

    def on_pose(s):
        pc = decode("pose", s.payload.to_bytes())
        with lock:
            row = bodies.setdefault(pc.tick, {})
            for m, i in enumerate(pc.ids):
                row[int(i)] = (pc.t, pc.kinds[m], pc.positions[m].copy(),
                               pc.velocities[m].copy(), bool(pc.valid[m]))

    subs = [client.declare_subscriber(keys.pose_all(), on_pose),
            client.declare_subscriber(keys.clock(), lambda s: clocks.append(
                decode("clock", s.payload.to_bytes()))),
            client.declare_subscriber(keys.event_all(), lambda s: events.append(
                decode("event", s.payload.to_bytes())))]
    pubs = {i: client.declare_publisher(keys.cmd(i)) for i in range(N)}
    stop = threading.Event()

    def guardians():  # guardian i pursues intruder INTRUDER_ID + i from the start, throughout
        tick = 0
        while not stop.wait(0.02):
            tick += 1
            for i in range(N):
                pubs[i].put(encode(Command(
                    id=i, tick=tick, t=0.0, acc=(0.0, 0.0), phase=int(Phase.PURSUIT),
                    target=INTRUDER_ID + i, inputs=(), known_in=(), target_in=None,
                    param_seq=0, h_des=None)))

    commander = threading.Thread(target=guardians, daemon=True)
    commander.start()
    st.open()
    runner = threading.Thread(target=st.run, daemon=True)
    runner.start()
    try:
        wait_for(lambda: any(e.kind == "run_end" for e in events), 20, "run_end")
    finally:
        stop.set()
        commander.join(2)
        st.stop()
        runner.join(5)
        for s in subs:
            s.undeclare()
    start = next(e for e in events if e.kind == "run_start").data
    end = next(e for e in events if e.kind == "run_end").data
    t0 = start["t0"]

    # every mission frame publishes every intruder, as Kind.INTRUDER; live lists guardians only
    ticks = sorted(tk for tk, row in bodies.items() if INTRUDER_ID in row)
    zero = next(tk for tk in sorted(bodies) if bodies[tk][0][0] == t0)  # the frame of t = 0
    g_prev = _guardians(bodies[zero])

    # mission_start: the first intruder as before, then each one: the simulator's draws aimed
    # at the guardians measured at t = 0
    _, want0 = draw_intruders(sc, SEED, g_prev[0])
    assert np.allclose(want0.course.r0, [h[:2] for h in HOVER] + np.array(
        [[0.0, -0.64], [-1.0, 0.1], [-1.5, 0.0]]), atol=1e-6)
    assert [d["id"] for d in start["intruders"]] == [INTRUDER_ID + j for j in range(k)]
    assert [d["strategy"] for d in start["intruders"]] == ["straight", "evasive", "straight"]
    assert start["intruder_r0"] == start["intruders"][0]["r0"]
    r0 = np.array([d["r0"] for d in start["intruders"]])
    v = np.array([d["v"] for d in start["intruders"]])
    assert np.array_equal(r0, want0.course.r0) and np.array_equal(v, want0.course.v)
    assert len(ticks) > 100 and ticks == list(range(ticks[0], ticks[-1] + 1))
    for tk in ticks:
        row = bodies[tk]
        assert set(row) == {*range(N), *range(INTRUDER_ID, INTRUDER_ID + k)}
        assert all(row[INTRUDER_ID + j][1] == Kind.INTRUDER for j in range(k))
    assert all(c.live == (0, 1, 2) for c in clocks if c.tick in set(ticks))

    # the intruders' motion, re-derived: straight ones are r0 + v t to the bit; the evasive
    # one is Intruders.step over each frame's interval from the previous frame's guardians
    fleet = Intruders.of(sc)
    state, t_state = want0, 0.0
    frames, on_line, sensed = [], [], []
    for tk in ticks:
        row = bodies[tk]
        t = row[0][0] - t0
        g, gv, valid = _guardians(row)
        sensed.append(t > t_state and bool(np.any(
            np.linalg.norm(g_prev[0] - state.pos[1], axis=1) <= SENSE)))
        if t > t_state:
            state = fleet.step(state, t, *g_prev, dt=t - t_state)
            t_state = t
        pub = np.array([row[INTRUDER_ID + j][2] for j in range(k)])
        assert np.allclose(pub, state.pos, rtol=0, atol=1e-12), tk
        for j in (0, 2):
            assert np.array_equal(pub[j], r0[j] + v[j] * t)
        on_line.append(bool(np.array_equal(pub[1], r0[1] + v[1] * t)))
        frames.append((tk, t, g, valid, np.eye(N, k, dtype=bool), pub))
        g_prev = (g, gv, valid)
    # the evasive intruder is exactly on its line until a guardian comes within 0.9 m of it
    first = sensed.index(True)
    assert first >= 5 and all(on_line[:first]) and not any(on_line[first:])
    assert np.linalg.norm(pub[1] - (r0[1] + v[1] * t)) > 0.2

    # the referee's events and per-intruder captures are the bookkeeping's on these frames
    want_events, outcomes = bookkeeping(sc, frames)
    got = [(e.kind, e.data["frame"], e.data["guardian"], e.data["intruder"] - INTRUDER_ID)
           for e in events if e.kind in REFEREE_KINDS]
    assert got == want_events
    assert ("capture", 0, 0) in {(e[0], e[2], e[3]) for e in got}
    assert ("escape", 2, 2) in {(e[0], e[2], e[3]) for e in got}
    per = end["intruders"]
    assert [o["id"] for o in per] == [INTRUDER_ID + j for j in range(k)]
    for o, w in zip(per, outcomes, strict=True):
        assert (o["captured"], o["capturer"], o["t_capture_s"]) == (
            w["captured"], w["capturer"], w["t_capture_s"])
    assert end["captured_count"] == sum(w["captured"] for w in outcomes) == 1
    assert end["captured"] and end["capturer"] == 0  # the first intruder's, as before
    assert 1.5 <= end["t_capture_s"] <= 1.7
    assert per[1]["closest_approach_m"] > 0.6  # it fled before guardian 1 had it in rho_a


def _guardians(row):
    pos = np.array([row[i][2] for i in range(N)])
    vel = np.array([row[i][3] for i in range(N)])
    valid = np.array([row[i][4] for i in range(N)])
    return pos, vel, valid

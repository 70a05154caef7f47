"""The whole chain without hardware: `mosquito hil` against the plain simulation.

plant -> fake Motive (NatNet 4.1, UDP) -> ground station -> guardian processes -> ground station
-> ptys -> fake Arduinos -> PPM -> plant, every box a real process. The scenario is the testbed
(five vehicles, 170 ms actuation delay, Section IV) with an intruder at v_T = 0.7 m/s on a line
through guardian 1's start position, passing it at t = 0.6 s, and collision avoidance reaching
rho_avoid = 0.6 m (= rho_a) instead of the testbed's 2.0 m: with 2.0 m in a 3 x 3 m volume the
outcome hinged on 20 ms of latency, which made a comparison with the plain simulation a coin
toss.

The premise is checked below, not assumed: the plain simulation (`simulator.batch`, the world's
draws and rules) must capture with the same guardian at the same time (within a quarter of the
tolerance) for every actuation delay from 170 to 300 ms and under acceleration noise of
0.6 m/s^2 per axis, 32 realisations each, from the same initial conditions: the HIL loop's extra
latency and its jitter (PPM frame and plant step quantisation, a few ms of software, the
machine's stalls) must then not change it. An earlier scenario (v_T = 1 m/s through guardian 0,
seed 3) passed a check over constant delays only; under jitter its capturer met the intruder at
a closest approach of 0.30-0.42 m against rho_p = 0.4 m, and 59 % of the noisy realisations
captured more than 0.25 s late (the HIL test failed 1 run in 3, capture at 3.1-3.3 s instead of
2.2 s). This one captures at 1.54 s in every realisation, and in every HIL run tried.

Tolerance: same outcome, same capturer, capture time within 0.5 s of the simulation's; the
swarm moves (mean speed at least half the simulation's) and stays where the simulation's swarm
stays: the farthest a guardian gets from O before it pursues is within 0.75 m of the
simulation's (1.78 m here; latency widens the orbits - 2.4 m at 0.3 s delay - and the HIL adds
some, more on a loaded machine).
"""

from __future__ import annotations

import json

import numpy as np

from agent.config import load_scenario, scenario_toml, with_overrides
from agent.control import law_params
from agent.controller import Bodies, MemoryState, decide
from agent.perception import Phase
from simulator.batch import Trials, initial_trials, run_batch, simulate
from simulator.model import WorldModel

SEED = 1
T_TOL = 0.5
R_TOL = 0.75


def assert_robust_capture(scenario, ref, k=32):
    """The same capture (guardian, time within T_TOL / 4) from the same initial conditions for
    every delay from 0.17 to 0.30 s and under 0.6 m/s^2 of acceleration noise (k draws each)."""
    one = initial_trials(scenario, np.array([SEED]))
    same = Trials(np.arange(100, 100 + k), *(np.repeat(getattr(one, f), k, axis=0)
                                             for f in ("pos", "vel", "r0", "v_t")))
    for delay in (0.17, 0.2, 0.24, 0.28, 0.3):
        noisy = with_overrides(scenario, {"vehicle.delay_s": delay, "vehicle.accel_noise": 0.6})
        o = simulate(noisy, same)
        ok = (o.captured & (o.capturer == ref.capturer[0])
              & (np.abs(o.t_capture - ref.t_capture[0]) <= T_TOL / 4))
        assert ok.all(), (delay, o.capturer[~ok], o.t_capture[~ok])


def reference_swarm(scenario, seed):
    """The plain simulation's swarm: the farthest any guardian got from O before it pursued,
    and the mean speed over guardians and ticks (the world's model, each guardian's decide)."""
    m = WorldModel(scenario, seed)
    n, law = scenario.swarm.n, law_params(scenario)
    memory, pursued, r_max, speeds = [MemoryState()] * n, np.zeros(n, bool), 0.0, []
    for _ in range(scenario.ticks):
        pos, vel = m.bodies()
        bodies = Bodies(m.ids, m.kinds, pos, vel)
        cmds, chase = {}, {}
        for i in range(n):
            d = decide(i, bodies, memory[i], scenario, law)
            cmds[i], memory[i] = d.acc, d.state
            if d.phase == Phase.PURSUIT:
                pursued[i], chase[i] = True, d.state.target
        r = np.hypot(*m.vehicles.pos.T)
        r_max = max(r_max, float(r[~pursued].max(initial=0.0)))
        speeds.append(float(np.hypot(*m.vehicles.vel.T).mean()))
        m.step(cmds, chase)
    return r_max, float(np.mean(speeds))


def test_hil_loop_captures_as_the_simulation_does(procs, tmp_path):
    scenario = with_overrides(load_scenario("testbed"), {
        "name": "hil-test", "seed": SEED, "intruder.v_t": 0.7, "intruder.aim": "guardian",
        "intruder.aim_guardian": 1, "intruder.arrival_s": 0.6, "timing.duration_s": 5.0,
        "gains.rho_avoid": 0.6})
    path = tmp_path / "hil-test.toml"
    path.write_text(scenario_toml(scenario))
    ref = run_batch(scenario, np.array([SEED]))
    assert ref.captured[0]  # the premise of this test: a capture that latency does not change
    assert_robust_capture(scenario, ref)
    r_ref, v_ref = reference_swarm(scenario, SEED)

    record = tmp_path / "hil.mcap"
    p = procs.start(["agent.cli", "hil", "--scenario", str(path), "--seed", str(SEED),
                     "--json", "--logs", str(tmp_path / "logs"), "--record", str(record)],
                    text=True)
    out, err = p.communicate(timeout=180)
    assert p.returncode == 0, err[-3000:]
    s = json.loads(out.strip().splitlines()[-1])
    brief = {k: s.get(k) for k in ("captured", "capturer", "t_capture_s", "mean_speed_mps",
                                   "max_radius_swarming_m", "latency", "natnet", "station",
                                   "arduino_drops", "hil")}
    print(json.dumps(brief, indent=1))  # shown by pytest when an assertion fails
    print(err[-4000:])

    assert s["mission_started"] and s["reason"] == "done"
    assert s["captured"] == bool(ref.captured[0])
    assert s["capturer"] == int(ref.capturer[0])
    assert abs(s["t_capture_s"] - float(ref.t_capture[0])) <= T_TOL, (s["t_capture_s"],
                                                                      ref.t_capture[0])
    # the guardians swarm: they move, and stay where the simulated swarm stays
    assert s["mean_speed_mps"] >= 0.5 * v_ref
    assert s["max_radius_swarming_m"] <= r_ref + R_TOL, (s["max_radius_swarming_m"], r_ref)
    # the chain was clean: no NatNet drops, no serial errors, no frame lost at the Arduinos
    assert s["natnet"].get("dropped", 0) == 0 and s["natnet"]["frames"] > 200
    assert s["station"].get("serial_errors", 0) == 0
    assert all(v == 0 for v in s["arduino_drops"].values())
    assert s["latency"]["n"] >= 5 * 200  # a command per vehicle per frame, nearly
    assert s["hil"]["plant"]["ppm"] > 0
    assert all(code in (0, -2, 130) for code in s["hil"]["exit_codes"].values()), s["hil"]
    # everything the ground station received and sent is on Zenoh: the recorder has it
    from mcap.reader import make_reader

    with open(record, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[cid].topic.split("/", 2)[2]: n
              for cid, n in summary.statistics.channel_message_counts.items()}
    for vid in range(5):
        assert counts[f"gs/natnet/{vid}"] > 200 and counts[f"gs/serial/{vid}"] > 200
        assert counts[f"cmd/{vid}"] > 100
    assert counts["event/run_start"] == 1
    # one capture event per guardian that captured (the referee latches each), the first one
    # the capturer's: a second pursuer may also hold the intruder for capture_hold_s
    from logs.run import Run

    captures = [e for e in Run.open(record).events if e.kind == "capture"]
    who = [e.data["guardian"] for e in captures]
    assert len(who) == counts["event/capture"] and len(set(who)) == len(who) >= 1, who
    assert min(captures, key=lambda e: e.t).data["guardian"] == s["capturer"]
    assert s["record"]["received"] == s["record"]["written"]


def test_the_fakes_follow_the_stations_fault_announcements(swarm_name):
    """`FaultFollower`: the station's `event/fault` (src "gs") over a real Zenoh session, as
    the Fault it announces; another source's faults are ignored, malformed ones counted."""
    import argparse
    import threading

    from agent.faults import Fault
    from agent.keys import Keys
    from agent.messages import Event, encode
    from agent.transport import make_config, open_session
    from ground_station.hil.inject import FaultFollower
    from tests.support import endpoint, wait_for

    ep = endpoint()
    router = open_session(make_config("router", [], [ep]))
    got, lock = [], threading.Lock()

    def on_fault(fault, phase):
        with lock:
            got.append((fault, phase))

    args = argparse.Namespace(swarm=swarm_name, connect=[ep], listen=[], zenoh_config=None)
    follower = FaultFollower(args, on_fault)
    try:
        pub = router.declare_publisher(Keys(swarm_name).event("fault"))
        unplug = Fault(index=3, kind="serial_unplug", start=50, end=60, vehicles=(1,),
                       at_s=1.0, until_s=1.2)

        def event(data, src="gs"):
            return encode(Event(kind="fault", tick=-1, t=2.0, src=src, data=data))

        def first():  # re-sent until the subscription has reached the router
            pub.put(event(unplug.event_data("start")))
            return got
        wait_for(first, 30, "the first announcement")
        other = Fault(index=4, kind="freeze", start=0, end=9, bodies=(0,))
        pub.put(event(other.event_data("start"), src="world"))  # not the station's: ignored
        pub.put(b"\x93not an event")
        pub.put(event({"fault": "serial_unplug", "phase": "start"}))  # no index
        pub.put(event(unplug.event_data("middle")))
        pub.put(event(unplug.event_data("end")))
        wait_for(lambda: got[-1][1] == "end", 30, "the end")
        # a window the mission outlives: run_end ends it
        freeze = Fault(index=5, kind="freeze", start=0, end=9, bodies=(2,), at_s=9.0,
                       until_s=99.0)
        pub.put(event(freeze.event_data("start")))
        wait_for(lambda: got[-1] == (freeze, "start"), 30, "the freeze")
        router.put(Keys(swarm_name).event("run_end"),
                   encode(Event(kind="run_end", tick=-1, t=9.5, src="gs", data={})))
        wait_for(lambda: got[-1] == (freeze, "end"), 30, "the freeze ended by run_end")
    finally:
        follower.close()
        router.close()
    assert {(f, p) for f, p in got} == {(unplug, "start"), (unplug, "end"), (freeze, "start"),
                                        (freeze, "end")}
    assert [p for _, p in got].count("end") == 2 and not follower.open
    assert follower.drops.counts["dropped_malformed"] == 3

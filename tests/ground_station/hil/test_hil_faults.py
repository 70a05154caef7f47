"""Ground-station faults through the whole HIL chain: `mosquito hil --faults FILE --record`.

One flight of three vehicles (fake Motive + plant, ground station, three guardian processes,
three fake Arduinos on ptys behind stable paths, the recorder) with every ground fault at its
own time, on its own vehicle, so they do not interfere; the station announces each fault, the
fakes inject it at the source (`agent.faults`, context "hil"), and each test below reads one
family back from the MCAP and from what the fakes printed (logs dir):

- the schedule: an `event/fault` start (and end) per fault, and the schedule in the metadata;
- the station's detection: `mocap_fault`, `natnet_fault`, `serial_fault`, `failsafe` events;
- the vehicle's side: the faulted vehicle's fake Arduino got the failsafe sticks within
  `mocap.timeout_s` plus a watchdog period plus `STALL_S`, timed from the moment the fake
  Motive applied the fault (both clocks are CLOCK_MONOTONIC of this machine), while the others
  kept getting commands, and it flew on commands again after the fault's end.

Costs one flight of about 30 s (wall) for all families.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from agent.config import load_scenario, scenario_toml, with_overrides
from agent.faults import plan_from_dict
from ground_station import sticks
from ground_station.framing import FrameType
from ground_station.vehicles import load_vehicles
from logs.reader import open_log
from tests import runs
from tests.support import ROOT, Procs

N = 3
MISSION_S = 15.5
FAULTS = """
[[fault]]
kind = "freeze"
bodies = [0]
at_s = 1.0
until_s = 2.0

[[fault]]
kind = "body_missing"
bodies = [1]
at_s = 2.5
until_s = 3.5

[[fault]]
kind = "body_untracked"
bodies = [2]
at_s = 4.0
until_s = 5.0

[[fault]]
kind = "serial_unplug"
vehicles = [0]
at_s = 5.5
until_s = 6.5

[[fault]]
kind = "arduino_reset"
vehicles = [1]
at_s = 7.5

[[fault]]
kind = "frames_lost"
fraction = 0.5
seed = 1
at_s = 8.5
until_s = 9.5

[[fault]]
kind = "frames_burst"
burst = 3
at_s = 10.0
until_s = 11.0

[[fault]]
kind = "motive_restart"
at_s = 11.5
down_s = 1.0
"""
FREEZE, MISSING, UNTRACKED, UNPLUG, RESET, LOST, BURST, RESTART = range(8)

STALL_S = 0.35
"""slack for machine stalls on the way from the fault to the vehicle: the fake Motive, the
station (its NatNet, watchdog and command threads) and the fake Arduino are three processes, and
a loaded 2-core machine stalls any of them 20-150 ms every few seconds"""
RECOVER_S = 3.0
"""after a fault's end, the vehicle flies on commands again within this long (a body back: the
next command; a replug: the station reopens every 0.5 s, READY, config, arm; a restarted
Motive: the station reconnects after 0.5-1 s of silence)"""
GAP_S = 0.4
"""the longest a vehicle that is not faulted goes without a frame: the station never blocks on
another vehicle's link (a blocked write would wait its 0.5 s write timeout, at every frame)"""


@dataclass
class Flight:
    summary: dict
    events: list
    """every recorded Event"""
    motive: list[dict]
    """the fake Motive's JSON lines"""
    boards: list[list[dict]]
    """each fake Arduino's JSON lines"""
    failsafe: list[tuple[int, ...]]
    """each vehicle's failsafe sticks (the vehicles file's)"""
    plan: object
    record: Path

    def station(self, kind: str, **match) -> list:
        """The station's events of `kind` whose data has every `match` item."""
        return [e for e in self.events if e.kind == kind and e.src == "gs"
                and all(e.data.get(k) == v for k, v in match.items())]

    def source(self, index: int, phase: str, vid: int | None = None) -> float:
        """When a fake applied the start or end of fault `index` [monotonic s]."""
        lines = self.motive if vid is None else self.boards[vid]
        hits = [x for x in lines if x.get("event") == "fault" and x.get("index") == index
                and x.get("phase") == phase]
        assert hits, f"no {phase} of fault {index} at the source"
        return hits[0]["mono"]

    def frames(self, vid: int, t0: float = 0.0, t1: float = float("inf"), ftype=None):
        """The frames vehicle `vid`'s Arduino decoded in [t0, t1] (channels frames by default)."""
        want = FrameType.CHANNELS if ftype is None else ftype
        return [x for x in self.boards[vid] if "seq" in x and x["type"] == want
                and t0 <= x["mono"] <= t1]

    def is_failsafe(self, vid: int, frame: dict) -> bool:
        return tuple(frame["channels"]) == self.failsafe[vid]

    def first_failsafe(self, vid: int, t0: float) -> float:
        hit = next((x["mono"] for x in self.frames(vid, t0) if self.is_failsafe(vid, x)), None)
        assert hit is not None, f"vehicle {vid} never got failsafe sticks after {t0}"
        return hit

    def flying_again(self, vid: int, t0: float) -> float:
        """The first commanded (not failsafe) frame vehicle `vid` got after `t0`."""
        hit = next((x["mono"] for x in self.frames(vid, t0) if not self.is_failsafe(vid, x)),
                   None)
        assert hit is not None, f"vehicle {vid} never flew on commands again after {t0}"
        return hit

    def board_following(self, vid: int, t0: float) -> float:
        """When vehicle `vid`'s Arduino left its failsafe (followed the host) after `t0`."""
        hit = next((x["mono"] for x in self.boards[vid] if x.get("event") == "failsafe"
                    and not x["on"] and x["mono"] >= t0), None)
        assert hit is not None, f"vehicle {vid}'s Arduino never followed the host after {t0}"
        return hit

    def others_flew_on(self, vid: int, t0: float, t1: float) -> None:
        """Every other vehicle got commands through [t0, t1]: frames without a long gap,
        nearly all of them commands (a machine stall of the fake Motive longer than
        mocap.timeout_s sends every vehicle to failsafe for a moment, rightly)."""
        for other in set(range(N)) - {vid}:
            got = self.frames(other, t0, t1)
            commanded = [x for x in got if not self.is_failsafe(other, x)]
            assert len(commanded) >= 0.75 * len(got) > 0, (other, len(commanded), len(got))
            stamps = [t0] + [x["mono"] for x in got] + [t1]
            gap = max(b - a for a, b in zip(stamps, stamps[1:], strict=False))
            assert gap < GAP_S, (other, gap)


def _lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.startswith("{")]


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Flight:
    tmp = tmp_path_factory.mktemp("hil-faults")
    scenario = with_overrides(load_scenario("testbed"), {
        "name": "hil-faults", "swarm.n": N, "seed": 2, "timing.duration_s": MISSION_S})
    sc_path, faults, logs = tmp / "hil-faults.toml", tmp / "faults.toml", tmp / "logs"
    sc_path.write_text(scenario_toml(scenario))
    faults.write_text(FAULTS)
    record = tmp / "hil.mcap"
    procs = Procs()
    try:
        p = procs.start(["agent.cli", "hil", "--scenario", str(sc_path), "--faults", str(faults),
                         "--no-intruder", "--json", "--logs", str(logs), "--record",
                         str(record)], text=True)
        out, err = p.communicate(timeout=240)
    finally:
        procs.close()
    print(err[-4000:])  # shown by pytest when a test fails
    assert p.returncode == 0, err[-3000:]
    summary = json.loads(out.strip().splitlines()[-1])
    vcfg = load_vehicles(logs / "vehicles.toml")
    return Flight(summary=summary, events=runs.events(record), motive=_lines(logs / "plant.out"),
                  boards=[_lines(logs / f"arduino{i}.out") for i in range(N)],
                  failsafe=[tuple(sticks.failsafe_channels(v.sticks)) for v in vcfg.vehicles],
                  plan=plan_from_dict(tomllib.loads(FAULTS), scenario, context="hil"),
                  record=record)


def _bound() -> float:
    """Fault at the source -> failsafe sticks at the Arduino: mocap.timeout_s, one watchdog
    period, and STALL_S (the testbed's 0.1 s and 25 Hz)."""
    v = load_vehicles("testbed")
    return v.mocap.timeout_s + 1.0 / v.serial.keepalive_hz + STALL_S


def test_a_bad_faults_file_is_refused_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[fault]]\nkind = "drop"\nagents = [0]\nat_s = 1.0\nuntil_s = 2.0\n')
    r = subprocess.run([sys.executable, "-m", "agent.cli", "hil", "--scenario", "testbed",
                        "--faults", str(bad), "--logs", str(tmp_path / "logs")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "bad.toml: fault 0 (drop): `mosquito hil --faults` cannot apply it" in r.stderr
    assert not list((tmp_path / "logs").glob("*.out"))  # nothing was started


def test_the_schedule_is_announced_and_in_the_metadata(flight):
    s = flight.summary
    assert s["mission_started"] and s["hil"]["faults"] == 8, s.get("hil")
    announced = [(e.data["index"], e.data["phase"]) for e in flight.station("fault")]
    due = [(f.index, p) for f in flight.plan.faults
           for p in (("start", "end") if f.has_end else ("start",))]
    assert sorted(announced) == sorted(due)
    for e in flight.station("fault"):  # at its mission time, with what the fakes need
        f = flight.plan.faults[e.data["index"]]
        want = f.event_data(e.data["phase"])
        assert {k: e.data.get(k) for k in want} == want
        due = f.at_s if e.data["phase"] == "start" else f.until_s
        assert e.data["t"] == pytest.approx(due)
        assert abs(e.data["mission_t"] - due) <= STALL_S + 0.2, (f, e.data)  # frames' clock
    schedule = json.loads(open_log(flight.record).require_run().raw["faults"])
    assert schedule == flight.plan.describe()
    # every fault reached the source: the fakes' start lines
    for f in flight.plan.faults:
        vid = f.vehicles[0] if f.vehicles else None
        flight.source(f.index, "start", vid)


@pytest.mark.parametrize("index, vid, seen", [(FREEZE, 0, "frozen"), (MISSING, 1, "missing"),
                                              (UNTRACKED, 2, "untracked")])
def test_a_faulted_body_sends_its_vehicle_to_failsafe_and_back(flight, index, vid, seen):
    t0, t1 = flight.source(index, "start"), flight.source(index, "end")
    rb = vid + 1
    start = flight.station("mocap_fault", vid=vid, fault=seen, phase="start")
    end = flight.station("mocap_fault", vid=vid, fault=seen, phase="end")
    assert len(start) == 1 and len(end) == 1, (start, end)
    assert start[0].data["rigid_body"] == rb
    on = flight.station("failsafe", vid=vid, on=True, reason="mocap")
    assert on, f"no failsafe event for vehicle {vid}"
    # the vehicle's Arduino got failsafe sticks within the timeout (plus a period and stalls)
    took = flight.first_failsafe(vid, t0) - t0
    print(f"{seen}: failsafe sticks {took * 1e3:.0f} ms after the source")
    assert took <= _bound(), took
    # nobody else was affected, and it flies on commands again once the body is back
    flight.others_flew_on(vid, t0, t1)
    assert not [e for e in flight.station("mocap_fault", phase="start") if e.data["vid"] != vid
                and e.data["fault"] == seen]
    assert flight.flying_again(vid, t1) - t1 <= RECOVER_S
    assert flight.station("failsafe", vid=vid, on=False)


def test_frames_lost_are_counted_as_the_source_lost_them(flight):
    end = [x for x in flight.motive if x.get("index") == LOST and x.get("phase") == "end"][0]
    lost = end["lost_frames"]
    assert 10 < len(lost) < 40  # half of a second's 50 frames
    seen = [e for e in flight.station("natnet_fault", fault="frames_lost")
            if lost[0] <= e.data["frame"] <= lost[-1] + 10]
    assert sum(e.data["count"] for e in seen) == len(lost), ([e.data for e in seen], lost)
    # as many gaps as runs of consecutive lost frames (an event may sum several gaps)
    runs_of = 1 + sum(1 for a, b in zip(lost, lost[1:], strict=False) if b != a + 1)
    assert sum(e.data.get("gaps", 1) for e in seen) == runs_of


def test_bursts_are_detected_with_their_size(flight):
    lines = [x for x in flight.motive if x.get("index") == BURST]
    k0, k1 = lines[0]["frame"], lines[-1]["frame"]  # the frames of the window
    sent = lines[-1]["bursts"]
    assert len(sent) >= 10 and all(n <= 3 for n in sent)
    seen = [e for e in flight.station("natnet_fault", fault="burst")
            if k0 <= e.data["frame"] <= k1 + 3]
    sized = [e for e in seen if e.data["count"] == 3]
    # bursts of three seen with their size: every one on a quiet machine (17 of 17 here), at
    # least a third on a loaded one, where the fake Motive may lose the CPU between two
    # datagrams of a burst (the station times datagrams by the kernel's receive stamps, so
    # its own stalls do not split or merge them)
    assert len(sized) >= sent.count(3) / 3, ([e.data for e in seen], sent)


def test_a_motive_restart_is_detected_and_every_vehicle_recovers(flight):
    t0, t1 = flight.source(RESTART, "start"), flight.source(RESTART, "end")
    assert 0.9 <= t1 - t0 <= 1.0 + STALL_S  # down for down_s
    restarts = flight.station("natnet_fault", fault="server_restart")
    assert len(restarts) == 1, [e.data for e in restarts]
    plant = flight.summary["hil"]["plant"]
    assert plant["restarts"] == 1 and plant["connects"] >= 2  # the station connected again
    for vid in range(N):  # Motive down: every vehicle to failsafe, then back on commands
        assert flight.first_failsafe(vid, t0) - t0 <= _bound()
        assert flight.flying_again(vid, t1) - t1 <= RECOVER_S


def test_poses_on_the_wire_stay_monotonic_across_the_restart(flight):
    from agent.messages import decode

    seen = []
    for _topic, _args, msg in open_log(flight.record).wire_messages(("pose",)):
        pc = decode("pose", msg.data)
        seen.append((pc.tick, pc.t))
    per_tick = sorted(set(seen))
    ticks = [k for k, _ in per_tick]
    times = [t for _, t in per_tick]
    assert len(ticks) == len(set(ticks)), "a tick published with two times"
    assert times == sorted(times), "mocap time went back on the wire"
    assert ticks[-1] > 600


def test_an_unplugged_link_is_reopened_and_the_others_fly_on(flight):
    vid = 0
    t0, t1 = flight.source(UNPLUG, "start", vid), flight.source(UNPLUG, "end", vid)
    kinds = [e.data["fault"] for e in flight.station("serial_fault", vid=vid)]
    assert kinds[:2] == ["unplugged", "replugged"], kinds
    assert not [e for e in flight.station("serial_fault") if e.data["vid"] != vid
                and e.data["fault"] in ("unplugged", "replugged")]
    flight.others_flew_on(vid, t0, t1)
    # replugged: the board booted disarmed; the station configured its failsafe values and
    # armed it again before flying it
    assert not flight.frames(vid, t0 + 0.05, t1)  # nothing reached an unplugged board
    config = flight.frames(vid, t1, ftype=FrameType.CONFIG)
    arm = [x for x in flight.frames(vid, t1, ftype=FrameType.ARM) if x["channels"] == [1]]
    assert config and arm and tuple(config[0]["channels"]) == flight.failsafe[vid]
    assert config[0]["mono"] <= arm[0]["mono"]
    assert flight.flying_again(vid, arm[0]["mono"]) - t1 <= RECOVER_S
    assert flight.board_following(vid, arm[0]["mono"]) - t1 <= RECOVER_S


def test_an_arduino_reset_is_seen_and_the_vehicle_rearmed(flight):
    vid = 1
    t0 = flight.source(RESET, "start", vid)
    seen = flight.station("serial_fault", vid=vid, fault="arduino_reset")
    assert len(seen) == 1, [e.data for e in flight.station("serial_fault")]
    config = flight.frames(vid, t0, ftype=FrameType.CONFIG)
    arm = [x for x in flight.frames(vid, t0, ftype=FrameType.ARM) if x["channels"] == [1]]
    assert config and arm and tuple(config[0]["channels"]) == flight.failsafe[vid]
    assert config[0]["mono"] - t0 <= 1.0  # the station noticed within a second
    assert config[0]["mono"] <= arm[0]["mono"]
    assert flight.flying_again(vid, arm[0]["mono"]) - t0 <= RECOVER_S
    # the board itself was in failsafe from the reset until re-armed
    fs = [x for x in flight.boards[vid] if x.get("event") == "failsafe"
          and x["mono"] >= t0 - 0.01]
    assert fs and fs[0]["on"] is True
    assert flight.board_following(vid, arm[0]["mono"]) - t0 <= RECOVER_S
    flight.others_flew_on(vid, t0, t0 + 1.0)

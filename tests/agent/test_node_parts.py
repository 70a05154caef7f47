"""The agent runtime's pure parts: wire validation, cells, tick assembly, live parameters."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent import wire
from agent.assembly import TickAssembler, usable_bodies
from agent.config import load_scenario
from agent.control import law_params
from agent.errors import ConfigError, WireError
from agent.live import LiveParams, law_params_for


def _cell(tick, cell, ids=(0,), valid=()):
    n = len(ids)
    return wire.PoseCell.build("world", tick, tick * 0.02, cell, ids, [0] * n,
                               np.arange(2 * n, dtype=float).reshape(n, 2), np.zeros((n, 2)),
                               valid)


@given(st.floats(0, 1, exclude_max=True), st.floats(0, 1, exclude_max=True),
       st.floats(0.01, 1.0), st.integers(-5, 5), st.integers(-5, 5))
def test_the_3x3_block_covers_every_disk_up_to_the_cell_width(fx, fy, frac, cx, cy):
    size = 1.25
    center = np.array([(cx + fx) * size, (cy + fy) * size])
    disk = wire.cells_for_disk(center, frac * size, size)
    cell = wire.cell_of(center, size)  # (cx, cy) up to rounding at the far border
    assert abs(cell[0] - cx) <= 1 and abs(cell[1] - cy) <= 1
    assert cell in disk and disk <= wire.neighbourhood(cell)


def test_cells_for_disk_is_exact_at_corners():
    # the disk reaches across the border in x but not the diagonal corner cell
    disk = wire.cells_for_disk(np.array([0.9, 0.5]), 0.2, 1.0)
    assert disk == {(0, 0), (1, 0)}
    assert wire.cells_for_disk(np.array([0.95, 0.95]), 0.1, 1.0) == {
        (0, 0), (1, 0), (0, 1), (1, 1)}


def test_round_trip_is_bit_exact_and_keys_parse():
    k = wire.Keys("s-1")
    c = _cell(3, (-2, 5), ids=(1, 4))
    assert wire.decode("pose", wire.encode(c)) == c
    assert k.pose_cell(k.pose(-2, 5)) == (-2, 5)
    assert k.pose_cell(k.cmd(3)) is None and k.pose_cell("mosquito/other/pose/1/2") is None
    assert k.parse(k.alive("agent", 7)) == ("alive", ("agent", "7"))
    with pytest.raises(WireError):
        wire.Keys("bad/name")


@pytest.mark.parametrize("payload, reason", [
    (b"\xc1", "dropped_malformed"),
    (msgpack.packb([1, 2]), "dropped_malformed"),
    (msgpack.packb({"v": 99, "src": "w"}), "dropped_future_schema"),
    (msgpack.packb({"v": 1, "src": "w", "tick": 0, "t": 0.0, "cell": [0, 0], "ids": [0],
                    "kinds": [0], "pos": b"\0" * 8, "vel": b"\0" * 16}), "dropped_malformed"),
    (msgpack.packb({"v": 1, "src": "w", "tick": 0, "t": 0.0, "cell": [0, 0], "ids": [0],
                    "kinds": [0], "pos": np.array([math.nan, 0.0]).tobytes(),
                    "vel": b"\0" * 16}), "dropped_malformed"),
    (msgpack.packb({"v": 1, "src": "w", "tick": True, "t": 0.0, "cell": [0, 0], "ids": [],
                    "kinds": [], "pos": b"", "vel": b""}), "dropped_malformed"),
    (msgpack.packb({"v": 1, "src": "w", "tick": 0, "t": 0.0, "cell": [0, 0], "ids": [],
                    "kinds": [], "pos": b"", "vel": b"", "extra": 1}), "dropped_malformed"),
])
def test_bad_pose_payloads_are_dropped_and_counted(payload, reason):
    drops = wire.DropCounter()
    assert drops.decode_or_count("pose", payload) is None
    assert drops.counts[reason] == 1 and drops.counts["dropped_pose"] == 1
    assert drops.total == 1 and drops.last_error


def test_command_provenance_round_trips_including_live_gains():
    c = wire.Command(id=2, tick=9, t=0.18, acc=(0.5, -1.0), phase=1, target=1000,
                     inputs=((0, 0, 9), (1, 0, 9)), known_in=(1000,), target_in=None,
                     param_seq=7, h_des=-0.5, gains={"k_avoid": 1.5})
    assert wire.decode("cmd", wire.encode(c)) == c
    bad = msgpack.packb({**msgpack.unpackb(wire.encode(c)), "inputs": [[0, 0]]})
    with pytest.raises(WireError, match="inputs"):
        wire.decode("cmd", bad)


def test_fetch_parameters_round_trip_and_refuse_nonsense():
    text = wire.fetch_parameters(12, [(1, 2), (-3, 0)])
    params = dict(p.split("=") for p in text.split(";"))
    tick, cells, body = wire.parse_fetch_parameters({k: [v] for k, v in params.items()})
    assert (tick, cells, body) == (12, [(1, 2), (-3, 0)], None)
    assert wire.parse_fetch_parameters({"body": ["4"]}) == (None, [], 4)
    with pytest.raises(WireError):
        wire.parse_fetch_parameters({"tick": ["x"], "body": ["1"]})
    with pytest.raises(WireError):
        wire.parse_fetch_parameters({"tick": ["1"]})


def test_assembler_waits_for_late_cells_and_skips_to_the_newest_complete_tick():
    a = TickAssembler()
    sub = wire.neighbourhood((0, 0))
    clock = wire.Clock("world", 0, 0.0, ((0, 0), (1, 0), (5, 5)))  # (5, 5) not subscribed
    assert a.add_clock(clock, 0.0)
    assert a.ready(sub) is None and a.missing(0, sub) == {(0, 0), (1, 0)}
    a.add_cell(_cell(0, (0, 0)))
    assert a.ready(sub) is None
    a.add_cell(_cell(0, (1, 0)))
    assert a.ready(sub) == clock
    assert set(a.take(0)) == {(0, 0), (1, 0)}
    assert not a.add_cell(_cell(0, (0, 0)))  # stale now
    for k in (1, 2):
        a.add_clock(wire.Clock("world", k, 0.0, ((0, 0),)), 0.0)
        a.add_cell(_cell(k, (0, 0)))
    assert a.ready(sub).tick == 2
    a.take(2)
    assert a.skipped == 1 and not a.clocks and not a.frames


def test_untracked_bodies_are_left_out():
    bodies, dropped = usable_bodies([_cell(0, (0, 0), ids=(0, 1, 2), valid=(True, False, True)),
                                     _cell(0, (1, 0), ids=(3,))])
    assert list(bodies.ids) == [0, 2, 3] and dropped == {1}
    assert np.array_equal(bodies.pos[1], [4.0, 5.0])


def test_live_parameters_validate_and_rebuild_the_law():
    s = load_scenario("testbed")
    live = LiveParams.of(s)
    assert live.law(s) == law_params(s)
    live = live.applied(s, "h_des", -0.4, 5).applied(s, "k_avoid", 1.0, 6)
    law = law_params_for(s, live.h_des, dict(live.gains))
    assert law.h_des == -0.4 and law.k_avoid == 1.0
    assert law.u_center == pytest.approx(1.0 + 0.6 * 0.4)  # Section IV-B rule follows h_des
    with pytest.raises(ConfigError, match="eq. \\(3\\)"):
        live.applied(s, "c", 11.0, 7)  # c < u_max / rho_a = 10
    with pytest.raises(ConfigError, match="not newer"):
        live.applied(s, "b", 1.0, 6)
    with pytest.raises(ConfigError, match="cannot be changed live"):
        live.applied(s, "rho_avoid", 1.0, 8)


def test_the_agent_process_imports_only_the_agent_package():
    """It must run unchanged on a vehicle's onboard computer (DESIGN.md, Processes)."""
    import subprocess
    import sys

    code = ("import sys, agent.__main__, agent.node, agent.pose_server, agent.transport; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'simulator', 'logs', 'ground_station', 'matplotlib', 'mcap'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "[]"

"""agent/keys.py: the key layout of a swarm and the pose-fetch selector."""

from __future__ import annotations

import pytest

from agent.errors import WireError
from agent.keys import Keys, fetch_parameters, parse_fetch_parameters


def test_keys_parse_back_and_names_are_checked():
    k = Keys("s-1")
    assert k.pose_cell(k.pose(-2, 5)) == (-2, 5)
    assert k.pose_cell(k.cmd(3)) is None and k.pose_cell("mosquito/other/pose/1/2") is None
    assert k.parse(k.alive("agent", 7)) == ("alive", ("agent", "7"))
    assert k.parse(k.pose(1, -1)) == ("pose", ("1", "-1")) and k.parse(k.clock()) == ("clock", ())
    with pytest.raises(WireError, match="key layout"):
        k.parse(k.root + "/pose/1")
    for bad in ("bad/name", "a b", "x*"):
        with pytest.raises(WireError):
            Keys(bad)
    with pytest.raises(WireError):
        k.param("h/des")


def test_fetch_parameters_round_trip_and_refuse_nonsense():
    text = fetch_parameters(12, [(1, 2), (-3, 0)])
    params = dict(p.split("=") for p in text.split(";"))
    tick, cells, body = parse_fetch_parameters({k: [v] for k, v in params.items()})
    assert (tick, cells, body) == (12, [(1, 2), (-3, 0)], None)
    assert parse_fetch_parameters({"body": ["4"]}) == (None, [], 4)
    with pytest.raises(WireError):
        parse_fetch_parameters({"tick": ["x"], "body": ["1"]})
    with pytest.raises(WireError):
        parse_fetch_parameters({"tick": ["1"]})

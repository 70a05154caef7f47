"""agent/messages.py: each schema one dataclass that encodes, decodes and validates itself."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.errors import FutureSchemaError, WireError
from agent.messages import (
    MESSAGES,
    Clock,
    Command,
    DropCounter,
    Event,
    GsTelemetry,
    Param,
    PoseCell,
    Status,
    decode,
    describe_schemas,
    encode,
)


def _cell(tick, cell, ids=(0,), valid=()):
    n = len(ids)
    return PoseCell.build("world", tick, tick * 0.02, cell, ids, [0] * n,
                          np.arange(2 * n, dtype=float).reshape(n, 2), np.zeros((n, 2)), valid)


EXAMPLES = [
    _cell(3, (-2, 5), ids=(1, 4), valid=(True, False)),
    Clock("world", 7, 0.14, ((0, 0), (1, -1)), live=(0, 2)),
    Command(id=2, tick=9, t=0.18, acc=(0.5, -1.0), phase=1, target=1000,
            inputs=((0, 0, 9), (1, 0, 9)), known_in=(1000,), target_in=None,
            param_seq=7, h_des=-0.5, gains={"k_avoid": 1.5}),
    Status(id=1, tick=4, phase=0, target=None, cells=((0, 0),), counters={"received": 3}),
    Param(name="h_des", value=-0.4, seq=2),
    Event(kind="capture", tick=10, t=0.2, src="world", data={"capturer": 3}),
    GsTelemetry(topic="sticks", vid=1, frame=99, data={"ch": [1500, 1500]}),
]


def test_every_schema_has_an_example_and_round_trips_bit_exact():
    assert {type(m) for m in EXAMPLES} == set(MESSAGES.values())
    for msg in EXAMPLES:
        data = encode(msg)
        back = decode(msg.TOPIC, data)
        assert back == msg and type(back) is type(msg)
        assert encode(back) == data  # the very bytes again


def test_encoding_is_v_then_the_fields_in_declaration_order():
    # the recorded command stream is a contract: field order and names are part of it
    c = EXAMPLES[2]
    assert list(msgpack.unpackb(encode(c))) == [
        "v", "id", "tick", "t", "acc", "phase", "target", "inputs", "known_in", "target_in",
        "param_seq", "h_des", "stamp", "gains"]
    assert list(describe_schemas()["cmd"]) == list(msgpack.unpackb(encode(c)))


def test_optional_fields_may_be_left_out_and_take_their_defaults():
    d = msgpack.unpackb(encode(EXAMPLES[1]))
    for name in ("live", "stamp"):
        d.pop(name)
    clock = decode("clock", msgpack.packb(d))
    assert clock.live == () and clock.stamp == 0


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
    (msgpack.packb({"v": 1, "src": "w", "tick": 0, "t": 0.0, "cell": [0, 0], "ids": [0, 1],
                    "kinds": [0], "pos": b"\0" * 32, "vel": b"\0" * 32}), "dropped_malformed"),
    # a field *named* "future" is malformed, not a future schema (the reason is typed)
    (msgpack.packb({"v": 1, "src": "w", "tick": 0, "t": 0.0, "cell": [0, 0], "ids": [],
                    "kinds": [], "pos": b"", "vel": b"", "future": 1}), "dropped_malformed"),
    (msgpack.packb({"v": 1, "src": "w", "tick": 0, "t": 0.0, "cell": [0, 0], "ids": [],
                    "kinds": [], "pos": b"", "vel": b"", "valid": [1]}), "dropped_malformed"),
])
def test_bad_pose_payloads_are_dropped_and_counted(payload, reason):
    drops = DropCounter()
    assert drops.decode_or_count("pose", payload) is None
    assert drops.counts[reason] == 1 and drops.counts["dropped_pose"] == 1
    assert drops.total == 1 and drops.last_error


def test_a_newer_schema_raises_the_typed_error():
    with pytest.raises(FutureSchemaError, match="from the future"):
        decode("cmd", msgpack.packb({"v": 2}))
    with pytest.raises(WireError) as info:
        decode("cmd", msgpack.packb({"v": 1, "future": 2}))
    assert not isinstance(info.value, FutureSchemaError)


def test_every_drop_reason_counts_in_the_total():
    drops = DropCounter()
    for reason in ("wrong_cell", "wrong_id"):
        drops.count(reason, "cmd", reason)
    drops.decode_or_count("cmd", b"\xc1")
    drops.decode_or_count("cmd", msgpack.packb({"v": 5}))
    assert drops.total == 4 and drops.counts["dropped_cmd"] == 4
    with pytest.raises(ValueError, match="not one of"):
        drops.count("typo", "cmd", "")


def test_command_provenance_is_validated():
    c = EXAMPLES[2]
    bad = msgpack.packb({**msgpack.unpackb(encode(c)), "inputs": [[0, 0]]})
    with pytest.raises(WireError, match="inputs"):
        decode("cmd", bad)
    bad = msgpack.packb({**msgpack.unpackb(encode(c)), "gains": {"k_avoid": math.inf}})
    with pytest.raises(WireError, match="gains"):
        decode("cmd", bad)
    with pytest.raises(WireError, match="missing field"):
        decode("cmd", msgpack.packb({"v": 1, "id": 1}))


def test_param_names_are_key_safe():
    bad = msgpack.packb({**msgpack.unpackb(encode(EXAMPLES[4])), "name": "h/des"})
    with pytest.raises(WireError, match="parameter name"):
        decode("param", bad)


_VALUES = st.one_of(st.integers(-2**63, 2**64 - 1), st.floats(), st.text(), st.binary(),
                    st.none(), st.lists(st.integers(-5, 5), max_size=3))


@given(st.dictionaries(st.text(max_size=8), _VALUES, max_size=8))
def test_hostile_maps_never_raise_anything_but_wire_error(fields):
    for topic in MESSAGES:
        try:
            decode(topic, msgpack.packb({"v": 1, **fields}))
        except WireError:
            pass

"""Hostile bytes: random and mutated payloads on every key a live swarm listens to, and into the
NatNet and serial-frame parsers.

Corpus: hypothesis builds a few thousand msgpack maps from the message schemas (right and
wrong field names, types and schema versions) and a few thousand real messages; a seeded numpy
generator mutates them (truncations, bit flips, insertions, deletions, splices, random bytes)
into 100,000 payloads. Only payloads that `agent.messages.decode` refuses (with WireError, the one
error it may raise) are sent: every one of them must then be dropped and counted by the
process it reaches. (A well-formed message with false content is a different attack, the one
the secure profile's access control answers: nobody but the pose source may publish poses.)

The live swarm: `mosquito run` of the static formation (guardians at rest, the intruder far
away, so every agent's subscribed cells stay the same) with the recorder. The counts are exact:
each agent drops every sample sent on the clock, param/*, event/run_end and on the pose cells
of its 3 x 3 block (its subscription: the other cells never reach it), the world every sample
on cmd/*, and the recorder records every sample as it came.
"""

from __future__ import annotations

import json
import re
import threading
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from agent.cells import neighbourhood
from agent.errors import WireError
from agent.keys import Keys
from agent.messages import (
    Clock,
    Command,
    Event,
    Param,
    PoseCell,
    Status,
    decode,
    describe_schemas,
    encode,
)
from agent.transport import free_tcp_port, make_config, open_session
from ground_station import framing
from ground_station.natnet import pack as natnet_pack
from ground_station.natnet import parse as natnet
from logs.reader import open_log
from tests.runs import key_counts
from tests.support import ROOT, wait_for

SEED = 20261213
TOTAL = 100_000
CHUNK = 2_000
"""samples per burst: on 2 cores an unpaced flood starves an agent past agent_timeout_s"""
TICKS = 3_000


# ---- the corpus ---------------------------------------------------------------------------------

_scalar = st.one_of(st.integers(-2**63, 2**64 - 1), st.floats(), st.booleans(), st.none(),
                    st.text(max_size=8), st.binary(max_size=40))
_value = st.recursive(_scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def _schema_maps(topic: str) -> st.SearchStrategy[bytes]:
    names = [n for n in describe_schemas()[topic] if n != "v"]
    field_values = st.fixed_dictionaries({}, optional={n: _value for n in names})
    version = st.sampled_from([1, 1, 1, 0, 2, -1, "1", None, 1.0])
    extra = st.dictionaries(st.text(max_size=6), _value, max_size=2)
    return st.tuples(field_values, version, extra).map(
        lambda t: msgpack.packb({"v": t[1], **t[0], **t[2]}, use_bin_type=True))


def _real_messages(rng: np.random.Generator, n: int) -> list[bytes]:
    """Valid messages of every topic (then mutated: near misses of the real thing)."""
    out = []
    for k in range(n):
        m = int(rng.integers(1, 6))
        pos, vel = rng.normal(size=(m, 2)), rng.normal(size=(m, 2))
        cells = [(int(x), int(y)) for x, y in rng.integers(-4, 4, size=(3, 2))]
        out += [
            encode(PoseCell.build("world", k, k * 0.02, cells[0], range(m),
                                            [0] * m, pos, vel)),
            encode(Clock("world", k, k * 0.02, tuple(cells), (0, 1, 2))),
            encode(Command(0, k, k * 0.02, (0.1, -0.2), 0, None, ((0, 0, k),), (),
                                     None, 0, None)),
            encode(Param("h_des", 0.5, k)),
            encode(Event("run_end", k, 0.0, "world", {"ticks": k})),
            encode(Status(0, k, 0, None, tuple(cells), {"received": k})),
        ]
    return out


def _hypothesis_corpus(per_topic: int) -> list[bytes]:
    found: list[bytes] = []
    for topic in ("pose", "clock", "cmd", "param", "event", "status"):
        @settings(max_examples=per_topic, database=None, deadline=None,
                  phases=[Phase.generate], suppress_health_check=list(HealthCheck))
        @given(_schema_maps(topic))
        def collect(payload: bytes) -> None:
            found.append(payload)
        collect()
    return found


def mutate(corpus: list[bytes], n: int, rng: np.random.Generator) -> list[bytes]:
    """`n` payloads: corpus entries mutated one of seven ways, plus pure random bytes."""
    out = []
    picks = rng.integers(0, len(corpus), size=n)
    ops = rng.integers(0, 8, size=n)
    for base_i, op in zip(picks.tolist(), ops.tolist(), strict=True):
        b = bytearray(corpus[base_i])
        size = len(b)
        if op == 0 and size:  # truncation
            b = b[: int(rng.integers(0, size))]
        elif op == 1 and size:  # bit flips
            for _ in range(int(rng.integers(1, 5))):
                i = int(rng.integers(0, size))
                b[i] ^= 1 << int(rng.integers(0, 8))
        elif op == 2:  # insertion
            i = int(rng.integers(0, size + 1))
            b[i:i] = rng.bytes(int(rng.integers(1, 9)))
        elif op == 3 and size:  # deletion
            i = int(rng.integers(0, size))
            del b[i: i + int(rng.integers(1, 9))]
        elif op == 4:  # splice two entries
            other = corpus[int(rng.integers(0, len(corpus)))]
            b = b[: int(rng.integers(0, size + 1))] + other[int(rng.integers(0, len(other) + 1)):]
        elif op == 5 and size:  # overwrite a byte with an interesting one
            b[int(rng.integers(0, size))] = int(rng.choice([0x00, 0x7F, 0x80, 0xC1, 0xFF,
                                                            0xDC, 0xDD, 0xDE, 0xDF]))
        elif op == 6:  # random bytes
            b = bytearray(rng.bytes(int(rng.integers(0, 64))))
        # op 7: the entry as it is (a schema map: mostly wrong already)
        out.append(bytes(b))
    return out


def hostile(topic: str, payloads: list[bytes]) -> list[bytes]:
    """The payloads decode refuses; anything but WireError fails the test."""
    bad = []
    for p in payloads:
        try:
            decode(topic, p)
        except WireError:
            bad.append(p)
    return bad


# ---- the live swarm -----------------------------------------------------------------------------


def _scenario(tmp: Path) -> Path:
    text = (ROOT / "agent" / "scenarios" / "static.toml").read_text()
    text = text.replace("arrival_s = 3.0", "arrival_s = 100000.0").replace("n = 6", "n = 3")
    path = tmp / "static_far.toml"
    path.write_text(text)
    return path


def _plan(keys: Keys, rng: np.random.Generator) -> list[tuple[str, str, int]]:
    """(key, topic the payload is built for, count) of the 100,000 samples."""
    plan = [(keys.pose(cx, cy), "pose", 0) for cx in range(-4, 4) for cy in range(-4, 4)]
    shares = rng.multinomial(40_000, [1 / len(plan)] * len(plan))
    plan = [(k, t, int(c)) for (k, t, _), c in zip(plan, shares, strict=True)]
    plan += [(keys.clock(), "clock", 20_000)]
    plan += [(keys.cmd(g), "cmd", 3_750) for g in (0, 1, 2, 7)]
    plan += [(keys.param(n), "param", 2_500) for n in ("h_des", "c", "b", "zz")]
    plan += [(keys.event("run_end"), "event", 8_000), (keys.event("capture"), "event", 1_000),
             (keys.event("junk"), "event", 1_000)]
    plan += [(keys.status(g), "status", 1_000) for g in (0, 1, 2, 7)]
    plan += [(keys.gs("sticks", 0), "status", 500), (f"{keys.root}/pose/x/y", "pose", 250),
             (f"{keys.root}/nothing", "clock", 250)]
    assert sum(c for _, _, c in plan) == TOTAL
    return plan


def test_a_live_swarm_drops_and_counts_100k_hostile_samples(procs, tmp_path, swarm_name):
    rng = np.random.default_rng(SEED)
    corpus = _hypothesis_corpus(250) + _real_messages(rng, 400)
    keys = Keys(swarm_name)
    plan = _plan(keys, rng)
    by_topic = Counter()
    for _, topic, count in plan:
        by_topic[topic] += count
    pools = {}
    for topic, need in by_topic.items():
        pool: list[bytes] = []
        while len(pool) < need:
            pool += hostile(topic, mutate(corpus, int(need * 1.3) + 100, rng))
        pools[topic] = pool[:need]

    port = free_tcp_port()
    rec = tmp_path / "fuzz.mcap"
    logs = tmp_path / "logs"
    p = procs.start(["agent.cli", "run", "--scenario", str(_scenario(tmp_path)),
                     "--duration", str(TICKS // 50), "--swarm", swarm_name, "--port", str(port),
                     "--record", str(rec), "--logs", str(logs), "--json"])
    err: list[str] = []
    threading.Thread(target=lambda: err.extend(ln.decode() for ln in p.stderr),
                     daemon=True).start()
    wait_for(lambda: any("agents up" in ln for ln in err), 60, "the swarm to start")
    s = open_session(make_config("client", [f"tcp/127.0.0.1:{port}"]))
    try:
        ticks = [0]
        tick_sub = s.declare_subscriber(keys.clock(), zenoh.handlers.Callback(
            lambda smp: _tick(smp, ticks), indirect=False))
        pubs = {key: s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                for key, _, _ in plan}
        for key, pub in pubs.items():  # the recorder subscribes to everything
            wait_for(lambda pub=pub: pub.matching_status.matching, 20, f"a subscriber of {key}")
        tokens = [s.liveliness().declare_token(keys.alive("agent", x)) for x in ("x", "-5", "77")]
        sent: Counter[str] = Counter()
        taken = Counter()
        jobs = []
        for key, topic, count in plan:
            jobs += [(key, topic)] * count
        order = rng.permutation(len(jobs))
        tick_before = ticks[0]
        for n, j in enumerate(order.tolist()):
            key, topic = jobs[j]
            pubs[key].put(pools[topic][taken[topic]])
            taken[topic] += 1
            sent[key] += 1
            if n % CHUNK == CHUNK - 1:  # let the swarm fly a few ticks between bursts
                since = ticks[0]
                wait_for(lambda since=since: ticks[0] >= since + 3, 30, "the swarm to tick")
        for _ in range(100):  # hostile fetches: refused by the pose source's queryable
            for reply in s.get(f"{keys.pose_all()}?tick=zz;cells=1,x|%", timeout=5.0):
                assert reply.ok is None
        tick_after = ticks[0]
        out, _ = p.communicate(timeout=120)
        tick_sub.undeclare()
        for t in tokens:
            t.undeclare()
    finally:
        s.close()
    assert p.returncode == 0, "".join(err)[-3000:]
    summary = json.loads(out.decode().strip().splitlines()[-1])
    assert sum(sent.values()) == TOTAL
    # the swarm kept flying: ticks advanced while the fuzz ran, the run completed, nobody lost
    assert tick_after > tick_before
    assert summary["ticks"] == TICKS and summary["agents_lost"] == []
    assert tick_after < TICKS, "the run ended before the fuzz was sent: lengthen --duration"
    # the world counted every hostile command and fetch
    world_drops = summary["dropped"]
    assert world_drops["dropped_cmd"] == sum(c for k, c in sent.items() if "/cmd/" in k)
    assert summary["fetches"]["bad"] == 100
    # each agent counted every sample of the keys it listens to, and nothing else reached it
    for g in range(3):
        final = [json.loads(ln) for ln in (logs / f"agent{g}.out").read_text().splitlines()
                 if ln.startswith("{")][-1]
        c = final["counters"]
        cell = re.search(rf"agent {g}: ready in cell \((-?\d+), (-?\d+)\)",
                         (logs / f"agent{g}.err").read_text())
        block = neighbourhood((int(cell[1]), int(cell[2])))
        assert c["resubscribes"] == 0  # at rest: the same cells all along
        pose_sent = sum(sent[keys.pose(*b)] for b in block)
        assert c["dropped_pose"] == pose_sent and c["out_of_range_samples"] == 0
        assert c["dropped_clock"] == sent[keys.clock()]
        assert c["dropped_param"] == sum(c2 for k, c2 in sent.items() if "/param/" in k)
        assert c["dropped_event"] == sent[keys.event("run_end")]
        assert c["dropped"] == pose_sent + sent[keys.clock()] + c["dropped_param"] + \
            c["dropped_event"]
        assert c["ticks"] == TICKS
    # the recorder kept every sample, byte for byte what was sent
    assert summary["record"]["received"] == summary["record"]["written"]
    counts = key_counts(rec)
    for key in (keys.gs("sticks", 0), f"{keys.root}/pose/x/y", f"{keys.root}/nothing",
                keys.cmd(7), keys.status(7), keys.param("zz"), keys.event("junk")):
        assert counts[key] == sent[key], key
    undecodable = Counter()
    for msg in open_log(rec).messages(topics=[keys.clock(), keys.cmd(0)]):
        topic = "clock" if msg.topic.endswith("clock") else "cmd"
        try:
            decode(topic, msg.data)
        except WireError:
            undecodable[msg.topic] += 1
    assert undecodable[keys.clock()] == sent[keys.clock()]
    assert undecodable[keys.cmd(0)] == sent[keys.cmd(0)]


def _tick(smp, ticks: list[int]) -> None:
    try:
        ticks[0] = max(ticks[0], decode("clock", smp.payload.to_bytes()).tick)
    except WireError:
        pass


# ---- the NatNet and serial-frame parsers, in process --------------------------------------------

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]
_f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
_body = st.builds(natnet.RigidBody, st.integers(-2**31, 2**31 - 1), st.tuples(_f32, _f32, _f32),
                  st.tuples(_f32, _f32, _f32, _f32), _f32, st.integers(-2**15, 2**15 - 1))
_frame = st.builds(natnet.FrameOfData, st.integers(-2**31, 2**31 - 1),
                   st.lists(_body, max_size=6).map(tuple), st.integers(0, 2**32 - 1),
                   st.integers(0, 2**32 - 1), st.floats(allow_nan=False),
                   st.integers(0, 2**64 - 1), st.integers(0, 2**64 - 1),
                   st.integers(0, 2**64 - 1))


@settings(max_examples=600, deadline=None, database=None)
@given(_frame, st.sampled_from(VERSIONS), st.integers(0, 2**32 - 1))
def test_natnet_frames_and_their_mutations_only_raise_natnet_errors(frame, version, seed):
    packet = natnet_pack.frame_of_data(frame, version)
    parsed = natnet.parse(packet, version)
    assert parsed.frame == frame.frame and len(parsed.rigid_bodies) == len(frame.rigid_bodies)
    rng = np.random.default_rng(seed)
    for bad in mutate([packet], 40, rng):
        for v in VERSIONS:
            try:
                natnet.parse(bad, v)
            except natnet.NatNetError:
                pass


_words = st.lists(st.integers(0, 0xFFFF), min_size=1, max_size=framing.MAX_WORDS)
_frames = st.lists(st.tuples(st.sampled_from(list(framing.FrameType)), st.integers(0, 255),
                             _words), min_size=1, max_size=8)


@settings(max_examples=600, deadline=None, database=None)
@given(_frames, st.integers(0, 2**32 - 1))
def test_the_serial_decoder_never_raises_and_never_loses_a_frame_after_garbage(frames, seed):
    """Every intact frame comes out, in order, whatever garbage precedes it and however the
    bytes are chunked (a damaged copy of a frame may decode too, e.g. an untouched one)."""
    rng = np.random.default_rng(seed)
    stream, intact = bytearray(), []
    for ftype, seq, words in frames:
        good = framing.encode(ftype, seq, words)
        stream += mutate([good], 1, rng)[0]  # garbage: a damaged copy of a frame, or noise
        stream += good
        intact.append((int(ftype), seq, tuple(words)))
    # a false start ("A5 5A" and a length) holds the frames behind it until its claimed length
    # has arrived (then its CRC fails and the hunt resumes inside it): on a live link the next
    # frame's bytes do that; here, a frame's worth of idle bytes
    stream += bytes(framing.MAX_FRAME_LEN)
    dec = framing.Decoder()
    got, i = [], 0
    while i < len(stream):  # any chunking
        step = int(rng.integers(1, 24))
        got += [(f.type, f.seq, f.words) for f in dec.feed(bytes(stream[i: i + step]))]
        i += step
    assert dec.counts.frames == len(got)
    if any(g not in intact for g in got):
        return  # a CRC-16 collision (p = 2^-16 per false start): see the test below
    it = iter(got)
    assert all(any(g == want for g in it) for want in intact), (intact, got)


def test_a_crc_collision_is_the_one_way_a_false_start_swallows_a_frame():
    """Found by the property above (about once in a few thousand runs of it): a truncated
    header `a5 5a 81 00 04` followed by a whole frame reads as one 4-word frame whose CRC-16
    happens to match the two bytes where it looks for it (probability 2^-16 per false start),
    so the real frame behind it is consumed. CRC-16 cannot rule this out; what bounds the harm
    on the link is the frame's own range checks (sticks are clamped to the PPM range) and that
    the next frame, 20 ms later, is read normally."""
    good = framing.encode(framing.FrameType.STATUS, 0, [1273, 1624, 255, 0])
    dec = framing.Decoder()
    got = [(f.type, f.seq, f.words) for f in
           dec.feed(bytes.fromhex("a55a810004") + good + good + bytes(framing.MAX_FRAME_LEN))]
    # the collision: the header of the frame behind it, read as little-endian words
    assert got[0] == (0x81, 0, (0x5AA5, 0x0081, 0xF904, 0x5804))
    assert got[1:] == [(0x81, 0, (1273, 1624, 255, 0))]  # the next frame is read

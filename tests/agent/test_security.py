"""The secure profile: Zenoh usrpwd authentication and the router's access-control rules.

Real Zenoh sessions against a router that loads the generated `router.json5`. A forged sample
is followed by a marker the same session may publish; a single subscriber on the whole swarm
(the recorder's credentials) sees samples of one session in order, so once the marker is in,
the forged sample would have been too.
"""

from __future__ import annotations

import json
import stat
import threading
from pathlib import Path

import pytest
import zenoh

from agent import security
from agent.errors import TransportError
from agent.keys import Keys
from agent.transport import free_tcp_port, make_config, open_session
from tests.support import wait_for

N = 5


class Bus:
    """A router with (or without) the profile's rules, and client sessions by principal."""

    def __init__(self, tmp: Path, swarm: str, secure: bool = True, scheme: str = "tcp",
                 tls: security.Tls | None = None):
        self.keys = Keys(swarm)
        self.profile = security.write_profile(tmp / "profile", swarm, N, tls)
        self.ep = f"{scheme}/127.0.0.1:{free_tcp_port()}"
        self.router = open_session(make_config(
            "router", [], [self.ep], self.profile.router if secure else None))
        self.sessions: list[zenoh.Session] = []
        self.secure = secure

    def client(self, user: str | None, **extra) -> zenoh.Session:
        conf = self.profile.config(user) if user and self.secure else None
        s = open_session(make_config("client", [self.ep], [], conf, extra or None))
        self.sessions.append(s)
        return s

    def close(self) -> None:
        for s in self.sessions:
            s.close()
        self.router.close()


class Tap:
    """One subscriber that keeps (key, payload) in arrival order."""

    def __init__(self, session: zenoh.Session, key: str):
        self.got: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, zenoh.handlers.Callback(self._on,
                                                                            indirect=False))

    def _on(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.got.append((str(s.key_expr), s.payload.to_bytes()))

    def keys(self) -> list[str]:
        with self.lock:
            return [k for k, _ in self.got]


@pytest.fixture
def bus(tmp_path, swarm_name):
    b = Bus(tmp_path, swarm_name)
    yield b
    b.close()


def _put_then_marker(session, forged: list[str], marker: str, taps: list[Tap]) -> None:
    """Put every forged key, then the marker; wait until each tap has the marker.

    Each publisher first waits until it matches a subscriber (every key here has one: a tap
    on the whole swarm), so a forged sample that does not arrive was dropped by the router's
    rules, not by the publisher for want of a subscriber."""
    pubs = {k: session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
            for k in [*forged, marker]}
    for k, pub in pubs.items():  # a publisher sends nothing before it knows a subscriber
        wait_for(lambda pub=pub: pub.matching_status.matching, 15, f"a subscriber of {k}")
    for k in forged:
        pubs[k].put(b"forged")
    pubs[marker].put(b"marker")
    for tap in taps:
        wait_for(lambda tap=tap: marker in tap.keys(), 15, f"the marker {marker}")


def test_the_rules_name_every_principal_and_the_files_are_private(tmp_path, swarm_name):
    prof = security.write_profile(tmp_path / "p", swarm_name, 3)
    acl = json.loads(prof.router.read_text())["access_control"]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))
    users = {s["usernames"][0] for s in acl["subjects"]}
    assert users == {"agent-0", "agent-1", "agent-2", "world", "gs", "operator", "recorder",
                     "viewer", "launcher"}
    lines = prof.dictionary.read_text().splitlines()
    assert {ln.split(":")[0] for ln in lines} == users
    assert len({ln.split(":")[1] for ln in lines}) == len(users)  # one password each
    for path in [prof.dictionary, prof.router] + [prof.config(u) for u in users]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    mine = json.loads(prof.config("agent-1").read_text())["transport"]["auth"]["usrpwd"]
    assert mine["user"] == "agent-1" and mine["password"] in prof.dictionary.read_text()
    puts = {r["id"]: r for r in acl["rules"] if r["flows"] == ["ingress"] and
            r["messages"] == ["put"]}
    assert puts["agent-1-0"]["key_exprs"] == [f"mosquito/{swarm_name}/cmd/1",
                                               f"mosquito/{swarm_name}/status/1"]
    assert not any(r["id"].startswith(("recorder", "viewer")) for r in puts.values())


def test_agent_3_cannot_speak_for_agent_4_or_for_the_mocap(bus):
    k = bus.keys
    world, rec, a3, a4 = (bus.client(u) for u in ("world", "recorder", "agent-3", "agent-4"))
    everything = Tap(rec, k.all())
    cmds = Tap(world, k.cmd_all())
    poses = Tap(a4, k.pose(1, 2))
    clock = Tap(a4, k.clock())
    forged = [k.cmd(4), k.status(4), k.pose(1, 2), k.clock(), k.param("h_des"),
              k.event("run_end")]
    _put_then_marker(a3, forged, k.cmd(3), [everything, cmds])
    assert everything.keys() == [k.cmd(3)]  # nothing forged reached the router's far side
    assert cmds.keys() == [k.cmd(3)]
    # the honest pose source is heard on the same keys
    _put_then_marker(world, [], k.pose(1, 2), [poses, everything])
    _put_then_marker(world, [], k.clock(), [clock])
    assert poses.got == [(k.pose(1, 2), b"marker")] and clock.got == [(k.clock(), b"marker")]


def test_agents_read_only_their_inputs_and_the_recorder_publishes_nothing(bus):
    k = bus.keys
    world, rec, a3, op = (bus.client(u) for u in ("world", "recorder", "agent-3", "operator"))
    snoop = Tap(a3, k.all())  # refused by the router; locally it matches what a3 may read
    params = Tap(a3, k.param_all())
    others = Tap(a3, k.cmd_all())  # another agent's commands are not its inputs
    everything = Tap(bus.client("viewer"), k.all())  # not rec: a session hears its own puts
    _put_then_marker(bus.client("agent-4"), [], k.cmd(4), [everything])
    _put_then_marker(op, [], k.param("h_des"), [everything, params])
    _put_then_marker(world, [], k.clock(), [everything])
    assert snoop.keys() == [k.param("h_des")] and others.keys() == []
    assert params.keys() == [k.param("h_des")]
    assert everything.keys() == [k.cmd(4), k.param("h_des"), k.clock()]
    # the recorder may declare its readiness token and nothing else: its forged samples, then
    # its token, cross the router in this order; the token reaches the launcher's session, the
    # samples reach nobody
    sup = bus.client("launcher")
    seen = Tap(sup, k.status_all()), Tap(sup, k.event_all())
    tokens: list[str] = []
    live = sup.liveliness().declare_subscriber(k.alive_all(), zenoh.handlers.Callback(
        lambda s: tokens.append(str(s.key_expr)), indirect=False))
    forged = [k.pose(0, 0), k.clock(), k.cmd(0), k.param("c"), k.status(0), k.event("run_end")]
    pubs = [rec.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            for key in forged]
    for pub in pubs:
        wait_for(lambda pub=pub: pub.matching_status.matching, 15, f"a subscriber of {pub}")
        pub.put(b"forged")
    token = rec.liveliness().declare_token(k.alive("recorder", 0))
    wait_for(lambda: k.alive("recorder", 0) in tokens, 15, "the recorder's token")
    assert seen[0].keys() == [] and seen[1].keys() == []
    assert everything.keys() == [k.cmd(4), k.param("h_des"), k.clock()]
    token.undeclare()
    live.undeclare()


def test_without_the_rules_the_same_forgery_gets_through(tmp_path, swarm_name):
    """The control experiment: the tests above can fail."""
    b = Bus(tmp_path, swarm_name, secure=False)
    try:
        world, a3 = b.client(None), b.client(None)
        cmds = Tap(world, b.keys.cmd_all())
        _put_then_marker(a3, [b.keys.cmd(4)], b.keys.cmd(3), [cmds])
        assert cmds.keys() == [b.keys.cmd(4), b.keys.cmd(3)]
    finally:
        b.close()


def test_a_session_without_credentials_or_with_a_wrong_password_cannot_join(bus):
    with pytest.raises(TransportError, match="cannot open a Zenoh session"):
        bus.client(None, **{"connect/timeout_ms": 1500})
    with pytest.raises(TransportError, match="cannot open a Zenoh session"):
        bus.client(None, **{"connect/timeout_ms": 1500, "transport/auth/usrpwd/user": "agent-3",
                            "transport/auth/usrpwd/password": "guess"})
    bus.client("agent-3")  # the right one does


def test_tls_a_trusted_client_connects_and_an_untrusted_one_does_not(tmp_path, swarm_name):
    tls = security.make_tls(tmp_path / "pki", ["127.0.0.1"])
    other = security.make_tls(tmp_path / "other", ["127.0.0.1"], name="stranger")
    b = Bus(tmp_path, swarm_name, scheme="tls", tls=tls)
    try:
        assert b.ep.startswith("tls/")
        world, a0 = b.client("world"), b.client("agent-0")
        clock = Tap(a0, b.keys.clock())
        _put_then_marker(world, [], b.keys.clock(), [clock])
        with pytest.raises(TransportError):  # right password, CA it does not trust
            b.client("agent-1", **{"connect/timeout_ms": 1500,
                                   "transport/link/tls/root_ca_certificate": str(other.ca)})
        with pytest.raises(TransportError):  # trusts the CA but has no password
            open_session(make_config("client", [b.ep], [], None, {
                "connect/timeout_ms": 1500,
                "transport/link/tls/root_ca_certificate": str(tls.ca)}))
    finally:
        b.close()


def test_the_honest_secure_run_gives_the_plain_run_s_commands(tmp_path):
    from simulator.launcher import RunOptions, run
    from tests import runs

    out = {}
    for secure in (False, True):
        rec = tmp_path / f"secure-{secure}.mcap"
        s = run(RunOptions(scenario="fig5", agents=3, seed=9, duration=2.0, record=rec,
                           secure=secure))
        assert s["secure"] is secure and s["ticks"] == 100 and s["agents_lost"] == []
        assert s["record"]["received"] == s["record"]["written"]
        out[secure] = (s, runs.commands(rec), runs.key_counts(rec))
    (_, c0, k0), (_, c1, k1) = out[False], out[True]
    assert len(c0) == 300 and c0 == c1  # seed for seed, every field but the stamp
    strip = {key.split("/", 2)[2]: v for key, v in k0.items()}
    assert strip == {key.split("/", 2)[2]: v for key, v in k1.items()}  # the same samples

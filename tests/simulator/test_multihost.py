"""Several hosts on one machine: network namespaces linked by veth pairs (tests/netns.py).

Namespace R holds the Zenoh router (`mosquito router`), the launcher, the world and the
recorder; namespace A<i> holds guardian i, whose only route is its veth link to R. The launcher
runs inside R (`tests.netns_agent launch`) and starts each agent through `ip netns exec A<i>`.
The processes' only way to talk is the router across those links.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from simulator.launcher import RunOptions, run
from tests import netns, runs
from tests.support import wait_for

WHY = netns.unavailable()
pytestmark = pytest.mark.skipif(WHY is not None, reason=WHY or "")
N = 3
PORT = 7447  # the namespaces are private: no other test can hold this port there


class Lines:
    """Collects a stream's lines on a thread."""

    def __init__(self, stream):
        self.lines: list[str] = []
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self.thread.start()

    def _read(self, stream) -> None:
        for raw in iter(stream.readline, b""):
            with self.lock:
                self.lines.append(raw.decode(errors="replace"))

    def has(self, text: str) -> bool:
        with self.lock:
            return any(text in ln for ln in self.lines)

    def text(self) -> str:
        with self.lock:
            return "".join(self.lines)


@pytest.fixture
def hosts(tmp_path):
    with netns.Netns() as nn:
        r = nn.add("r")
        agents = [nn.add(f"a{i}") for i in range(N)]
        links = [nn.link(r, a) for a in agents]
        lease = tmp_path / "lease.json5"  # a cut link is noticed in 2 s, not Zenoh's 10 s
        lease.write_text('{transport: {link: {tx: {lease: 2000, keep_alive: 4}}}}\n')
        yield nn, r, agents, links, lease


def _start_router(procs, nn, r, config, scheme="tcp"):
    router = procs.start([*nn.exec(r), sys.executable, "-m", "agent.cli", "router",
                          "--listen", f"{scheme}/0.0.0.0:{PORT}", "--zenoh-config", str(config)],
                         python_module=False)
    out = Lines(router.stdout)
    wait_for(lambda: out.has("listening on"), 30, "the router in its namespace")
    return router


def _launch(procs, nn, r, agents, links, scheme="tcp", **opts):
    mapping = {str(i): [agents[i], f"{scheme}/{links[i].addr_a}:{PORT}"] for i in range(N)}
    spec = dict(scenario="fig5", agents=N, connect=[f"{scheme}/127.0.0.1:{PORT}"], **opts)
    p = procs.start([*nn.exec(r), sys.executable, "-m", "tests.netns_agent", "launch",
                     json.dumps(spec)], python_module=False,
                    env={"MOSQUITO_NETNS_MAP": json.dumps(mapping)})
    return p, Lines(p.stdout), Lines(p.stderr)


def _nothing_left_but(nn, router, r, agents) -> None:
    """Once the launcher has exited: no agent left in any namespace, only the router in R."""
    assert all(nn.pids(ns) == [] for ns in agents)
    assert nn.pids(r) == [router.pid]


def _summary(p, out: Lines, err: Lines, timeout: float) -> dict:
    p.wait(timeout=timeout)
    out.thread.join(5)
    assert p.returncode == 0, err.text()[-3000:]
    return json.loads(out.text().strip().splitlines()[-1])


def test_a_secure_lockstep_run_across_hosts_gives_the_loopback_commands(procs, hosts,
                                                                       tmp_path):
    """The deployment of docs/deployment.md: one router host with TLS, access control and a
    password per process (`mosquito credentials`), one host per vehicle."""
    nn, r, agents, links, _ = hosts
    creds = tmp_path / "creds"
    hosts_arg = [a for link in links for a in ("--tls-host", link.addr_a)]
    made = subprocess.run([sys.executable, "-m", "agent.cli", "credentials", "--swarm",
                           "multihost", "--agents", str(N), "--out", str(creds),
                           "--tls-host", "127.0.0.1", *hosts_arg], capture_output=True,
                          text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    router = _start_router(procs, nn, r, creds / "router.json5", scheme="tls")
    rec = tmp_path / "netns.mcap"
    p, out, err = _launch(procs, nn, r, agents, links, scheme="tls", seed=5, duration=3.0,
                          record=str(rec), credentials=str(creds))
    s = _summary(p, out, err, 120)
    assert s["ticks"] == 150 and s["agents_lost"] == [] and s["samples_dropped"] == 0
    assert s["secure"] is True and s["swarm"] == "multihost"
    _nothing_left_but(nn, router, r, agents)
    here = tmp_path / "loopback.mcap"
    run(RunOptions(scenario="fig5", agents=N, seed=5, duration=3.0, record=here))
    a, b = runs.commands(rec), runs.commands(here)
    assert len(a) == N * 150 and a == b  # seed for seed, every field but the stamp


def test_a_cut_link_loses_the_agent_and_it_rejoins_when_the_link_returns(procs, hosts,
                                                                          tmp_path):
    nn, r, agents, links, lease = hosts
    router = _start_router(procs, nn, r, lease)
    rec = tmp_path / "cut.mcap"
    p, out, err = _launch(procs, nn, r, agents, links, seed=6, duration=14.0, realtime=True,
                          record=str(rec), zenoh_config=str(lease))
    wait_for(lambda: err.has("agents up"), 60, "the agents, each in its namespace")
    for i, ns in enumerate(agents):  # each agent runs in its own namespace, as itself
        pids = nn.pids(ns)
        assert len(pids) == 1
        cmdline = Path(f"/proc/{pids[0]}/cmdline").read_bytes().split(b"\0")
        assert cmdline[1:5] == [b"-m", b"agent", b"--id", str(i).encode()]
    nn.set_up(links[1], False)
    t_cut = time.monotonic()
    wait_for(lambda: err.has("agent 1 lost"), 20, "agent 1 to be declared lost")
    time.sleep(max(0.0, t_cut + 4.0 - time.monotonic()))  # the fault: the link stays down 4 s
    nn.set_up(links[1], True)
    s = _summary(p, out, err, 60)
    assert s["ticks"] == 700 and s["agents_lost"] == [1] and s["agents_rejoined"] == [1]
    _nothing_left_but(nn, router, r, agents)
    lost = runs.events(rec, "agent_lost")
    back = runs.events(rec, "agent_rejoined")
    assert [e.data["guardian"] for e in lost] == [1] and [e.data["guardian"] for e in back] == [1]
    assert lost[0].tick < back[0].tick < 650  # it came back well before the end
    cmds = runs.commands(rec)
    assert any(g == 1 and k > back[0].tick + 20 for g, k in cmds)  # and flew on
    assert {g for g, k in cmds if k > 650} == {0, 1, 2}
    # the recorder lost nothing that reached the router: everything the world (in R) and the
    # agents whose link held published is in the MCAP
    counts = runs.key_counts(rec)
    by_class = Counter()
    for key, c in counts.items():
        by_class[key.split("/")[2]] += c
    world = s["published"]
    assert by_class["pose"] == world["pose"] and by_class["clock"] == world["clock"]
    assert by_class["event"] == world["event"]
    for g in (0, 2):
        assert counts[f"mosquito/{s['swarm']}/cmd/{g}"] == s["per_agent"][str(g)]["published"]
    assert 0 < counts[f"mosquito/{s['swarm']}/cmd/1"] <= s["per_agent"]["1"]["published"]

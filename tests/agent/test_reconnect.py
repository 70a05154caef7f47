"""A guardian started by hand rejoins a router that died and came back on the same endpoint.

Real processes: `mosquito router` on a free port, a real-time world, and `mosquito agent`
started as on a vehicle (no $MOSQUITO_PARENT_PID: no lifeline, it outlives anything). The
router is killed with SIGKILL and a new one started on the same port. A Zenoh 1.x client whose
session to its router closes retries the configured endpoint until it connects again and then
re-declares what it had declared (its subscribers, its liveliness token): the agent's token is
seen from a session opened on the new router, and it answers ticks again. While the router is
away the world declares it lost (its failsafe: zero acceleration) and rejoins it after
(docs/runtime.md, "Who ends with whom").
"""

from __future__ import annotations

import json
import signal

import zenoh

from agent.keys import Keys
from agent.messages import decode
from agent.transport import free_tcp_port, make_config, open_session
from simulator.supervise import kill_group
from tests.support import StreamLines, pid_alive, wait_for

BACK_S = 30.0
"""how long the agent may take to rejoin: Zenoh retries every connect.retry period (at most
1 s here, `agent.transport.make_config`), plus the handshake and declarations, on a machine that
stalls; generous"""


class Observer:
    """A client session on the router: the agent's token and the newest tick it commanded."""

    def __init__(self, endpoint: str, swarm: str) -> None:
        keys = Keys(swarm)
        self.session = open_session(make_config("client", [endpoint]))
        self.token = keys.alive("agent", 0)
        self.tokens: set[str] = set()
        self.newest = -1
        self.session.liveliness().declare_subscriber(
            keys.alive_role("agent"), zenoh.handlers.Callback(self._on_token, indirect=False),
            history=True)
        self.session.declare_subscriber(
            keys.cmd(0), zenoh.handlers.Callback(self._on_cmd, indirect=False))

    def _on_token(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.tokens.add(str(sample.key_expr))
        else:
            self.tokens.discard(str(sample.key_expr))

    def _on_cmd(self, sample) -> None:
        self.newest = max(self.newest, decode("cmd", sample.payload.to_bytes()).tick)

    def close(self) -> None:
        self.session.close()


def _router(procs, port: int):
    router = procs.start(["agent.cli", "router", "--port", str(port)], text=True)
    StreamLines(router.stdout, router).wait("listening")
    return router


def test_a_hand_started_agent_rejoins_a_restarted_router(procs, swarm_name):
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = _router(procs, port)
    world = procs.start(["simulator", "--swarm", swarm_name, "--config", "static", "--agents",
                         "1", "--duration", "600", "--realtime", "--connect", endpoint],
                        text=True)
    world_log = StreamLines(world.stderr, world)
    agent = procs.start(["agent.cli", "agent", "--id", "0", "--swarm", swarm_name, "--config",
                         "static", "--connect", endpoint], lifeline=False, text=True)
    agent_log = StreamLines(agent.stderr, agent)
    before = Observer(endpoint, swarm_name)
    try:
        wait_for(lambda: before.token in before.tokens and before.newest >= 10, 60,
                 "the agent's token and its commands")
        kill_group(router.pid, signal.SIGKILL)
        router.wait(timeout=10)
        tick_at_kill = before.newest
        # the world lost its link too: the agent's token went with it, the world declared it
        # lost and gives it zero acceleration (the failsafe) until it is back
        world_log.wait("agent_lost {'guardian': 0, 'reason': 'liveliness token gone'}", 30)
        agent_log.wait("agent 0: router lost", 30)  # it says so, and waits: no exit
    finally:
        before.close()

    _router(procs, port)
    after = Observer(endpoint, swarm_name)  # a session that only ever knew the new router
    try:
        wait_for(lambda: after.token in after.tokens, BACK_S, "the agent's token on the new router")
        wait_for(lambda: after.newest > tick_at_kill + 10, BACK_S, "commands for new ticks")
        world_log.wait("agent_rejoined {'guardian': 0}", BACK_S)
        agent_log.wait("agent 0: router back, answering ticks again", BACK_S)
    finally:
        after.close()
    assert pid_alive(agent.pid)
    world.send_signal(signal.SIGINT)
    world.wait(timeout=30)
    summary = json.loads(world.stdout.read().strip().splitlines()[-1])
    assert summary["agents_lost"] == [0] and summary["agents_rejoined"] == [0]

"""`mosquito param --swarm NAME [--connect EP] NAME VALUE`: a live parameter for a running swarm.

Publishes one `Param` (sequence number: the wall clock in ns, so it increases across senders)
on `Keys.param(name)` and waits until every agent whose liveliness token is up has reported,
in a status message, a `param_seq` at least that high (agents publish a status when they apply
one, from their next tick). Agents refuse a value the scenario rules forbid (eq. (3) on c, ...),
say so on their stderr and report its seq as `param_refused_seq`; this command then names them.
"""

from __future__ import annotations

import argparse
import time

from agent.errors import ConfigError, RunError
from agent.keys import Keys
from agent.live import LIVE_GAINS
from agent.messages import DropCounter, Param, encode
from agent.transport import DEFAULT_ROUTER_PORT


def parse_value(name: str, text: str) -> float | None:
    if name not in LIVE_GAINS:
        raise ConfigError(f"parameter {name!r} is not live; live gains are {', '.join(LIVE_GAINS)}")
    if text.lower() in ("none", "null", "off"):
        if name != "h_des":
            raise ConfigError(f"{name} needs a number (only h_des may be none)")
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{name} = {text!r} is not a number") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{name} = {text} must be finite")
    return value


def send_param(args: argparse.Namespace) -> int:
    """The handler of `mosquito param`: publish, wait for the agents' statuses, report."""
    import zenoh

    from agent.transport import make_config, open_session

    value = parse_value(args.name, args.value)
    keys = Keys(args.swarm)
    connect = args.connect or [f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}"]
    session = open_session(make_config("client", connect, [], args.zenoh_config))
    try:
        agents = set()
        for reply in session.liveliness().get(keys.alive_role("agent"), timeout=2.0):
            if reply.ok is not None:
                agents.add(int(str(reply.ok.key_expr).rsplit("/", 1)[1]))
        if not agents:
            raise RunError(f"no agent of swarm {args.swarm!r} is alive behind {connect[0]}; "
                           "is the swarm running (mosquito run prints its endpoint)?")
        statuses = session.declare_subscriber(keys.status_all(),
                                              zenoh.handlers.RingChannel(4096))
        seq = time.time_ns()
        session.put(keys.param(args.name), encode(Param(args.name, value, seq)))
        applied: set[int] = set()
        refused: set[int] = set()
        deadline = time.monotonic() + args.timeout
        while (applied | refused) < agents and time.monotonic() < deadline:
            sample = statuses.try_recv()
            if sample is None:
                time.sleep(0.01)  # polling our own channel
                continue
            st = DropCounter().decode_or_count("status", sample.payload.to_bytes())
            if st is None:
                continue
            if st.counters.get("param_seq", 0) >= seq:
                applied.add(st.id)
            elif st.counters.get("param_refused_seq", 0) == seq:
                refused.add(st.id)
        shown = "none" if value is None else f"{value:g}"
        print(f"mosquito param: {args.name} = {shown} applied by {len(applied & agents)} of "
              f"{len(agents)} agents (seq {seq})", flush=True)
        if refused & agents:
            raise RunError(f"agents {sorted(refused & agents)} refused {args.name} = {shown} "
                           "(see their stderr: a scenario rule such as eq. (3))")
        missing = sorted(agents - applied)
        if missing:
            raise RunError(f"agents {missing} did not apply {args.name} within {args.timeout} s "
                           "(not answering)")
        return 0
    finally:
        session.close()

"""Zenoh sessions, configured the same way for every process.

Every process takes the same transport flags, added by `add_transport_args`: `--connect`,
`--listen`, `--zenoh-config`. Sessions never listen on every interface and never scout by
multicast (two unrelated test runs found each other that way): listen endpoints are explicit.

Topology: one Zenoh router is the hub (the `mosquito run` launcher hosts it on loopback, or
`mosquito router`, `serve_router` here, runs one for several machines); every other process is
a client that connects to it. Peers behind a router exchange nothing and peers that listen
gossip into a full mesh that bypasses access control, so clients it is (see
docs/architecture.md). A client waits up to 10 s for its router when it opens; once open, it
outlives its router: Zenoh retries the endpoint every `CLIENT_RETRY` period until a router
answers again and re-declares the client's subscribers and tokens (docs/runtime.md, "Who ends
with whom").

Secure profile (`agent.security`): a process's credentials are a JSON Zenoh config fragment
(its usrpwd user and password, the CA for `tls/` endpoints; the router's holds the access
rules and the password dictionary). Give it as `--zenoh-config FILE`, or name it in the
environment as `MOSQUITO_ZENOH_CREDENTIALS=FILE`, which is applied on top of any
`--zenoh-config` file (the launcher does this for each child).

The live Foxglove viewer has a known Zenoh id (`viewer_zid`) so that a router can carry the
`viewer_qos` rule: a frozen viewer loses samples instead of stalling the swarm.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import socket
from collections.abc import Sequence
from pathlib import Path

import zenoh

from agent.errors import TransportError

DEFAULT_ROUTER_PORT = 7447
CREDENTIALS_ENV = "MOSQUITO_ZENOH_CREDENTIALS"
VIEWER_PORT = 8765
"""the live Foxglove viewer's default WebSocket port"""
VIEWER_HOST = "127.0.0.1"
"""the address the live Foxglove viewer serves on by default"""
CLIENT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}
"""how often a client tries its router again, while opening and after the router was lost
(Zenoh's default backs off to 4 s: a vehicle would wait up to 4 s after its router is back)"""


def add_transport_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("transport (Zenoh)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable); default: none")
    g.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                   help="a Zenoh JSON5 config file, applied before the flags above")


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (for tests and the local launcher)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def make_config(
    mode: str = "client",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: Path | None = None,
    extra: dict[str, object] | None = None,
    credentials: Path | None = None,
) -> zenoh.Config:
    """A Zenoh config: the file (if any), the credentials (`credentials`, else the file named
    by $MOSQUITO_ZENOH_CREDENTIALS, if any), then mode, endpoints, no multicast, no delays.

    `extra` maps config paths ("transport/auth/usrpwd/user") to JSON values, applied last.
    """
    if mode not in ("client", "peer", "router"):
        raise TransportError(f"zenoh mode {mode!r} must be client, peer or router")
    try:
        conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    except Exception as exc:  # zenoh raises ZError
        raise TransportError(f"cannot read Zenoh config {config_file}: {exc}") from None
    creds = credentials or os.environ.get(CREDENTIALS_ENV) or None
    settings: dict[str, object] = _credentials(Path(creds)) if creds else {}
    settings.update({
        "mode": mode,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "scouting/delay": 0,
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
    })
    if mode == "client":
        settings["connect/timeout_ms"] = 10_000  # opening: wait this long for the router
        settings["connect/retry"] = CLIENT_RETRY  # after a lost router: retry forever, this fast
        settings["listen/endpoints"] = []
    settings.update(extra or {})
    for path, value in settings.items():
        try:
            conf.insert_json5(path, json.dumps(value))
        except Exception as exc:
            raise TransportError(f"zenoh config {path} = {value!r} refused: {exc}") from None
    return conf


def _credentials(path: Path) -> dict[str, object]:
    """Config paths -> values of a JSON credentials file (nested maps flattened; the
    access_control section stays whole)."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise TransportError(f"cannot read the credentials file {path}: {exc.strerror}; "
                             f"check ${CREDENTIALS_ENV} or --zenoh-config") from None
    except json.JSONDecodeError as exc:
        raise TransportError(f"credentials file {path} is not JSON ({exc})") from None
    out: dict[str, object] = {}

    def walk(prefix: str, node: object) -> None:
        if isinstance(node, dict) and prefix != "access_control":
            for k, v in node.items():
                walk(f"{prefix}/{k}" if prefix else k, v)
        else:
            out[prefix] = node
    walk("", data)
    return out


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """Open a session; a client that cannot reach its router raises TransportError."""
    try:
        return zenoh.open(conf)
    except Exception as exc:
        raise TransportError(
            f"cannot open a Zenoh session ({exc}); is the router running, the --connect "
            "endpoint right and, with a secure router, the credentials (--zenoh-config or "
            f"${CREDENTIALS_ENV}) those it was given?"
        ) from None


def session_from_args(args: argparse.Namespace, mode: str = "client",
                      extra: dict[str, object] | None = None) -> zenoh.Session:
    """The session of a process started with `add_transport_args` flags."""
    if mode == "client" and not args.connect:
        raise TransportError(
            "no --connect endpoint: give the router's address, e.g. "
            f"--connect tcp/127.0.0.1:{DEFAULT_ROUTER_PORT} (`mosquito router` runs one)"
        )
    return open_session(make_config(mode, args.connect, args.listen, args.zenoh_config, extra))


# ---- the live viewer's session: a known Zenoh id, and the router's QoS rule for it -----------


def viewer_zid(swarm: str, port: int = VIEWER_PORT) -> str:
    """The Zenoh id the viewer of `swarm` serving on `port` uses (32 hex digits)."""
    digest = hashlib.sha256(f"mosquito-viewer/{swarm}/{port}".encode()).hexdigest()
    return "f" + digest[:31]  # Zenoh refuses an id with a leading 0 digit


def viewer_qos(zids: Sequence[str]) -> dict[str, object]:
    """Router config (a `make_config(extra=...)` entry) that sends the viewers every sample with
    congestion control DROP, whatever the publisher asked for.

    The world and the agents publish with BLOCK. A viewer process that is frozen (SIGSTOP, a
    debugger, Ctrl-Z) stops reading its link; with BLOCK the router would wait for that link and
    stall the whole swarm (measured: agents declared lost). With this rule on the router,
    only the viewer loses samples."""
    return {"qos/network": [{
        "id": "mosquito-viewers-drop", "zids": list(zids), "messages": ["put", "delete"],
        "flows": ["egress"], "overwrite": {"congestion_control": "drop"}}]}


def serve_router(args: argparse.Namespace) -> int:
    """The handler of `mosquito router`: a router-mode session until Ctrl-C or SIGTERM."""
    import signal
    import threading

    listen = args.listen or [f"tcp/127.0.0.1:{args.port or DEFAULT_ROUTER_PORT}"]
    session = open_session(make_config("router", args.connect, listen, args.zenoh_config))
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(f"mosquito router: listening on {', '.join(listen)}; Ctrl-C to stop", flush=True)
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0

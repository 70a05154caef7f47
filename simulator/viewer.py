"""Starting the live Foxglove viewer (`python -m logs.foxglove_live`) from another command.

    add_foxglove_arg(parser)                       # --foxglove [PORT]
    proc = spawn_viewer(swarm, connect, port, scenario=...)   # ends with this process
    wait_viewer(session, swarm, proc=proc)         # its liveliness token alive/viewer/0
    stop_viewer(proc)                              # SIGINT, wait, SIGKILL (simulator.supervise)

`viewer_command(...)` is the bare command line; the viewer's Zenoh id and the router's QoS rule
for it are `agent.transport.viewer_zid` and `viewer_qos`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

from agent.errors import TransportError
from agent.keys import Keys
from agent.lifeline import child_env
from agent.transport import VIEWER_HOST, VIEWER_PORT
from simulator.supervise import stop_process


def port_arg(text: str) -> int:
    """argparse type of a TCP port, 0..65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port {text!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is not in 0..65535")
    return port


def add_foxglove_arg(parser: argparse.ArgumentParser) -> None:
    """`--foxglove [PORT]`: also start the live Foxglove viewer (args.foxglove: port or None)."""
    parser.add_argument(
        "--foxglove", nargs="?", type=port_arg, const=VIEWER_PORT, default=None, metavar="PORT",
        help=f"also serve the swarm live to Foxglove on ws://{VIEWER_HOST}:PORT "
             f"(default port {VIEWER_PORT}); see docs/foxglove.md")


def viewer_command(swarm: str, connect: Sequence[str], port: int = VIEWER_PORT,
                   host: str = VIEWER_HOST, scenario: Any = None) -> list[str]:
    """The viewer's command line. `scenario`: a preset name or TOML path, or a `Scenario` (it
    then travels as JSON on the command line)."""
    cmd = [sys.executable, "-m", "logs.foxglove_live", "--swarm", swarm, "--port", str(port),
           "--host", host]
    if hasattr(scenario, "to_dict"):
        cmd += ["--scenario-json", json.dumps(scenario.to_dict())]
    elif scenario is not None:
        cmd += ["--scenario", str(scenario)]
    for ep in connect:
        cmd += ["--connect", ep]
    return cmd


def spawn_viewer(swarm: str, connect: Sequence[str] | str, port: int = VIEWER_PORT,
                 host: str = VIEWER_HOST, scenario: Any = None,
                 **popen_kw: Any) -> subprocess.Popen:
    """Start the viewer as a child process (stdout/stderr inherited unless given).

    `scenario`: a preset name, a TOML path or a `Scenario`, for the rho_p / rho_a rings
    (default: fig5's).
    Wait for it with `wait_viewer` (its liveliness token); stop it with SIGINT (or
    `stop_viewer`). `popen_kw` go to `subprocess.Popen` (e.g. `start_new_session=True`); its
    `env` (default: this environment) names this process as the viewer's lifeline parent, so
    the viewer ends within seconds of this process, whatever kills it (`agent.lifeline`).
    """
    connect = [connect] if isinstance(connect, str) else list(connect)
    if not connect:
        raise TransportError("the Foxglove viewer needs a --connect endpoint (the run's router)")
    env = child_env(popen_kw.pop("env", None))
    return subprocess.Popen(viewer_command(swarm, connect, port, host, scenario), env=env,
                            **popen_kw)


def wait_viewer(session, swarm: str, timeout: float = 15.0,
                proc: subprocess.Popen | None = None) -> None:
    """Block until the viewer's liveliness token appears (TransportError after `timeout`)."""
    key = Keys(swarm).alive("viewer", 0)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise TransportError(f"the Foxglove viewer exited with code {proc.returncode} "
                                 "before it was ready (is the port free?)")
        if any(r.ok is not None for r in session.liveliness().get(key, timeout=0.5)):
            return
        time.sleep(0.05)
    raise TransportError(f"the Foxglove viewer did not come up within {timeout} s")


def stop_viewer(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGINT, wait up to `timeout`, then SIGKILL; the exit code."""
    return stop_process(proc, timeout)

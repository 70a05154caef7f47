"""Helpers for tests that start real processes: unique names, free ports, certain cleanup.

Every spawned process gets its own session (process group); `Procs.close()` sends SIGINT, waits,
then SIGKILLs the group, and runs even when a test fails (use the `procs` fixture). Nothing here
sleeps to wait for readiness: wait on a line, a file, or a Zenoh signal with a deadline.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path

from agent.transport import free_tcp_port

ROOT = Path(__file__).resolve().parent.parent


def unique_swarm(prefix: str = "t") -> str:
    """A swarm name no other test (or concurrent run) uses."""
    return f"{prefix}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{port or free_tcp_port()}"


class Procs:
    """A set of child processes that are always cleaned up."""

    def __init__(self) -> None:
        self.children: list[subprocess.Popen] = []

    def start(self, args: Sequence[str], *, python_module: bool = True, **kw) -> subprocess.Popen:
        """Start `python -m <args...>` (or a raw command) in its own process group."""
        cmd = [sys.executable, "-m", *args] if python_module else list(args)
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("cwd", ROOT)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.update(kw.pop("env", {}) or {})
        p = subprocess.Popen(cmd, start_new_session=True, env=env, **kw)
        self.children.append(p)
        return p

    def close(self, grace: float = 10.0) -> None:
        for p in self.children:
            if p.poll() is None:
                _signal_group(p, signal.SIGINT)
        deadline = time.monotonic() + grace
        for p in self.children:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            _signal_group(p, signal.SIGKILL)  # the group: grandchildren too
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover
                pass
            for stream in (p.stdout, p.stderr):
                if stream:
                    stream.close()


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def wait_for(predicate: Callable[[], object], timeout: float, what: str,
             interval: float = 0.02) -> object:
    """Poll `predicate` until it returns a truthy value; fail with `what` after `timeout` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover
        return True
    # a zombie still answers kill(0); read its state
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"

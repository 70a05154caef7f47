"""The one process supervisor: start children, wait for their liveliness tokens, stop them.

    child = Child(name, ["-m", module, *args], log_dir, env=None)
    tokens = Tokens(session, keys)           # alive/** of one swarm, through a ring channel
    tokens.wait([keys.alive("world", 0)], "the world", timeout, watch=[child], poll=None)
    wait_until(done, what, timeout, watch, poll=None, prefix="")   # any readiness predicate
    stop_all(children, grace=GRACE_S)        # SIGINT all, wait up to grace, SIGKILL each group
    child.stop(grace) / stop_process(proc, grace) / kill_group(pid, sig)

A `Child` is `[sys.executable, *args]` in its own session (process group), stdin from
/dev/null, stdout and stderr in `log_dir/<name>.out` and `.err` (`json_lines()`,
`stderr_tail()`), PYTHONUNBUFFERED=1 and `env` on top of the environment, and this process as
its lifeline parent (`agent.lifeline`: a child whose main calls `lifeline.install()` ends
within seconds of this process's death, whatever killed it). `Tokens.drain()`
empties its ring channel into `tokens.present`; `wait_until` polls its own channel (and `poll`)
every 20 ms and raises RunError when a watched child exits first or `timeout` [s] passes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from agent.errors import RunError
from agent.keys import Keys
from agent.lifeline import child_env

GRACE_S = 5.0
"""how long a child may take to exit after SIGINT before its group is killed [s]"""

POLL_S = 0.02
"""period of polling our own ring channels and files while waiting [s]"""

T = TypeVar("T")


class Child:
    """One supervised process in its own process group, output to files."""

    def __init__(self, name: str, args: list[str], log_dir: Path,
                 env: dict[str, str] | None = None):
        self.name = name
        self.out_path = log_dir / f"{name}.out"
        self.err_path = log_dir / f"{name}.err"
        env = child_env(dict(os.environ, PYTHONUNBUFFERED="1", **(env or {})))
        with open(self.out_path, "wb") as out, open(self.err_path, "wb") as err:
            self.proc = subprocess.Popen([sys.executable, *args], stdout=out, stderr=err,
                                         stdin=subprocess.DEVNULL, start_new_session=True,
                                         env=env)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, grace: float = GRACE_S) -> int | None:
        """SIGINT, wait up to `grace`, then SIGKILL the whole group; the exit code."""
        return stop_all([self], grace)[0]

    def json_lines(self) -> list[dict]:
        """The JSON objects the child printed on stdout, one per line."""
        out = []
        try:
            text = self.out_path.read_text(errors="replace")
        except OSError:
            return out
        for line in text.splitlines():
            line = line.strip()
            if line.startswith("{"):
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass
        return out

    def stderr_tail(self, lines: int = 8) -> str:
        try:
            return "\n".join(self.err_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def stop_all(children: Iterable[Child], grace: float = GRACE_S) -> list[int | None]:
    """SIGINT every child at once, wait up to `grace` for all, then SIGKILL each group."""
    children = list(children)
    for child in children:
        if child.alive():
            kill_group(child.pid, signal.SIGINT)
    deadline = time.monotonic() + grace
    codes = []
    for child in children:
        try:
            child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        kill_group(child.pid, signal.SIGKILL)  # the group: grandchildren too
        try:
            codes.append(child.proc.wait(timeout=5))
        except subprocess.TimeoutExpired:  # pragma: no cover
            codes.append(None)
    return codes


def stop_process(proc: subprocess.Popen, grace: float = GRACE_S) -> int | None:
    """Stop a process started elsewhere: SIGINT to it, wait up to `grace`, then SIGKILL (its
    group if it leads one, else the process alone); the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            if _leads_group(proc.pid):
                kill_group(proc.pid, signal.SIGKILL)
            else:
                proc.kill()
            proc.wait(timeout=grace)
    return proc.returncode


def _leads_group(pid: int) -> bool:
    try:
        return os.getpgid(pid) == pid
    except ProcessLookupError:
        return False


def kill_group(pid: int, sig: int) -> None:
    """Send `sig` to the process group `pid` leads (gone already: nothing)."""
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def wait_until(done: Callable[[], T], what: str, timeout: float,
               watch: Iterable[Child] = (), poll: Callable[[], None] | None = None,
               prefix: str = "", before: str | None = None,
               detail: Callable[[], str] | None = None) -> T:
    """Poll (`poll()`, then `done()`) until `done()` is truthy; its value.

    RunError "{prefix}{child} exited (code C) before {before or what}:" with the child's stderr
    tail if a watched child exits first, "{prefix}timed out after T s waiting for {what}"
    (plus `detail()`) after `timeout` [s]."""
    deadline = time.monotonic() + timeout
    while True:
        if poll is not None:
            poll()
        value = done()
        if value:
            return value
        for child in watch:
            if not child.alive():
                raise RunError(f"{prefix}{child.name} exited (code {child.proc.returncode}) "
                               f"before {before or what}:\n{child.stderr_tail()}")
        if time.monotonic() > deadline:
            more = detail() if detail is not None else ""
            raise RunError(f"{prefix}timed out after {timeout:.0f} s waiting for {what}{more}")
        time.sleep(POLL_S)  # polling our own ring channels and files, not waiting for readiness


class Tokens:
    """The liveliness tokens of one swarm (`alive/**`), seen through a ring channel."""

    def __init__(self, session: Any, keys: Keys, size: int = 4096):
        import zenoh

        self.present: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(
            keys.alive_all(), zenoh.handlers.RingChannel(size), history=True)

    def __contains__(self, key: str) -> bool:
        return key in self.present

    def drain(self) -> None:
        """Apply every token change received so far."""
        import zenoh

        while (s := self._sub.try_recv()) is not None:
            key = str(s.key_expr)
            if s.kind == zenoh.SampleKind.PUT:
                self.present.add(key)
            else:
                self.present.discard(key)

    def wait(self, keys: Sequence[str], what: str, timeout: float,
             watch: Iterable[Child] = (), poll: Callable[[], None] | None = None,
             prefix: str = "") -> None:
        """Until every key in `keys` is present (RunError as `wait_until`); `poll` runs in
        place of `drain` (it must drain)."""
        def missing() -> list[str]:
            return [k for k in keys if k not in self.present]

        wait_until(lambda: not missing(), what, timeout, watch, poll or self.drain, prefix,
                   before="it was ready",
                   detail=lambda: f" ({len(missing())} not ready, e.g. {missing()[0]})")

    def undeclare(self) -> None:
        self._sub.undeclare()

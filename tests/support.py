"""Helpers for tests that start real processes: unique names, free ports, certain cleanup.

Every spawned process gets its own session (process group); `Procs.close()` sends SIGINT, waits,
then SIGKILLs the group, and runs even when a test fails (use the `procs` fixture). Each one also
has the test process as its lifeline parent (`agent.lifeline`): if pytest itself is killed (a CI
timeout, kill -9), what it started ends within seconds instead of running on. Nothing here
sleeps to wait for readiness: wait on a line, a file, or a Zenoh signal with a deadline.

`live_processes(text)` and `descendants(pid)` read /proc (Linux) to find what is still running.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path

from agent.lifeline import ENV as LIFELINE
from agent.lifeline import child_env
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

    def start(self, args: Sequence[str], *, python_module: bool = True, lifeline: bool = True,
              **kw) -> subprocess.Popen:
        """Start `python -m <args...>` (or a raw command) in its own process group.

        `lifeline=False`: start it as a person would by hand, without $MOSQUITO_PARENT_PID (a
        guardian on a vehicle), so it does not end with the test process by itself."""
        cmd = [sys.executable, "-m", *args] if python_module else list(args)
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("cwd", ROOT)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.update(kw.pop("env", {}) or {})
        env = child_env(env) if lifeline else {k: v for k, v in env.items() if k != LIFELINE}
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


class StreamLines:
    """Every line of a child's text stream, read on a thread, so a test can wait for one
    without a blocking read (do not also `communicate()` on that stream)."""

    def __init__(self, stream, proc: subprocess.Popen | None = None) -> None:
        self.lines: list[str] = []
        self.proc = proc
        self._eof = threading.Event()
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in iter(stream.readline, ""):
            self.lines.append(line)
        self._eof.set()

    def text(self) -> str:
        return "".join(self.lines)

    def wait(self, text: str, timeout: float = 60.0) -> str:
        """The first line containing `text`; AssertionError, with what came, after `timeout`
        or once the stream ended without it (the process exited)."""
        def found() -> str | None:
            line = next((x for x in self.lines if text in x), None)
            if line is None and self._eof.is_set():
                code = self.proc.poll() if self.proc is not None else None
                raise AssertionError(f"the stream ended (exit code {code}) without a line "
                                     f"with {text!r}; got:\n{self.text()[-3000:]}")
            return line
        return wait_for(found, timeout, f"a line with {text!r}; got:\n{self.text()[-3000:]}")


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


def _stat(pid: int) -> list[str] | None:
    """/proc/PID/stat fields after the command name (state is [0], ppid [1], start time [19])."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def live_processes(text: str) -> dict[int, str]:
    """pid -> command line of every running (not zombie) process, other than this one, whose
    command line contains `text` (a swarm name, a log directory)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        stat = _stat(int(entry.name))
        if text in cmdline and stat is not None and stat[0] != "Z":
            found[int(entry.name)] = cmdline.strip()
    return found


def descendants(pid: int) -> set[tuple[int, str]]:
    """(pid, start time) of every running process below `pid` (the start time tells a reused
    pid from the one seen)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _stat(int(entry.name))
            if stat is not None and stat[0] != "Z":
                children.setdefault(int(stat[1]), []).append(int(entry.name))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            stat = _stat(child)
            if stat is not None:
                out.add((child, stat[19]))
                todo.append(child)
    return out


def still_running(seen: set[tuple[int, str]]) -> set[tuple[int, str]]:
    """Those of `seen` (from `descendants`) that still run: same pid, same start time, no
    zombie."""
    out = set()
    for pid, start in seen:
        stat = _stat(pid)
        if stat is not None and stat[0] != "Z" and stat[19] == start:
            out.add((pid, start))
    return out


def run_and_verify(scenario: Path | str, seed: int, record: Path, swarm: str,
                   *extra: str, timeout: float = 180) -> tuple[dict, dict]:
    """`mosquito run --scenario S --seed K --record R --json` in lockstep (or with `extra`
    flags), then `mosquito verify R --json`, as a user runs them; asserts both succeed and
    verify found the recording bit for bit; returns (the run's summary, verify's report).
    Every process is cleaned up, even when an assertion fails."""
    import json

    procs = Procs()
    try:
        p = procs.start(["agent.cli", "run", "--scenario", str(scenario), "--seed", str(seed),
                         "--record", str(record), "--json", "--swarm", swarm, *extra])
        out, err = p.communicate(timeout=timeout)
        assert p.returncode == 0, err.decode()[-3000:]
        lines = [ln for ln in out.decode().splitlines() if ln.startswith("{")]
        summary = json.loads(lines[-1])
        v = procs.start(["agent.cli", "verify", str(record), "--json"])
        vout, verr = v.communicate(timeout=timeout)
    finally:
        procs.close()
    assert v.returncode == 0, (vout + verr).decode()[-3000:]
    report = json.loads(vout)
    assert report["ok"] is True
    return summary, report

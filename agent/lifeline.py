"""A supervised child ends with its supervisor, whatever killed the supervisor. Stdlib only.

A supervisor (`simulator.supervise.Child`) starts each child with `MOSQUITO_PARENT_PID` set to
its own pid. The child's `main` calls `install()` before it opens anything:

- the variable is removed from the environment (a grandchild started by the child must not take
  a pid that is not its parent's for its own lifeline);
- on Linux, `prctl(PR_SET_PDEATHSIG, SIGUSR2)` asks the kernel to signal the child the moment
  the thread that forked it exits; the handler checks that the parent is really gone (the
  signal also fires when only the forking *thread* of a live parent ends) before acting;
- on every platform, a daemon thread compares `os.getppid()` with the recorded pid every
  `POLL_S` (a parent that died before `prctl` ran, or a platform without it).

When the parent is gone, the child gets SIGTERM, so its own SIGTERM handler runs the same
teardown as a Ctrl-C (the recorder finishes its MCAP file); if it is still alive `grace_s`
later (a teardown stuck on a router that died with the parent), it is killed outright.

A process started by hand (a guardian on a vehicle's companion computer, `mosquito agent` in a
terminal) has no `MOSQUITO_PARENT_PID`: `install()` does nothing, and the process keeps running
and reconnecting to its router on its own (docs/runtime.md, "Who ends with whom").
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

ENV = "MOSQUITO_PARENT_PID"
"""the environment variable a supervisor sets to its pid for each child"""

POLL_S = 0.25
"""period of the parent watch [s]"""

GRACE_S = 3.0
"""how long the child's own teardown may take after its parent died, before SIGKILL [s]"""

PR_SET_PDEATHSIG = 1
_state: dict[str, object] = {}


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """`env` (or a copy of os.environ) with this process as the lifeline parent."""
    out = dict(os.environ if env is None else env)
    out[ENV] = str(os.getpid())
    return out


def parent_pid() -> int | None:
    """The supervisor's pid this process watches, or None (started by hand)."""
    pid = _state.get("parent")
    return pid if isinstance(pid, int) else None


def install(grace_s: float = GRACE_S) -> int | None:
    """Watch the supervisor named by $MOSQUITO_PARENT_PID (see the module docstring); the pid
    watched, or None when the variable is absent (a process started by hand)."""
    raw = os.environ.pop(ENV, None)
    if raw is None or "parent" in _state:
        return parent_pid()
    try:
        parent = int(raw)
    except ValueError:
        print(f"lifeline: ignoring {ENV}={raw!r} (not a pid)", file=sys.stderr)
        return None
    _state["parent"] = parent
    _state["grace_s"] = grace_s
    if sys.platform.startswith("linux") and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGUSR2, _on_parent_signal)
        _prctl_pdeathsig(signal.SIGUSR2)
    threading.Thread(target=_watch, name="lifeline", daemon=True).start()
    if os.getppid() != parent:  # the parent died before the watch began
        _parent_gone()
    return parent


def _prctl_pdeathsig(sig: int) -> None:
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl: the watch thread remains
        pass


def _on_parent_signal(*_) -> None:
    if os.getppid() != _state.get("parent"):
        _parent_gone()


def _watch() -> None:
    parent = _state["parent"]
    while os.getppid() == parent:
        time.sleep(POLL_S)
    _parent_gone()


def _parent_gone() -> None:
    """SIGTERM to ourselves once, then SIGKILL after the grace period."""
    if _state.get("gone"):
        return
    _state["gone"] = True
    grace = float(_state.get("grace_s", GRACE_S))  # type: ignore[arg-type]
    killer = threading.Timer(grace, os.kill, (os.getpid(), signal.SIGKILL))
    killer.daemon = True
    killer.start()
    os.kill(os.getpid(), signal.SIGTERM)

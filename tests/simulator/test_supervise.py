"""The supervisor: a real child, its real liveliness token, its whole process group stopped."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from agent.errors import RunError
from agent.keys import Keys
from agent.transport import make_config, open_session
from simulator.supervise import Child, Tokens, kill_group, stop_all, stop_process, wait_until
from tests.support import StreamLines, endpoint, pid_alive, wait_for


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.fixture
def router():
    ep = endpoint()
    session = open_session(make_config("router", [], [ep]))
    try:
        yield session, ep
    finally:
        session.close()


def test_a_world_is_ready_on_its_token_and_stops_with_its_group(router, swarm_name, tmp_path):
    session, ep = router
    keys = Keys(swarm_name)
    tokens = Tokens(session, keys)
    world = Child("world", ["-m", "simulator", "--swarm", swarm_name, "--config", "static",
                  "--connect", ep], tmp_path)
    try:
        assert os.getpgid(world.pid) == world.pid  # its own session, its own group
        tokens.wait([keys.alive("world", 0)], "the world", 60.0, [world])
        assert keys.alive("world", 0) in tokens and world.alive()
        assert world.stop(grace=10.0) is not None
        assert _group_gone(world.pid) and not pid_alive(world.pid)
        wait_for(lambda: (tokens.drain(), keys.alive("world", 0) not in tokens)[1], 10.0,
                 "the world's token to go")
    finally:
        stop_all([world], grace=0.0)
        tokens.undeclare()
    assert world.out_path.parent == tmp_path and world.err_path.exists()


def test_a_child_that_ignores_sigint_is_killed_with_its_grandchildren(tmp_path):
    code = ("import signal, subprocess, sys, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
            "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)']); "
            "print('{\"grandchild\": %d}' % p.pid, flush=True); time.sleep(120)")
    child = Child("stubborn", ["-c", code], tmp_path)
    line = wait_until(lambda: child.json_lines(), "its line", 30.0, [child])
    grandchild = line[0]["grandchild"]
    codes = stop_all([child], grace=0.5)
    assert codes == [-signal.SIGKILL]
    wait_for(lambda: not pid_alive(grandchild), 10.0, "the grandchild to die")
    wait_for(lambda: _group_gone(child.pid), 10.0, "the group to be gone")  # once reaped


def test_waiting_fails_when_a_watched_child_exits_or_time_runs_out(tmp_path):
    child = Child("dies", ["-c", "import sys; print('boom', file=sys.stderr); sys.exit(3)"],
                  tmp_path)
    with pytest.raises(RunError, match=r"dies exited \(code 3\) before the thing:\nboom"):
        wait_until(lambda: False, "the thing", 30.0, [child])
    with pytest.raises(RunError, match="^x: timed out after 0 s waiting for nothing$"):
        wait_until(lambda: False, "nothing", 0.05, prefix="x: ")
    assert stop_all([child]) == [3]


def test_tokens_wait_names_what_is_missing(router, swarm_name):
    session, _ = router
    keys = Keys(swarm_name)
    tokens = Tokens(session, keys)
    try:
        with pytest.raises(RunError, match=r"waiting for 2 agents \(2 not ready, e\.g\. "):
            tokens.wait([keys.alive("agent", 0), keys.alive("agent", 1)], "2 agents", 0.1)
    finally:
        tokens.undeclare()


def test_stop_process_stops_a_process_started_elsewhere():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"],
                            stderr=subprocess.DEVNULL)
    # SIGINT, not SIGKILL: a KeyboardInterrupt (1), or death by SIGINT before Python's handler
    assert stop_process(proc, 10.0) in (1, -signal.SIGINT)
    assert not pid_alive(proc.pid)


# a lifeline child that reports each PR_SET_PDEATHSIG signal after the lifeline has handled it
# (had the lifeline judged the parent gone, its SIGTERM would have ended it before the line)
_SPY = """
import json, signal, time
from agent import lifeline
lifeline.install()
handler = signal.getsignal(signal.SIGUSR2)
def spy(*args):
    handler(*args)
    print(json.dumps({"pdeathsig": True}), flush=True)
signal.signal(signal.SIGUSR2, spy)
print(json.dumps({"ready": True}), flush=True)
time.sleep(600)
"""

# a supervisor that starts the spy from a thread, which ends once the spy is ready
_PARENT = """
import json, sys, threading, time
from pathlib import Path
from simulator.supervise import Child, wait_until
box = []
def spawn():
    child = Child("spy", ["-c", sys.argv[2]], Path(sys.argv[1]))
    wait_until(lambda: child.json_lines(), "the spy", 60.0, [child])
    box.append(child)
thread = threading.Thread(target=spawn)
thread.start()
thread.join()
print(json.dumps({"spy": box[0].pid}), flush=True)
time.sleep(600)
"""


def test_a_child_started_from_a_thread_that_ends_lives_on_until_its_parent_dies(procs,
                                                                             tmp_path):
    """PR_SET_PDEATHSIG fires when the *thread* that forked the child exits: the lifeline
    checks that the parent process is really gone before it ends the child."""
    parent = procs.start([sys.executable, "-c", _PARENT, str(tmp_path), _SPY],
                         python_module=False, text=True)
    line = StreamLines(parent.stdout, parent).wait('"spy"')  # out once the thread has ended
    spy = json.loads(line)["spy"]
    try:
        out = tmp_path / "spy.out"
        wait_for(lambda: '"pdeathsig"' in out.read_text() or not pid_alive(spy), 30.0,
                 "the kernel's signal for the thread that forked the spy")
        assert pid_alive(spy), "the lifeline ended a child whose parent lives"
        assert '"pdeathsig"' in out.read_text() and parent.poll() is None
        os.kill(parent.pid, signal.SIGKILL)
        # gone within the lifeline's budget (GRACE_S = 3 s), here with stalls absorbed
        wait_for(lambda: not pid_alive(spy), 10.0, "the spy to end with its parent")
    finally:
        kill_group(spy, signal.SIGKILL)

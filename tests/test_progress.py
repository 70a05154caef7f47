"""Progress on long commands (agent.progress): a bar on stderr for a lockstep `mosquito run` and
for `mosquito verify` with `--progress`, by default only when stderr is a terminal, and never
with `--json`, whose stdout stays one JSON document.

The terminal is a real pseudo-terminal (the child's stderr), so "never with --json" is tested
where the bar would otherwise show; the same command without --json is the control.
"""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import struct
import sys
import termios
import threading

import pytest

from tests.support import Procs, unique_swarm

pytestmark = pytest.mark.skipif(sys.platform != "linux",
                                reason="pseudo-terminals as these tests use them: Linux")

#: a 4 s lockstep run of 3 guardians (200 ticks of 20 ms)
RUN = ["run", "--scenario", "fig5", "--agents", "3", "--seed", "1", "--duration", "4"]


def _mosquito(args: list[str], procs: Procs, *, tty: bool = False, timeout: float = 60.0
              ) -> tuple[int, str, str]:
    """Run `python -m agent.cli ARGS` (what `mosquito` runs); (exit code, stdout, stderr), with
    stderr a 100-column pseudo-terminal if `tty`."""
    if not tty:
        p = procs.start(["agent.cli", *args])
        out, err = p.communicate(timeout=timeout)
        return p.returncode, out.decode(), err.decode()
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    chunks: list[bytes] = []

    def drain() -> None:  # a pty's buffer is small: read while the child writes
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: every writer has closed the slave
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        p = procs.start(["agent.cli", *args], stderr=slave)
        os.close(slave)
        slave = -1
        out, _ = p.communicate(timeout=timeout)
        reader.join(timeout=10)
    finally:
        if slave >= 0:
            os.close(slave)
        os.close(master)
    return p.returncode, out.decode(), b"".join(chunks).decode(errors="replace")


def _frames(err: str) -> list[str]:
    """The bar's redraws and the other lines on stderr, one string each."""
    return [s.strip() for s in re.split(r"[\r\n]", err) if s.strip()]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A lockstep run with --progress (stderr a pipe: the bar only because it is forced)."""
    path = tmp_path_factory.mktemp("progress") / "run.mcap"
    procs = Procs()
    try:
        code, out, err = _mosquito([*RUN, "--swarm", unique_swarm("progress"), "--record",
                                    str(path), "--progress"], procs)
    finally:
        procs.close()
    assert code == 0, err
    return path, out, err


def test_a_lockstep_run_with_progress_shows_simulated_seconds_and_ticks_per_s(recorded):
    _, out, err = recorded
    bars = [f for f in _frames(err) if f.startswith("run:")]
    assert bars, err
    assert all(" sim s " in b for b in bars)
    # the last redraw is the world's end of the run: all 4 simulated seconds, with a rate
    last = re.search(r"(\d+)%\|.*\| ([\d.]+)/4 sim s \[.*, (\d+) ticks/s\]", bars[-1])
    assert last is not None, bars[-1]
    assert (last.group(1), float(last.group(2))) == ("100", 4.0)
    assert int(last.group(3)) > 0
    done = [float(re.search(r"\| ([\d.]+)/4 sim s", b).group(1)) for b in bars]
    assert done == sorted(done)  # the bar only moves forward
    assert "200 ticks (4 s simulated, lockstep)" in out  # the summary is on stdout, unchanged


def test_verify_with_progress_counts_every_verified_message(recorded, procs):
    from logs.reader import open_log
    from logs.run import Run
    from logs.verify import VERIFIED

    path, _, _ = recorded
    run = Run(open_log(path))
    total = sum(len(run.samples(t)) for t in VERIFIED)
    code, out, err = _mosquito(["verify", str(path), "--progress"], procs)
    assert code == 0 and "OK: bit for bit" in out, err
    bars = [f for f in _frames(err) if f.startswith("verify:")]
    parts = [re.search(r", ([a-z, ]+)\]$", b) for b in bars]
    assert [m.group(1) for m in parts if m][:2] == ["decoding", "frames"]
    assert re.search(rf"100%\|.*\| {total}/{total} msg \[", bars[-1]), bars[-1]


def test_run_on_a_terminal_shows_the_bar_and_with_json_does_not(procs):
    swarm = unique_swarm("progress-tty")
    code, out, err = _mosquito([*RUN, "--swarm", swarm, "--json"], procs, tty=True)
    assert code == 0, err
    assert json.loads(out)["ticks"] == 200  # stdout: one JSON document
    assert "sim s" not in err and "%|" not in err
    assert "mosquito run: 3 agents up" in err  # stderr was the terminal, and it was read
    code, out, err = _mosquito([*RUN, "--swarm", swarm + "-text"], procs, tty=True)
    assert code == 0, err
    assert "sim s" in err and "100%|" in err  # the control: same run, same terminal, text


def test_verify_on_a_terminal_shows_the_bar_and_with_json_does_not(recorded, procs):
    path, _, _ = recorded
    code, out, err = _mosquito(["verify", str(path), "--json"], procs, tty=True)
    assert code == 0
    report = json.loads(out)
    assert report["ok"] is True and report["commands_checked"] == 600  # 3 guardians x 200
    assert " msg " not in err and "verify:" not in err
    code, out, err = _mosquito(["verify", str(path)], procs, tty=True)
    assert code == 0 and "OK: bit for bit" in out
    assert "verify:" in err and " msg [" in err  # the control


def test_no_progress_wins_over_a_terminal(recorded, procs):
    path, _, _ = recorded
    code, out, err = _mosquito(["verify", str(path), "--no-progress"], procs, tty=True)
    assert code == 0 and "OK: bit for bit" in out
    assert "verify:" not in err


def test_progress_and_no_progress_exclude_each_other(procs):
    code, _, err = _mosquito(["verify", "x.mcap", "--progress", "--no-progress"], procs)
    assert code == 2 and "not allowed with argument" in err


def test_export_counts_frames_and_stays_out_of_its_json(recorded, procs, tmp_path):
    pytest.importorskip("foxglove")
    path, _, _ = recorded
    code, out, err = _mosquito(["export", str(path), "-o", str(tmp_path / "a.mcap"), "--json"],
                               procs, tty=True)
    assert code == 0, err
    assert json.loads(out)["frames"] == 200  # one per tick
    assert "export:" not in err
    code, out, err = _mosquito(["export", str(path), "-o", str(tmp_path / "b.mcap"),
                                "--progress"], procs)
    assert code == 0, err
    bars = [f for f in _frames(err) if f.startswith("export:")]
    assert bars and all("/200 [" in b for b in bars)  # out of the 200 recorded clocks

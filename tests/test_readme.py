"""The README's tour runs as written: every `mosquito ...` line between the
readme-test markers is executed, in order, in a fresh directory, as a user would type it."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys

import pytest

from tests.support import ROOT

#: what each subcommand of the tour must print (the README's claims, not just "it ran")
EXPECT = {
    "theory": "region R1",  # alpha = 0.5, Gamma = 0.9 is below Prop. 1's boundary
    "run": "captured by guardian 0",  # static ring, Gamma = 5 in R3, intruder through guardian 0
    "verify": "OK: bit for bit",
    "analyze": "capture   guardian 0",
    "plot": "wrote",
}


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- readme-test:begin.*?-->(.*?)<!-- readme-test:end -->", text, re.S)
    assert block, "README.md lost its readme-test markers"
    return [ln.strip() for ln in block.group(1).splitlines() if ln.strip().startswith("mosquito ")]


@pytest.mark.slow
def test_readme_tour_runs_as_written(tmp_path):
    commands = readme_commands()
    assert [shlex.split(c)[1] for c in commands] == list(EXPECT)
    for line in commands:
        args = shlex.split(line)[1:]
        done = subprocess.run([sys.executable, "-m", "agent.cli", *args], cwd=tmp_path,
                              capture_output=True, text=True, timeout=240)
        out = done.stdout + done.stderr
        assert done.returncode == 0, f"`{line}` exited {done.returncode}:\n{out[-2000:]}"
        assert EXPECT[args[0]] in out, f"`{line}` did not print {EXPECT[args[0]]!r}:\n{out[-2000:]}"
    png = tmp_path / "out" / "static.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""agent/cli.py: shell completion with argcomplete (the `[shell]` extra), as the shell asks for it.

The shell's completion function runs the command with $_ARGCOMPLETE, $COMP_LINE and
$COMP_POINT set and reads the candidates, separated by $_ARGCOMPLETE_IFS, from file descriptor
8 or, as here, from the file $_ARGCOMPLETE_STDOUT_FILENAME (argcomplete's own integration for
shells without fd 8). A normal start must not import argcomplete.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.support import ROOT

pytest.importorskip("argcomplete")


def complete(line: str, tmp_path) -> list[str]:
    """The candidates `mosquito` offers for the command line `line`, cursor at its end."""
    out = tmp_path / "candidates"
    env = dict(os.environ, _ARGCOMPLETE="1", _ARGCOMPLETE_IFS="\v", COMP_LINE=line,
               COMP_POINT=str(len(line)), _ARGCOMPLETE_STDOUT_FILENAME=str(out),
               _ARGCOMPLETE_SUPPRESS_SPACE="1")
    p = subprocess.run([sys.executable, "-m", "agent.cli"], env=env, cwd=ROOT,
                       capture_output=True, timeout=30)
    assert p.returncode == 0, p.stderr.decode()
    assert p.stdout == b""  # the candidates go to the shell's channel, nothing to stdout
    return out.read_text().split("\v")


def test_the_subcommands_are_offered(tmp_path):
    offered = set(complete("mosquito ", tmp_path))
    assert {"run", "sweep", "verify", "export", "animate", "hil", "theory"} <= offered


def test_a_prefix_completes_to_its_subcommand(tmp_path):
    assert complete("mosquito sw", tmp_path) == ["sweep"]
    assert complete("mosquito ver", tmp_path) == ["verify"]


def test_sweep_f_completes_to_the_two_figures(tmp_path):
    assert sorted(complete("mosquito sweep f", tmp_path)) == ["fig5", "fig6"]


def test_the_options_of_a_subcommand_are_offered(tmp_path):
    offered = set(complete("mosquito verify --", tmp_path))
    assert {"--json", "--jobs", "--progress", "--no-progress"} <= offered


def test_the_marker_is_where_argcomplete_looks_for_it():
    """Global completion (activate-global-python-argcomplete) reads the first 1024 bytes of the
    entry point's module for the marker."""
    assert b"PYTHON_ARGCOMPLETE_OK" in (ROOT / "agent" / "cli.py").read_bytes()[:1024]


def test_a_normal_start_does_not_import_argcomplete():
    code = ("import sys, agent.cli\n"
            "sys.argv = ['mosquito', '--help']\n"
            "try:\n    agent.cli.main()\nexcept SystemExit:\n    pass\n"
            "print('argcomplete' in sys.modules, file=sys.stderr)")
    env = {k: v for k, v in os.environ.items() if not k.startswith("_ARGCOMPLETE")}
    p = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                       text=True, timeout=30)
    assert "usage: mosquito" in p.stdout
    assert p.stderr.strip().splitlines()[-1] == "False"


def test_the_readme_registration_command_runs():
    """`register-python-argcomplete mosquito` (README) prints the shell function for it."""
    script = os.path.join(os.path.dirname(sys.executable), "register-python-argcomplete")
    if not os.path.exists(script):
        pytest.skip("argcomplete's scripts are not next to this Python")
    for shell in ("bash", "fish"):
        p = subprocess.run([script, "--shell", shell, "mosquito"], capture_output=True,
                           text=True, timeout=30, check=True)
        assert "mosquito" in p.stdout and "_ARGCOMPLETE" in p.stdout

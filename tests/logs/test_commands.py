"""logs.commands: registration only; without the optional extras the core commands still run
and the others name the extra to install."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from agent.config import load_scenario, with_overrides
from tests.logs.lockstep import simulate_log
from tests.support import ROOT

#: a `mosquito` whose optional dependencies are not installed
NO_EXTRAS = """
import importlib.abc, sys
BLOCKED = {"foxglove", "matplotlib", "tqdm", "imageio", "PIL"}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Block())
from agent.cli import main
code = main(sys.argv[1:])
loaded = sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)
print("LOADED", loaded, file=sys.stderr)
sys.exit(code)
"""


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    sc = with_overrides(load_scenario("fig5"), {"swarm.n": 2, "timing.duration_s": 0.4})
    path = tmp_path_factory.mktemp("cmds") / "run.mcap"
    simulate_log(path, sc, 3, "cmds")
    return path


def _bare(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_EXTRAS, *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_registration_adds_every_log_command_and_handlers_live_elsewhere():
    import argparse

    from logs import commands

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    commands.register(sub)
    names = ("record", "replay", "verify", "analyze", "plot", "info", "export", "animate", "view")
    assert tuple(sub.choices) == names
    args = parser.parse_args(["verify", "x.mcap"])
    assert args.handler.__module__ == "logs.commands" and callable(args.handler)


@pytest.mark.parametrize("cmd", ["verify", "analyze", "info"])
def test_core_commands_run_without_the_extras(cmd, small_log):
    r = _bare(cmd, small_log, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)
    assert "LOADED []" in r.stderr


@pytest.mark.parametrize("cmd, extra", [("plot", "plot"), ("export", "foxglove"),
                                        ("animate", "plot")])
def test_a_missing_extra_is_named_in_one_line(cmd, extra, small_log, tmp_path):
    out = tmp_path / ("x.png" if cmd == "plot" else "x.gif" if cmd == "animate" else "x.mcap")
    r = _bare(cmd, small_log, "-o", out)
    assert r.returncode == 2
    first = r.stderr.splitlines()[0]
    assert f"pip install 'mosquito-swarm[{extra}]'" in first and "Traceback" not in r.stderr
    assert not out.exists()


def test_record_help_needs_no_extra():
    r = _bare("record", "--help")
    assert r.returncode == 0 and "--metadata-json" in r.stdout and "LOADED" not in r.stdout

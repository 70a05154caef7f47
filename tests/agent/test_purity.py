"""The pure core imports numpy and the standard library only: never zenoh, never serial."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PURE = [
    "agent.config",
    "agent.control",
    "agent.perception",
    "agent.controller",
    "agent.theory",
    "agent.wire",
    "simulator.dynamics",
    "simulator.initial",
    "simulator.outcome",
    "agent.faults",
    "agent.security",
    "simulator.batch",
    "simulator.stats",
    "ground_station.framing",
    "ground_station.sticks",
    "ground_station.natnet",
]
FORBIDDEN = ("zenoh", "serial")

PROBE = """
import importlib, json, sys
forbidden = {forbidden!r}
report = {{}}
for name in {modules!r}:
    importlib.import_module(name)
    report[name] = sorted(m for m in sys.modules if m.split(".")[0] in forbidden)
print(json.dumps(report))
"""


def test_pure_modules_do_not_load_zenoh_or_serial():
    code = PROBE.format(forbidden=FORBIDDEN, modules=PURE)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True)
    report = json.loads(out.stdout)
    assert list(report) == PURE
    loaded = {name: mods for name, mods in report.items() if mods}
    assert not loaded, f"pure modules loaded {loaded}"


@pytest.mark.parametrize("name", PURE)
def test_pure_modules_have_no_transport_import_statement(name):
    # also catches imports deferred into function bodies
    path = ROOT / (name.replace(".", "/") + ".py")
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] in FORBIDDEN]
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.split(".")[0] in FORBIDDEN:
                found.append(node.module)
    assert not found, f"{name} imports {found}"


def test_theory_and_its_command_registration_stay_light():
    # `mosquito --help` registers every command: the theory command must not load matplotlib
    code = ("import sys, argparse, agent.theory, agent.theory_cmd as t; "
            "t.register(argparse.ArgumentParser().add_subparsers()); "
            "print(int('matplotlib' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True)
    assert out.stdout.strip() == "0"

"""The agent installs alone: the wheel, without extras, in a fresh virtual environment.

A vehicle's onboard computer needs the agent, not the plots. The test builds the wheel from this
tree, installs it with its runtime dependencies only into a new venv, runs a short recorded
lockstep swarm with that install (from a folder outside the source tree, so nothing is imported
from it), verifies it, and checks that a command needing an extra names the extra to install.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.support import ROOT, unique_swarm

EXTRAS_ONLY = ("matplotlib", "tqdm", "foxglove", "dask", "pytest", "hypothesis")


def _run(args, **kw):
    return subprocess.run(args, capture_output=True, text=True, timeout=600, **kw)


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    # build from a clean copy: setuptools keeps a build/ folder whose stale files would ship
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "out", "*.egg-info", "__pycache__", ".*_cache",
        ".hypothesis", "*.mcap"))
    built = _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w",
                  str(tmp / "dist"), str(src)])
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = (tmp / "dist").glob("mosquito_swarm-*.whl")
    made = _run([sys.executable, "-m", "venv", str(tmp / "venv")])
    assert made.returncode == 0, made.stderr
    bin_ = tmp / "venv" / "bin"
    installed = _run([str(bin_ / "python"), "-m", "pip", "install", "--quiet", str(wheel)])
    assert installed.returncode == 0, installed.stderr[-2000:]
    return tmp, bin_


@pytest.mark.slow
def test_the_wheel_without_extras_runs_records_and_verifies_a_swarm(venv):
    tmp, bin_ = venv
    listed = _run([str(bin_ / "python"), "-m", "pip", "list", "--format", "json"])
    names = {p["name"].lower().replace("_", "-") for p in json.loads(listed.stdout)}
    assert {"eclipse-zenoh", "numpy", "msgpack", "pyserial", "mcap", "tomli-w"} <= names
    assert not names & set(EXTRAS_ONLY), names & set(EXTRAS_ONLY)

    rec = tmp / "run.mcap"
    run = _run([str(bin_ / "mosquito"), "run", "--scenario", "fig5", "--agents", "3",
                "--seed", "2", "--duration", "2", "--swarm", unique_swarm("wheel"),
                "--record", str(rec), "--json"], cwd=tmp)
    assert run.returncode == 0, run.stderr[-2000:]
    summary = json.loads(run.stdout)
    assert summary["ticks"] == 100 and summary["agents_lost"] == []
    assert summary["record"]["written"] == summary["record"]["received"] > 300

    verify = _run([str(bin_ / "mosquito"), "verify", str(rec)], cwd=tmp)
    assert verify.returncode == 0 and "bit for bit" in verify.stdout, verify.stdout + verify.stderr

    agent = _run([str(bin_ / "python"), "-m", "agent", "--help"], cwd=tmp)
    assert agent.returncode == 0 and "--id" in agent.stdout


@pytest.mark.slow
def test_a_command_that_needs_an_extra_says_which(venv):
    tmp, bin_ = venv
    plot = _run([str(bin_ / "mosquito"), "theory", "--plot", str(tmp / "fig3.png")], cwd=tmp)
    assert plot.returncode == 2
    assert "pip install 'mosquito-swarm[plot]'" in plot.stderr and plot.stderr.count("\n") == 1

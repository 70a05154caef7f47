"""The plug-in points as a user meets them (docs/strategies.md, "A worked example").

The example distribution tests/plugins/mosquito_example_plugin (the `sprint` intruder and the
`ring` swarming law) is installed with pip into a directory of this session, never into the
venv, and put on PYTHONPATH for the subprocesses: `mosquito strategies` lists it, a lockstep
`mosquito run` flies it, `mosquito verify` re-runs it bit for bit, and both Monte Carlo engines
(`simulator.batch` through `simulator.sweep`, and `simulator.multi` through the intruder study's
cells) give that run's captures for its seed. A scenario naming a strategy that is not installed
is refused before anything starts.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agent import intruders, laws
from agent.cli import main as cli_main
from agent.config import load_scenario
from agent.control import guardian_accel, law_params, saturate
from agent.intruders import Body, Course, IntruderState, Sensed
from tests.support import Procs, unique_swarm

ROOT = Path(__file__).resolve().parent.parent
PLUGIN = ROOT / "tests" / "plugins" / "mosquito_example_plugin"
DIST = "mosquito-example-plugin"
#: the seed of the lockstep runs: the first sprint escapes, the second is captured (K = 2), and
#: a straight intruder is captured (K = 1); any seed must agree, this one shows both outcomes
SEED = 6
BUILTIN_STRATEGIES = ("decoy", "evasive", "offset", "straight", "weave")
#: the project's own laws: `paper` (built in) and `shape` (registered by its entry point only)
PROJECT_LAWS = ["paper", "shape"]


def scenario_toml(strategy: str = "sprint", count: int = 2, params: str | None = "{ boost = 1.1 }"
                  ) -> str:
    """Fig. 5's physics with 6 guardians for 6 s, flying the `ring` law against `count`
    intruders of `strategy`."""
    text = textwrap.dedent(f"""\
        name = "ring-example"
        seed = 0

        [vehicle]
        u_max = 1.0

        [perception]
        rho_p = 0.5
        rho_a = 1.0

        [gains]
        c = 0.5
        b = 3.0
        k_center = 100.0

        [swarm]
        n = 6
        formation = "orbit"
        r_min = 0.3
        v_max = 1.2
        spin = "random"
        law = "ring"
        law_params = {{ radius_m = 0.6, speed = 0.6, k_space = 0.05 }}

        [intruder]
        gamma = 0.9
        arrival_window_s = [3.0, 4.0]
        strategy = "{strategy}"
        count = {count}
        """)
    if params:
        text += f"params = {params}\n"
    return text + "\n[timing]\ndt = 0.02\nduration_s = 6.0\ncapture_hold_s = 1.0\n"


def _builds_without_isolation() -> bool:
    """Whether this venv's setuptools can build a wheel by itself (bdist_wheel: setuptools >=
    70.1, or the `wheel` package): then the install needs no index at all."""
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return False
    major_minor = tuple(int(x) for x in version.split(".")[:2] if x.isdigit())
    if major_minor >= (70, 1):
        return True
    try:
        importlib.metadata.version("wheel")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory) -> dict[str, str]:
    """The environment of a shell where the example plug-in is pip-installed (to a directory
    of this session, on PYTHONPATH; the venv is not touched)."""
    tmp = tmp_path_factory.mktemp("plugin")
    src = tmp / "src"  # build from a copy: setuptools leaves build/ and *.egg-info behind
    shutil.copytree(PLUGIN, src, ignore=shutil.ignore_patterns("build", "*.egg-info",
                                                               "__pycache__"))
    site = tmp / "site"
    cmd = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site)]
    if _builds_without_isolation():
        cmd += ["--no-build-isolation", "--no-index"]  # offline, with the venv's setuptools
    # otherwise pip builds in isolation, taking setuptools from the configured index (as
    # tests/test_wheel.py does): the venv's setuptools (< 70.1, no `wheel`) cannot build alone
    done = subprocess.run([*cmd, str(src)], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (site / "mosquito_example_plugin" / "ring.py").is_file()
    path = os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def _cli(*args: str, env: dict[str, str] | None = None, timeout: float = 60
         ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _python(code: str, env: dict[str, str]) -> dict:
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


# ---- listing --------------------------------------------------------------------------------


def test_strategies_lists_the_plugins_with_their_distribution(plugin_env):
    done = _cli("strategies", "--json", env=plugin_env)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    strategies = {s["name"]: s for s in data["intruders"]["strategies"]}
    swarm_laws = {w["name"]: w for w in data["laws"]["laws"]}
    assert data["intruders"]["group"] == "mosquito.intruders"
    assert data["laws"]["group"] == "mosquito.laws"
    sprint, ring = strategies["sprint"], swarm_laws["ring"]
    assert sprint["origin"] == DIST and ring["origin"] == DIST
    assert sprint["entry_point"] == "mosquito_example_plugin.sprint:SPRINT"
    assert ring["entry_point"] == "mosquito_example_plugin.ring:RING"
    assert sprint["reactive"] is True and sprint["bodies"] == 1
    assert [(p["name"], p["type"], p["default"]) for p in sprint["params"]] == [
        ("boost", "float", 1.5), ("u_frac", "float", 1.0)]
    assert "v_T" in sprint["params"][0]["doc"]  # the field's docstring, with its unit
    assert ring["neighbours"] is True
    assert [p["name"] for p in ring["params"]] == ["radius_m", "speed", "k_spring", "k_damp",
                                                   "k_speed", "k_space"]
    assert next(p for p in ring["params"] if p["name"] == "radius_m")["doc"].endswith("[m]")
    # the built-ins are there as before, from the project
    assert set(BUILTIN_STRATEGIES) | {"sprint"} == set(strategies)
    assert {s["origin"] for n, s in strategies.items() if n != "sprint"} == {"mosquito-swarm"}
    assert strategies["decoy"]["bodies"] == 2 and strategies["evasive"]["reactive"] is True
    assert set(swarm_laws) == {"paper", "shape", "ring"}
    text = _cli("strategies", env=plugin_env)
    assert text.returncode == 0
    assert f"sprint  [{DIST}: mosquito_example_plugin.sprint:SPRINT]" in text.stdout
    assert "boost: float = 1.5" in text.stdout


def test_the_venv_itself_is_untouched():
    done = _cli("strategies", "--json", env={k: v for k, v in os.environ.items()
                                             if k != "PYTHONPATH"})
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert [s["name"] for s in data["intruders"]["strategies"]] == list(BUILTIN_STRATEGIES)
    assert [w["name"] for w in data["laws"]["laws"]] == PROJECT_LAWS


def test_a_broken_plugin_is_one_line_naming_it_and_exit_2(monkeypatch, capsys):
    real = importlib.metadata.entry_points
    broken = importlib.metadata.EntryPoint("wobble", "no_such_plugin_module:WOBBLE",
                                           laws.GROUP)

    def entry_points(**kw):
        found = real(**kw)
        return [*found, broken] if kw.get("group") == laws.GROUP else found

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    laws.registry.cache_clear()
    try:
        assert cli_main(["strategies"]) == 2
    finally:
        laws.registry.cache_clear()
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("mosquito strategies: error: the mosquito.laws plug-in 'wobble'")
    assert "no_such_plugin_module:WOBBLE" in err and "does not load" in err


def test_a_scenario_naming_an_uninstalled_strategy_is_refused_before_anything_starts(
        tmp_path, plugin_env):
    path = tmp_path / "sprint.toml"
    path.write_text(scenario_toml())
    bare = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = _cli("run", "--scenario", str(path), "--swarm", unique_swarm("plug-refuse"),
                env=bare, timeout=30)
    assert done.returncode == 2
    assert "unknown intruder strategy 'sprint': installed are " + ", ".join(
        BUILTIN_STRATEGIES) in done.stderr
    assert "agents up" not in done.stderr and done.stdout == ""
    # with the plug-in installed, another unknown name lists it among the installed
    done = _cli("run", "--scenario", str(path), "--intruder-strategy", "spiral", "--swarm",
                unique_swarm("plug-refuse"), env=plugin_env, timeout=30)
    assert done.returncode == 2
    assert ("unknown intruder strategy 'spiral': installed are decoy, evasive, offset, sprint, "
            "straight, weave") in done.stderr
    assert "agents up" not in done.stderr


# ---- the two plug-ins' own properties (in process, from the source) -------------------------


@pytest.fixture
def example(monkeypatch):
    monkeypatch.syspath_prepend(str(PLUGIN))
    from mosquito_example_plugin import ring, sprint

    yield ring, sprint
    for name in [m for m in sys.modules if m.split(".")[0] == "mosquito_example_plugin"]:
        del sys.modules[name]


def test_the_ring_is_an_orbit_the_vehicle_flies(example):
    ring, _ = example
    q = ring.RingParams()
    r, v = np.array([[q.radius_m, 0.0]]), np.array([[0.0, -q.speed]])  # clockwise on the ring
    s = ring.ring_accel(r, v, None, None, q)
    np.testing.assert_allclose(s, [[-q.speed**2 / q.radius_m, 0.0]], atol=1e-15)  # centripetal
    # from Fig. 5's blended orbit, every guardian settles on |r| = R at speed V, its own spin
    sc = load_scenario("fig5", {"swarm.n": 6})
    p = replace(law_params(sc), law=ring.RING, law_args=q)
    rng = np.random.default_rng(1)
    from simulator.initial import initial_guardians

    pos, vel = initial_guardians(sc, rng)
    spin0 = np.sign(pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0])
    dt = sc.timing.dt
    for _ in range(int(20.0 / dt)):  # semi-implicit Euler with the vehicle's bound (A3)
        a = saturate(guardian_accel(pos, vel, 0.0, None, None, None, None, None, p),
                     sc.vehicle.u_max)
        vel = vel + a * dt
        pos = pos + vel * dt
    np.testing.assert_allclose(np.hypot(pos[:, 0], pos[:, 1]), q.radius_m, rtol=0.02)
    np.testing.assert_allclose(np.hypot(vel[:, 0], vel[:, 1]), q.speed, rtol=0.02)
    assert np.array_equal(np.sign(pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]), spin0)
    # it broadcasts over (trials x guardians), with neighbours
    from agent.laws import Neighbours

    rr = np.random.default_rng(2).normal(size=(3, 6, 2))
    vv = np.random.default_rng(3).normal(size=(3, 6, 2))
    nb = Neighbours(np.broadcast_to(rr[:, None], (3, 6, 6, 2)),
                    np.broadcast_to(vv[:, None], (3, 6, 6, 2)), ~np.eye(6, dtype=bool)[None]
                    .repeat(3, axis=0))
    q2 = replace(q, k_space=0.1)
    whole = ring.ring_accel(rr, vv, nb, None, q2)
    assert whole.shape == (3, 6, 2)
    one = ring.ring_accel(rr[1, 2], vv[1, 2], Neighbours(rr[1], vv[1], nb.mask[1, 2]), None, q2)
    assert np.array_equal(whole[1, 2], one)


def test_the_sprint_speeds_up_along_its_course_once_it_senses_a_guardian(example):
    _, sprint = example
    body = Body(speed=1.0, u_max=1.0, sense_range=1.0, dt=0.1)
    params = sprint.SprintParams(boost=1.3)
    course = Course(np.array([[-2.0, 0.0]]), np.array([[1.0, 0.0]]))
    s = IntruderState(course.at(0.0), course.v.copy(), course, np.zeros(1, np.int8))
    far = Sensed(np.array([[[5.0, 5.0]]]), np.zeros((1, 1, 2)), np.array([[False]]))
    near = Sensed(np.array([[[0.0, 0.5]]]), np.zeros((1, 1, 2)), np.array([[True]]))
    s = sprint.SPRINT.step(params, body, s, 0.1, far)
    assert np.array_equal(s.pos, course.at(0.1)) and s.mode[0] == 0
    speeds = []
    for k in range(2, 12):
        s = sprint.SPRINT.step(params, body, s, 0.1 * k, near if k == 2 else far)
        speeds.append(float(s.vel[0, 0]))
        assert s.pos[0, 1] == 0.0 and s.vel[0, 1] == 0.0 and s.mode[0] == 1  # on its line
    np.testing.assert_allclose(speeds[:3], [1.1, 1.2, 1.3])  # + u_max dt per tick, to 1.3 v_T
    assert speeds[-1] == pytest.approx(1.3)
    assert sprint.SPRINT.check(sprint.SprintParams(boost=0.9), body) is not None


# ---- the lockstep runs and the engines --------------------------------------------------------


@pytest.fixture(scope="module")
def runs(plugin_env, tmp_path_factory):
    """Two lockstep runs of seed SEED: the ring law against two sprints (recorded), and the
    ring law against one straight intruder (what `simulator.batch` models)."""
    tmp = tmp_path_factory.mktemp("plugin-runs")
    sprint_toml, straight_toml = tmp / "sprint.toml", tmp / "straight.toml"
    sprint_toml.write_text(scenario_toml())
    straight_toml.write_text(scenario_toml("straight", 1, None))
    record = tmp / "sprint.mcap"
    procs = Procs()
    out = {}
    try:
        for key, path, extra in (("sprint", sprint_toml, ["--record", str(record)]),
                                 ("straight", straight_toml, [])):
            p = procs.start(["agent.cli", "run", "--json", "--scenario", str(path), "--seed",
                             str(SEED), "--swarm", unique_swarm(f"plug-{key}"), *extra],
                            env={"PYTHONPATH": plugin_env["PYTHONPATH"]})
            stdout, stderr = p.communicate(timeout=90)
            assert p.returncode == 0, stderr.decode()[-3000:]
            out[key] = json.loads(stdout)
    finally:
        procs.close()
    return {**out, "record": record, "sprint_toml": sprint_toml,
            "straight_toml": straight_toml}


def test_a_lockstep_run_flies_the_plugin_law_and_strategy(runs):
    s = runs["sprint"]
    assert s["ticks"] == 300 and s["agents"] == 6 and s["seed"] == SEED
    assert [(i["id"], i["strategy"]) for i in s["intruders"]] == [(1000, "sprint"),
                                                                   (1001, "sprint")]
    assert s["captured_count"] == sum(i["captured"] for i in s["intruders"])
    # this seed shows both outcomes: one sprint escapes, one is caught
    assert [i["captured"] for i in s["intruders"]] == [False, True]
    assert runs["record"].stat().st_size > 0


def test_verify_replays_the_plugin_run_bit_for_bit(runs, plugin_env):
    done = _cli("verify", str(runs["record"]), env=plugin_env, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "OK: bit for bit" in done.stdout
    assert " 0 mismatches" in done.stdout and "mismatches" in done.stdout
    # without the plug-in installed the recorded scenario cannot be re-run: said, not guessed
    bare = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = _cli("verify", str(runs["record"]), env=bare, timeout=60)
    assert done.returncode == 2
    assert "unknown intruder strategy 'sprint'" in done.stderr


def test_the_batch_engine_flies_the_plugin_law_as_the_processes_do(runs, plugin_env):
    """simulator.batch (through simulator.sweep, in worker processes) against the lockstep run
    of the ring law and a straight intruder: the same capture, by the same guardian, at the same
    tick."""
    got = _python(f"""
        import json, math
        from agent.config import load_scenario
        from simulator.sweep import run_cells, run_outcomes

        sc = load_scenario({str(runs["straight_toml"])!r})
        cells = run_cells(sc, [{{}}], trials=3, seed={SEED}, workers=2, task_trials=1,
                          progress=False)
        o = run_outcomes(sc, 1, {SEED})
        t = float(o.t_capture[0])
        print(json.dumps({{"law": sc.swarm.law, "cells": cells[0].captured.tolist(),
                          "captured": bool(o.captured[0]), "capturer": int(o.capturer[0]),
                          "t_capture": None if math.isnan(t) else t}}))
        """, plugin_env)
    s = runs["straight"]
    assert got["law"] == "ring"
    assert s["captured"] is True  # so the comparison below is about a real pursuit
    assert got["cells"][0] == s["captured"] == got["captured"]
    assert got["capturer"] == s["capturer"]
    assert got["t_capture"] == pytest.approx(s["t_capture_s"], abs=1e-9)


def test_the_multi_engine_flies_the_plugin_strategy_as_the_processes_do(runs, plugin_env):
    """simulator.multi, directly and through the intruder study's cells, against the lockstep
    run of the ring law and two sprints: each intruder's capture, capturer and time."""
    got = _python(f"""
        import json
        import numpy as np
        from agent.config import load_scenario
        from simulator.intruder_study import run_study_cells
        from simulator.multi import simulate_multi

        sc = load_scenario({str(runs["sprint_toml"])!r})
        m = simulate_multi(sc, [{SEED}])
        cells = run_study_cells(sc, [{{}}], trials=1, seed={SEED}, workers=1, progress=False)
        nan = lambda a: [None if np.isnan(x) else float(x) for x in a]
        print(json.dumps({{"captured": m.captured[0].tolist(), "capturer": m.capturer[0].tolist(),
                          "t_capture": nan(m.t_capture[0]),
                          "cell": cells[0]["captured"][0].tolist(),
                          "cell_t": nan(cells[0]["t_capture"][0])}}))
        """, plugin_env)
    lock = runs["sprint"]["intruders"]
    assert got["captured"] == got["cell"] == [i["captured"] for i in lock]
    assert got["capturer"] == [-1 if i["capturer"] is None else i["capturer"] for i in lock]
    for t_engine, t_cell, i in zip(got["t_capture"], got["cell_t"], lock, strict=True):
        if i["t_capture_s"] is None:
            assert t_engine is None and t_cell is None
        else:
            assert t_engine == pytest.approx(i["t_capture_s"], abs=1e-9) == t_cell
    assert math.isfinite(lock[1]["t_capture_s"])


def test_registries_of_this_process_are_the_builtins():
    """The session's plug-in lives on the children's PYTHONPATH only."""
    assert set(intruders.registry()) == set(BUILTIN_STRATEGIES)
    assert sorted(laws.registry()) == PROJECT_LAWS

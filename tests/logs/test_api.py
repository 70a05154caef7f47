"""The notebook API (logs/api.py, simulator/results.py) and docs/api.md, which runs as written.

The page's `python` blocks run in order in one namespace, in a fresh directory holding the
page's recording (written in-process by tests/logs/lockstep.py, the world and agents of the
command the page shows) and the committed sweep results; a `text` block right after a block is
what that block must print.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from agent.config import load_scenario
from agent.errors import ConfigError, MissingExtraError
from agent.keys import Keys
from agent.messages import INTRUDER_ID, Command, Event, PoseCell, encode
from agent.perception import Kind, Phase
from logs import load_sweep, open_run
from logs.recorder import Recorder
from tests.logs.lockstep import simulate_log
from tests.support import ROOT

PAGE = ROOT / "docs" / "api.md"
#: the recording the page makes, and the run the test writes for it
RECORD = "mosquito run --scenario fig5 --agents 12 --seed 1 --duration 8 --record run.mcap"


def page_blocks() -> list[tuple[str, str | None]]:
    """(code, the output it must print or None) of every ```python block, in order."""
    fences = re.findall(r"^```(\w*)\n(.*?)^```$", PAGE.read_text(), re.S | re.M)
    out = []
    for n, (lang, body) in enumerate(fences):
        if lang == "python":
            follows = fences[n + 1] if n + 1 < len(fences) else ("", "")
            out.append((body, follows[1] if follows[0] == "text" else None))
    return out


def test_docs_api_runs_as_written(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    text = PAGE.read_text()
    assert f"```sh\n{RECORD}\n```" in text, "the page's recording is not the one this test makes"
    sc = load_scenario("fig5", {"swarm.n": 12, "timing.duration_s": 8.0, "seed": 1})
    simulate_log(tmp_path / "run.mcap", sc, 1, "api-doc")
    (tmp_path / "docs").mkdir()
    shutil.copytree(ROOT / "docs" / "data", tmp_path / "docs" / "data")
    monkeypatch.chdir(tmp_path)
    blocks = page_blocks()
    assert len(blocks) >= 6 and sum(want is not None for _, want in blocks) >= 5
    namespace: dict = {"__name__": "__api_md__"}
    for n, (code, want) in enumerate(blocks):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code, f"docs/api.md block {n + 1}", "exec"), namespace)
        if want is not None:
            assert out.getvalue() == want, f"block {n + 1} printed:\n{out.getvalue()}"
    for png in ("run.png", "fig5.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.pyplot as plt

    plt.close("all")


# ---- a run whose every message the test wrote ------------------------------------------------

TICKS = 10


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """Guardians 0 and 1 and the intruder in one cell; guardian 1 missing from tick 5's poses;
    guardian 2 commanding without ever having a pose; guardian 0 pursuing from tick 6."""
    path = tmp_path_factory.mktemp("api") / "run.mcap"
    sc = load_scenario("fig5", {"swarm.n": 3})
    keys = Keys("api-scripted")
    rec = Recorder(path, "api-scripted", {"scenario": sc.to_dict(), "seed": 4, "mode": "lockstep"})
    now = [1_700_000_000_000_000_000]

    def put(key, msg):
        now[0] += 1000
        rec.push(key, encode(msg), now[0])

    for k in range(TICKS):
        ids = [0, INTRUDER_ID] if k == 5 else [0, 1, INTRUDER_ID]
        kinds = [Kind.INTRUDER if i == INTRUDER_ID else Kind.GUARDIAN for i in ids]
        pos = np.array([[0.1 * k + i % 7, 0.2 * i % 3] for i in ids], dtype=float)
        vel = np.array([[float(i % 5), -0.5 * k] for i in ids])
        put(keys.pose(0, 0), PoseCell.build("world", k, 0.02 * k, (0, 0), ids, kinds, pos, vel,
                                            stamp=now[0]))
        for g in (0, 1, 2):
            pursuit = g == 0 and k >= 6
            put(keys.cmd(g), Command(g, k, 0.02 * k, (g + 0.25 * k, -1.0 * k),
                                     int(Phase.PURSUIT if pursuit else Phase.SWARMING),
                                     INTRUDER_ID if pursuit else None, (), (), None, 0, None,
                                     stamp=now[0]))
    put(keys.event("capture"), Event("capture", 8, 0.16, "world", {"guardian": 0}))
    rec.close("test")
    return path


def test_arrays_are_the_recorded_messages(scripted):
    run = open_run(scripted)
    assert run.info.seed == 4 and run.scenario.swarm.n == 3 and run.metadata["seed"] == "4"
    assert run.ticks.tolist() == list(range(TICKS))
    assert np.allclose(run.t, 0.02 * np.arange(TICKS), rtol=0, atol=1e-15)
    assert run.body_ids.tolist() == [0, 1, INTRUDER_ID]
    assert run.body_kinds.tolist() == ["guardian", "guardian", "intruder"]
    assert run.pos.shape == run.vel.shape == (TICKS, 3, 2)
    assert run.pos[3, 1].tolist() == [0.1 * 3 + 1, 0.2] and run.vel[3, 2].tolist() == [0.0, -1.5]
    assert np.isnan(run.pos[5, 1]).all() and np.isfinite(run.pos[4, 1]).all()
    # guardian 2 commanded but was never recorded: a column of NaN on the guardian axis
    assert run.guardian_ids.tolist() == [0, 1, 2]
    assert run.guardian_pos.shape == run.acc.shape == (TICKS, 3, 2)
    assert np.array_equal(run.guardian_pos[:, :2], run.pos[:, :2], equal_nan=True)
    assert np.isnan(run.guardian_pos[:, 2]).all()
    assert run.intruder_id == INTRUDER_ID and run.intruder_pos.shape == (TICKS, 2)
    assert run.intruder_pos[7].tolist() == [0.7 + INTRUDER_ID % 7, 0.2 * INTRUDER_ID % 3]
    assert run.acc[7, 2].tolist() == [2 + 1.75, -7.0] and run.acc[0, 0].tolist() == [0.0, 0.0]
    assert run.phase.shape == run.target.shape == (TICKS, 3)
    assert (run.phase[6:, 0] == Phase.PURSUIT).all() and (run.phase[:6, 0] == 0).all()
    assert (run.target[6:, 0] == INTRUDER_ID).all() and (run.target[:, 1:] == -1).all()
    assert np.isnan(run.h_des).all() and run.warnings == []
    d = run.distance(0, INTRUDER_ID)
    assert np.allclose(d, np.hypot(INTRUDER_ID % 7, 0.2 * INTRUDER_ID % 3))
    with pytest.raises(KeyError, match="body 2 is not in this recording"):
        run.distance(2, INTRUDER_ID)
    v_r, v_t = run.speed_split()
    assert v_r.shape == v_t.shape == (TICKS, 3) and np.isnan(v_r[:, 2]).all()
    # undefined at O (guardian 0 at tick 0) and where there is no pose (guardian 1, tick 5)
    undefined = np.zeros((TICKS, 2), dtype=bool)
    undefined[0, 0] = undefined[5, 1] = True
    assert (np.isnan(v_r[:, :2]) == undefined).all()
    speed = np.linalg.norm(run.guardian_vel[:, :2], axis=-1)
    assert np.allclose((v_r ** 2 + v_t ** 2)[:, :2][~undefined], (speed ** 2)[~undefined])


def test_analyses_are_the_dicts_of_mosquito_analyze(scripted, capsys):
    from agent.cli import main

    run = open_run(scripted)
    assert main(["analyze", str(scripted), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(json.dumps(run.analyze(series=True)))
    c = run.capture()
    assert c["captured"] and c["capturer"] == 0 and c["t_capture_s"] == 0.16
    assert run.pursuit()["time_in_pursuit_s"] == {"0": 4 * run.dt, "1": 0.0, "2": 0.0}
    assert run.closest_approach()["nearest_guardian"] == 1
    assert set(run.latency()) == {"pose", "cmd", "event"}
    assert run.latency()["cmd"]["n"] == 3 * TICKS
    assert run.dropped()["undecodable_in_log"] == 0


def test_to_pandas_is_tidy(scripted):
    run = open_run(scripted)
    df = run.to_pandas()
    assert list(df.columns) == ["t", "tick", "body", "kind", "x", "y", "vx", "vy", "phase",
                                "target", "ax", "ay"]
    # every body has a pose or a command in every tick (guardian 1 at tick 5: a command)
    assert len(df) == 4 * TICKS and df[(df.tick == 5) & (df.body == 1)].x.isna().all()
    row = df[(df.tick == 3) & (df.body == 1)].iloc[0]
    assert (row.x, row.y, row.vx, row.vy) == (0.1 * 3 + 1, 0.2, 1.0, -1.5)
    assert row.kind == "guardian" and row.phase == "swarming" and row.ax == 1.75
    g2 = df[df.body == 2]
    assert len(g2) == TICKS and g2.x.isna().all() and (g2.kind == "guardian").all()
    intruder = df[df.body == INTRUDER_ID]
    assert (intruder.kind == "intruder").all() and intruder.phase.isna().all()
    assert intruder.ax.isna().all() and intruder.target.isna().all()
    pursuit = df[df.phase == "pursuit"]
    assert pursuit.body.tolist() == [0] * 4 and (pursuit.target == INTRUDER_ID).all()
    assert len(pursuit) * run.dt == run.pursuit()["time_in_pursuit_s"]["0"]


def test_a_missing_pandas_names_the_extra(scripted, monkeypatch):
    run = open_run(scripted)
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` now fails
    with pytest.raises(MissingExtraError, match=r"mosquito-swarm\[notebook\]"):
        run.to_pandas()
    with pytest.raises(MissingExtraError, match=r"mosquito-swarm\[notebook\]"):
        load_sweep(ROOT / "docs" / "data" / "fig5_gamma0.5.json").to_pandas()


def test_logs_loads_the_api_on_first_use_only():
    code = ("import sys, logs, logs.layout\n"
            "before = sorted(m for m in sys.modules if m in ('logs.api', 'logs.reader', "
            "'simulator.results', 'pandas'))\n"
            "logs.open_run, logs.load_sweep\n"
            "try:\n    logs.nothing\nexcept AttributeError as e:\n    err = str(e)\n"
            "print(before, 'logs.api' in sys.modules, err)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert out.strip() == "[] True module 'logs' has no attribute 'nothing'"


# ---- sweeps ------------------------------------------------------------------------------------

DATA = ROOT / "docs" / "data"


def test_fig5_map_is_the_json_with_nan_where_no_orbit():
    sweep = load_sweep(DATA / "fig5_gamma0.5.json")
    raw = json.loads((DATA / "fig5_gamma0.5.json").read_text())
    m = sweep.map
    assert sweep.figure == "fig5" and sweep["map"] is m and m.shape == (20, 20)
    assert m.r_min.tolist() == raw["r_min"] and m.v_max.tolist() == raw["v_max"]
    infeasible = m.r_min[:, None] > m.v_max[None, :] ** 2 / raw["u_max"] * (1 + 1e-9)
    for name in ("p_capture", "ci95_low", "p_align", "p_align_bound"):
        a = m[name]
        assert a.shape == (20, 20) and (np.isnan(a) == infeasible).all()
        assert [[None if np.isnan(x) else x for x in row] for row in a.tolist()] == raw[name]
    assert "r_min" not in sweep.meta and "p_capture" not in sweep.meta
    assert sweep.meta["best"] == raw["best"] and sweep.meta["seed"] == raw["seed"]
    df = sweep.to_pandas()
    assert len(df) == 400 and df.p_capture.isna().sum() == infeasible.sum()
    cell = df[(df.r_min == m.r_min[3]) & (df.v_max == m.v_max[17])].iloc[0]
    assert cell.p_capture == raw["p_capture"][3][17]


def test_fig6_tables_maps_and_intervals():
    sweep = load_sweep(DATA / "fig6.json")
    raw = json.loads((DATA / "fig6.json").read_text())
    assert list(sweep.tables) == ["optima", "maps", "regions"]
    opt, maps = sweep.optima, sweep.maps
    assert opt.shape == (5, 5) and maps.shape == (5, 5, 13, 6)
    assert opt.ci95.shape == (5, 5, 2) and opt.ci95[1, 2].tolist() == raw["ci95"][1][2]
    assert maps.p_capture[4, 0, 7, 2] == raw["maps"][4][0][7][2]
    assert maps.p_align[0, 3, 12, 5] == raw["maps_align"][0][3][12][5]
    assert sweep.regions.cor1.tolist() == raw["regions"]["cor1"]
    df = sweep.to_pandas("optima")
    assert len(df) == 25 and {"ci95_low", "ci95_high", "eps_opt"} <= set(df.columns)
    assert len(sweep.to_pandas("maps")) == 5 * 5 * 13 * 6
    assert "optima" in sweep.meta  # the per-cell records stay as they are
    with pytest.raises(KeyError, match="no table 'map'"):
        sweep["map"]


def test_testbed_and_sensitivity_tables():
    tb = load_sweep(DATA / "testbed.json")
    raw = json.loads((DATA / "testbed.json").read_text())
    assert tb.curve.latency_s.tolist() == raw["curve"]["latency_s"]
    assert tb.curve.swarm_p.tolist() == [s["p"] for s in raw["curve"]["swarm"]]
    assert np.isnan(tb.h_des.h_des[0]) and tb.h_des.h_des[1:].tolist() == raw[
        "h_des_sensitivity"]["h_des"][1:]
    assert tb.dt.delay_ticks.tolist() == [r["delay_ticks"] for r in raw["dt_table"]]
    assert tb.latency_models.model.tolist() == [m["name"] for m in raw["latency_models"]["models"]]
    assert tb.latency_models.meta["fine_dt"] == raw["latency_models"]["fine_dt"]
    assert tb.meta["static_threshold_gamma"] == raw["static_threshold_gamma"]
    sens = load_sweep(DATA / "sensitivity.json")
    n = sens.n
    assert n.n_guardians.tolist() == sens.raw["n_map"]["n_guardians"]
    assert n.p_capture.shape == (8, 5)
    assert n.ci95_capture.shape == (8, 5, 2) and n.k_capture.dtype.kind == "i"
    assert sens.miss.miss_distance.shape == (7, 5) and "orbits" in n.meta


def test_a_fresh_sweep_loads(tmp_path, capsys):
    from agent.cli import main

    out = tmp_path / "f5.json"
    assert main(["sweep", "fig5", "--gamma", "0.9", "--grid", "3", "--trials", "4", "--refine",
                 "0", "--fresh-trials", "2", "--workers", "1", "--no-progress", "--json",
                 str(out)]) == 0
    capsys.readouterr()
    sweep = load_sweep(out)
    assert sweep.map.shape == (3, 3) and sweep.meta["trials"] == 4 and sweep.path == out
    assert np.isnan(sweep.map.p_capture[2, 0])  # R_min = 1.25 rho_a has no orbit at v_max/3


def test_what_is_not_a_sweep_is_refused(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not JSON"):
        load_sweep(bad)
    bad.write_text(json.dumps({"figure": "fig9"}))
    with pytest.raises(ConfigError, match="its figure is 'fig9'"):
        load_sweep(bad)

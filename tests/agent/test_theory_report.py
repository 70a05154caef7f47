"""`mosquito theory`: the JSON contract, the regions at known points, errors, and Fig. 3."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from agent.cli import main

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


def run_json(capsys, *args) -> dict:
    assert main(["theory", *args, "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, "one JSON object on one line"
    return json.loads(out[0])


def test_json_contract_at_alpha_one_half(capsys):
    s = run_json(capsys, "--alpha", "0.5", "--gamma", "0.9")
    assert {"alpha", "gamma", "region", "thresholds", "v0_over_vt"} <= set(s)
    assert (s["alpha"], s["gamma"], s["region"]) == (0.5, 0.9, "R1")
    t = s["thresholds"]
    assert set(t) == {"prop1", "cor1", "cor2"}
    assert t["prop1"] == 1.0 and t["cor1"] == pytest.approx(4.0)
    assert t["cor2"] == pytest.approx(1.2126, abs=1e-3)
    assert s["v0_over_vt"] == pytest.approx(math.sqrt(0.9 * 0.5 / 2))


@pytest.mark.parametrize("alpha,gamma,region", [
    (0.5, 0.5, "R1"),
    (0.5, 0.999, "R1"),
    (0.5, 1.0, None),  # Prop. 1 is strict: Gamma = 1 is not R1
    (0.5, 1.2, None),  # between Gamma = 1 and Cor. 2 (1.2122): no guarantee
    (0.5, 1.22, "R2"),
    (0.5, 4.0, "R2"),
    (0.5, 4.001, "R3"),
    (0.3086, 1.15, None),
    (0.3086, 1.16, "R2"),  # near the Cor. 2 curve's minimum, 1.15286
    (0.9, 1.9, None),  # Cor. 2 at 0.9: 1.98222
    (0.9, 2.0, "R2"),
    (0.9, 25.0, "R3"),
    (0.01, 2.05, "R3"),
])
def test_region_at_known_points(capsys, alpha, gamma, region):
    assert run_json(capsys, "--alpha", str(alpha), "--gamma", str(gamma))["region"] == region


def test_region_null_is_json_null(capsys):
    assert main(["theory", "--alpha", "0.5", "--gamma", "1.1", "--json"]) == 0
    assert '"region": null' in capsys.readouterr().out


def test_physical_form_of_the_testbed(capsys):
    s = run_json(capsys, "--u-max", "6", "--rho-a", "0.6", "--rho-p", "0.4", "--v-t", "2.9",
                 "--c", "4")
    assert s["alpha"] == pytest.approx(2 / 3) and s["gamma"] == pytest.approx(1.4269, abs=1e-4)
    assert s["region"] == "R2"
    assert s["physical"] == {"u_max": 6.0, "rho_a": 0.6, "rho_p": 0.4, "v_t": 2.9}
    assert s["v0"] == pytest.approx(math.sqrt(2.0))  # sqrt(6 (0.36 - 0.16) / 0.6)
    assert s["capture_speed_bound"] == pytest.approx(math.sqrt(4 * 0.2))
    assert s["v0_over_vt"] == pytest.approx(s["v0"] / 2.9)


def test_text_output(capsys):
    assert main(["theory", "--alpha", "0.5", "--gamma", "2"]) == 0
    out = capsys.readouterr().out
    assert "region R2" in out and "Cor. 2" in out and "1.21225" in out and "= 4 " in out


@pytest.mark.parametrize("args,needle", [
    (["--alpha", "0", "--gamma", "1"], "--alpha = 0.0 must be in (0, 1)"),
    (["--alpha", "1", "--gamma", "1"], "--alpha = 1.0 must be in (0, 1)"),
    (["--alpha", "1.5", "--gamma", "1"], "--alpha = 1.5"),
    (["--alpha", "-0.1", "--gamma", "1"], "--alpha = -0.1"),
    (["--alpha", "0.5", "--gamma", "0"], "--gamma = 0.0 must be > 0"),
    (["--alpha", "0.5", "--gamma", "-2"], "--gamma = -2.0"),
    (["--alpha", "nan", "--gamma", "1"], "--alpha = nan must be a finite number"),
    (["--alpha", "0.5"], "--gamma is missing"),
    (["--gamma", "2"], "--alpha is missing"),
    (["--alpha", "0.5", "--gamma", "2", "--u-max", "1"], "not both"),
    (["--alpha", "0.5", "--gamma", "2", "--c", "0.5"], "not both"),
    (["--u-max", "1", "--rho-a", "1"], "missing --rho-p, --v-t"),
    (["--u-max", "1", "--rho-a", "1", "--rho-p", "1", "--v-t", "1"], "(assumption A2)"),
    (["--u-max", "0", "--rho-a", "1", "--rho-p", "0.5", "--v-t", "1"], "--u-max = 0.0"),
    (["--u-max", "1", "--rho-a", "1", "--rho-p", "0.5", "--v-t", "1", "--c", "1"], "eq. (3)"),
    ([], "give --alpha and --gamma"),
])
def test_bad_arguments_exit_2_with_one_line(capsys, args, needle):
    assert main(["theory", *args]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mosquito theory: error: ")
    assert needle in lines[0]


def test_unparsable_number_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["theory", "--alpha", "half", "--gamma", "1"])
    assert info.value.code == 2
    assert "invalid float value: 'half'" in capsys.readouterr().err


def test_plot_writes_fig3(tmp_path, capsys):
    path = tmp_path / "fig3.png"
    assert main(["theory", "--plot", str(path)]) == 0
    assert str(path) in capsys.readouterr().out
    data = path.read_bytes()
    assert data.startswith(PNG) and 5_000 < len(data) < 150_000
    marked = tmp_path / "marked.png"
    s = run_json(capsys, "--alpha", "0.5", "--gamma", "0.9", "--plot", str(marked))
    assert s["plot"] == str(marked) and s["region"] == "R1"
    assert marked.read_bytes().startswith(PNG)
    assert main(["theory", "--plot", str(tmp_path / "no" / "such" / "dir.png")]) == 2
    assert "cannot write the figure" in capsys.readouterr().err


def test_committed_figure_is_small_png():
    data = (ROOT / "docs" / "img" / "fig3.png").read_bytes()
    assert data.startswith(PNG) and len(data) < 150_000


def test_help_explains_itself(capsys):
    with pytest.raises(SystemExit) as info:
        main(["theory", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for needle in ("--alpha", "--u-max", "--plot", "eq. 2", "Cor. 1"):
        assert needle in out


def test_real_process(tmp_path):
    cmd = [sys.executable, "-m", "agent.cli", "theory", "--alpha", "0.5", "--gamma", "0.9",
           "--json"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["region"] == "R1" and s["thresholds"]["cor1"] == pytest.approx(4.0)
    bad = subprocess.run(cmd[:4] + ["--alpha", "2", "--gamma", "1"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert bad.stdout == ""

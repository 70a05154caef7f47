"""plot: the three panels of Fig. 8a, 8b and 9 from a recorded run."""

from __future__ import annotations

import numpy as np
import pytest

from logs.plot import plot_run
from logs.reader import open_log


@pytest.mark.slow
def test_plot_writes_the_three_panels(recorded_run, tmp_path, capsys):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    out = tmp_path / "run.png"
    from agent.cli import main

    assert main(["plot", str(recorded_run.path), "-o", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    img = mpimg.imread(out)
    assert img.shape[0] > 400 and img.shape[1] > 800
    assert np.std(img[..., :3]) > 0.05  # not blank
    assert out.stat().st_size < 400_000


@pytest.mark.slow
def test_panels_hold_the_run(recorded_run, tmp_path, monkeypatch):
    """The artists drawn are the run's data: tails of 5 s, the pursuit distance, rho_p, rho_a."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from logs.run import Run

    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    log = open_log(recorded_run.path)
    plot_run(log, tmp_path / "p.png", tail_s=5.0, at_s=2.0)
    fig = figs[-1]
    a, b, c = fig.axes[:3]
    s = Run(log).tracks
    k = int(np.searchsorted(s.t, 2.0))
    tails = [ln for ln in a.get_lines() if len(ln.get_xdata()) > 1]
    assert len(tails) == 5  # 4 guardians and the intruder
    assert all(len(ln.get_xdata()) == k + 1 for ln in tails)  # 2 s < 5 s: from t = 0
    rho = sorted(ln.get_ydata()[0] for ln in c.get_lines() if len(set(ln.get_ydata())) == 1)
    assert rho == [0.5, 1.0]  # rho_p and rho_a marked
    pursuit = [ln for ln in c.get_lines() if ln.get_label() == "guardian 1"]
    assert pursuit and min(pursuit[0].get_ydata()) < 1.0  # held within rho_a
    assert {ln.get_label() for ln in b.get_lines()} >= {"radial |v_r|", "tangential |v_t|"}
    plt.close(fig)

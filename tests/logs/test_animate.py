"""`mosquito animate`: frames at the right times, bodies where and in the colour they should be."""

from __future__ import annotations

import builtins
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from agent.errors import LogError
from agent.perception import Phase
from logs.animate import _limits, _picture, animate
from logs.foxglove import INTRUDER_COLOUR, PHASE_COLOURS
from tests.logs.foxglove_runs import INTRUDER, synthetic_run
from tests.support import ROOT

SIZE = 240


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("anim")
    truth = synthetic_run(d / "run.mcap", "anim", n=4, ticks=250)
    return d / "run.mcap", truth


def _pixel(x: float, y: float, lim) -> tuple[int, int]:
    """Image (row, col) of a world point: the axes are the lower, centred 93 % square."""
    x0, x1, y0, y1 = lim
    col = (0.035 + (x - x0) / (x1 - x0) * 0.93) * SIZE
    row = SIZE - (y - y0) / (y1 - y0) * 0.93 * SIZE
    return int(round(row)), int(round(col))


def _near(img: np.ndarray, rc: tuple[int, int], rgb, tol: float = 0.12) -> bool:
    r, c = rc
    patch = img[max(0, r - 1): r + 2, max(0, c - 1): c + 2].reshape(-1, 3) / 255.0
    return bool(np.any(np.all(np.abs(patch - np.asarray(rgb)) < tol, axis=1)))


def test_gif_frames_show_the_run(run, tmp_path):
    path, truth = run
    out = tmp_path / "run.gif"
    s = animate(path, out, fps=10, speed=1.0, size_px=SIZE, progress=False)
    duration = (truth.ticks - 1) * truth.dt
    assert s.frames == int(duration * 10) + 1
    gif = Image.open(out)
    assert gif.n_frames == s.frames and gif.size == (SIZE, SIZE)
    pic, scenario = _picture(path)
    lim = _limits(pic.tracks, scenario.perception.rho_a)
    j = s.frames - 1  # the last frame: t = 4.9 s, after pursuit started at tick 78
    gif.seek(j)
    img = np.asarray(gif.convert("RGB"))
    k = int(round(j * 0.1 / truth.dt))
    assert truth.pursuit_tick < k
    for body, (x, y) in truth.pos[k].items():
        if body == INTRUDER:
            rgb = INTRUDER_COLOUR
        elif body == truth.pursuer:
            rgb = PHASE_COLOURS[Phase.PURSUIT]
        else:
            rgb = PHASE_COLOURS[Phase.SWARMING]
        assert _near(img, _pixel(x, y, lim), rgb), (body, rgb)
    gif.seek(0)
    first = np.asarray(gif.convert("RGB"))
    x, y = truth.pos[0][truth.pursuer]
    assert _near(first, _pixel(x, y, lim), PHASE_COLOURS[Phase.SWARMING])  # not yet pursuing


def test_window_and_speed(run, tmp_path):
    path, _ = run
    s = animate(path, tmp_path / "w.gif", fps=5, speed=2.0, start=1.0, end=3.0, size_px=128,
                progress=False)
    assert (s.sim_start_s, s.sim_end_s) == (1.0, 3.0)
    assert s.frames == int(2.0 * 5 / 2.0) + 1


def test_mp4_or_a_clear_refusal(run, tmp_path, monkeypatch):
    path, _ = run
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        pytest.skip("imageio-ffmpeg is not installed")
    s = animate(path, tmp_path / "run.mp4", fps=10, end=1.0, size_px=128, progress=False)
    assert s.bytes > 0 and (tmp_path / "run.mp4").read_bytes()[4:8] == b"ftyp"
    real_import = builtins.__import__

    def no_ffmpeg(name, *a, **kw):
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ffmpeg)
    with pytest.raises(LogError, match="imageio-ffmpeg"):
        animate(path, tmp_path / "again.mp4", end=0.5, size_px=128, progress=False)


def test_bad_requests(run, tmp_path):
    path, _ = run
    with pytest.raises(LogError, match=r"\.gif or an \.mp4"):
        animate(path, tmp_path / "run.avi", progress=False)
    with pytest.raises(LogError, match="spans"):
        animate(path, tmp_path / "x.gif", start=100.0, progress=False)
    r = subprocess.run([sys.executable, "-m", "agent.cli", "animate", str(tmp_path / "none.mcap"),
                        "-o", str(tmp_path / "x.gif")], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert r.returncode == 2 and "no such file" in r.stderr

"""`mosquito animate PATH -o run.gif|run.mp4`: the Fig. 8a view of a recorded run, moving.

Each video frame shows the run at one simulated time: every guardian coloured by its phase
(the colours of `logs.foxglove`), its trail over the last `trail_s` (5 s, as in Fig. 8a), the
rho_p and rho_a rings of a pursuer (A2), the intruder in red (several: each in its colour of
`logs.foxglove.intruder_colour`), a line from each pursuer to the body it chases, the protected
point O, and a star where a capture happened. Frames come from `logs.frames` (the same frames as
the Foxglove export). `speed` simulated seconds pass per video second; `fps` frames per video
second.

Encoders ship inside their wheels: GIF through imageio's pillow plugin; MP4 (H.264) through
imageio-ffmpeg's bundled ffmpeg binary, refused with a clear message when that package is not
installed. Nothing is downloaded at run time.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.errors import LogError
from agent.extras import require
from agent.perception import Phase
from agent.progress import bar as progress_bar
from logs.frames import Frame
from logs.run import Tracks

FORMATS = (".gif", ".mp4")


@dataclass
class AnimateSummary:
    output: str
    frames: int
    sim_start_s: float
    sim_end_s: float
    size_px: int
    bytes: int = 0


@dataclass
class _Picture:
    """What the animation draws: the frames of one pose source as arrays, and the captures."""

    tracks: Tracks
    """one row per frame, with the phase each frame shows"""
    captures: list[tuple[float, float, float, int]]
    """(t [s], x [m], y [m], guardian) of each capture"""


def _picture(path: str | Path) -> tuple[_Picture, object]:
    from logs.foxglove_export import frames_and_notes, open_run

    run = open_run(path)
    frames: list[Frame] = []
    captures_raw = []
    for item in frames_and_notes(run):
        if isinstance(item, Frame):
            if item.src != (frames[0].src if frames else item.src):
                continue  # one pose source per picture
            frames.append(item)
        elif item.kind == "capture":
            captures_raw.append(item)
    if not frames:
        raise LogError(f"{path}: no pose frame in the recording: nothing to animate")
    tr = Tracks.from_frames(frames)
    t, k = tr.t, len(frames)
    captures = []
    for note in captures_raw:
        gid = note.data.get("guardian", note.data.get("id"))
        tc = note.t if note.t is not None else t[-1]
        col = tr.column(gid) if isinstance(gid, int) else None
        if col is not None:
            n = min(int(np.searchsorted(t, tc)), k - 1)
            x, y = tr.pos[n, col]
            captures.append((float(tc), float(x), float(y), gid))
    return _Picture(tr, captures), run.scenario


def _limits(tr: Tracks, rho_a: float, t0: float | None = None, t1: float | None = None
            ) -> tuple[float, float, float, float]:
    """A square view around the guardians (and O) over [t0, t1], with a margin of rho_a."""
    k0 = 0 if t0 is None else int(np.searchsorted(tr.t, t0 - 1e-9))
    k1 = len(tr.t) if t1 is None else int(np.searchsorted(tr.t, t1 + 1e-9))
    g = tr.pos[k0:max(k1, k0 + 1), ~tr.is_intruder].reshape(-1, 2)
    g = g[np.all(np.isfinite(g), axis=1)]
    pts = np.vstack([g, np.zeros((1, 2))])
    lo, hi = pts.min(axis=0) - rho_a, pts.max(axis=0) + rho_a
    c, half = (lo + hi) / 2, float(np.max(hi - lo)) / 2
    return c[0] - half, c[0] + half, c[1] - half, c[1] + half


def _grid_step(width: float) -> float:
    """A round grid spacing giving about 3 to 8 lines across `width` [m]."""
    for step in (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0):
        if width / step <= 8:
            return step
    return 100.0


def _writer(out: Path, fps: float):
    iio = require("imageio.v2", "foxglove")

    if out.suffix.lower() == ".gif":
        return iio.get_writer(out, mode="I", duration=1000.0 / fps, loop=0)
    try:
        import imageio_ffmpeg  # noqa: F401  (ships the ffmpeg binary in its wheel)
    except ImportError:
        raise LogError("MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                       "or write a .gif") from None
    return iio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                          ffmpeg_log_level="error")


def animate(path: str | Path, out: str | Path, *, fps: float = 10.0, speed: float = 1.0,
            start: float | None = None, end: float | None = None, size_px: int = 480,
            trail_s: float = 5.0, progress: bool | None = None) -> AnimateSummary:
    """Write the animation of the run at `path` to `out` (.gif or .mp4).

    progress: a bar of the frames drawn on stderr (`agent.progress.bar`: None = only on a
    terminal)."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise LogError(f"-o {out}: the animation must be a .gif or an .mp4 file")
    if fps <= 0 or speed <= 0 or size_px < 64 or trail_s < 0:
        raise LogError(f"need fps > 0, speed > 0, size >= 64 px, trail >= 0 (got fps={fps}, "
                       f"speed={speed}, size={size_px}, trail={trail_s})")
    matplotlib = require("matplotlib", "plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    require("foxglove", "foxglove")  # logs.foxglove draws with it
    from logs.foxglove import (
        INTRUDER_COLOUR,
        PHASE_COLOURS,
        PROTECTED_COLOUR,
        ViewStyle,
        intruder_colour,
    )

    pic, scenario = _picture(path)
    tr = pic.tracks
    style = ViewStyle.for_scenario(scenario)
    t0 = float(tr.t[0]) if start is None else max(float(start), float(tr.t[0]))
    t1 = float(tr.t[-1]) if end is None else min(float(end), float(tr.t[-1]))
    if t1 < t0:
        raise LogError(f"--start {start} / --end {end}: the run spans {tr.t[0]:.2f} to "
                       f"{tr.t[-1]:.2f} s of simulated time")
    n_frames = max(1, int(math.floor((t1 - t0) * fps / speed)) + 1)
    dpi = 100
    fig = plt.figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    ax = fig.add_axes((0.035, 0.0, 0.93, 0.93))  # square: equal aspect fills it exactly
    x0, x1, y0, y1 = _limits(tr, style.rho_a, t0, t1)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    step = _grid_step(x1 - x0)
    ax.set_xticks(np.arange(math.ceil(x0 / step), math.floor(x1 / step) + 1) * step)
    ax.set_yticks(np.arange(math.ceil(y0 / step), math.floor(y1 / step) + 1) * step)
    ax.tick_params(length=0, labelbottom=False, labelleft=False)
    ax.grid(True, color=(0.9, 0.9, 0.9), lw=0.6, zorder=0)
    font = 9.0 * size_px / 480
    ax.text(0.98, 0.015, f"grid {step:g} m", transform=ax.transAxes, ha="right",
            fontsize=0.85 * font, color=(0.5, 0.5, 0.5))
    ax.plot([0], [0], marker="P", ms=9 * size_px / 480, color=PROTECTED_COLOUR, ls="none",
            zorder=3)
    title = fig.text(0.02, 0.955, "", fontsize=font, family="monospace")
    trails = [ax.plot([], [], lw=1.2, alpha=0.7, zorder=1)[0] for _ in tr.ids]
    dot = max(20.0, 36 * (size_px / 480) ** 2)  # marker area [pt^2]
    bodies = ax.scatter(np.zeros(len(tr.ids)), np.zeros(len(tr.ids)), s=dot, zorder=4)
    rings = []
    for _ in range(4):
        rp = Circle((0, 0), style.rho_p, fill=False, lw=0.8, ec=PHASE_COLOURS[Phase.PURSUIT])
        ra = Circle((0, 0), style.rho_a, fill=False, lw=0.8, ls="--", ec=(0.8, 0.7, 0.1))
        ax.add_patch(rp)
        ax.add_patch(ra)
        rings.append((rp, ra))
    stars = ax.scatter([], [], marker="*", s=160, color=INTRUDER_COLOUR, ec="k", lw=0.5,
                       zorder=5)
    several = int(np.count_nonzero(tr.is_intruder)) > 1
    body_rgb = [(intruder_colour(i) if several else INTRUDER_COLOUR) if tr.is_intruder[b]
                else None for b, i in enumerate(tr.ids.tolist())]
    chases = LineCollection([], lw=1.0, alpha=0.8, zorder=2)  # who chases whom
    ax.add_collection(chases)
    try:
        writer = _writer(out, fps)
    except OSError as exc:
        raise LogError(f"cannot write {out}: {exc}") from None
    bar = progress_bar(n_frames, "animate", "frame", enabled=progress, leave=False)
    try:
        for j in range(n_frames):
            tj = t0 + j * speed / fps
            k = max(0, int(np.searchsorted(tr.t, tj + 1e-9)) - 1)
            k0 = int(np.searchsorted(tr.t, tr.t[k] - trail_s - 1e-9))
            cols, offs, pursuers = [], [], []
            for b, line in enumerate(trails):
                seg = tr.pos[k0:k + 1, b]
                line.set_data(seg[:, 0], seg[:, 1])
                ph = int(tr.phase[k, b])
                rgb = body_rgb[b] or PHASE_COLOURS.get(ph, (0.5,) * 3)
                line.set_color(rgb)
                p = tr.pos[k, b]
                offs.append(p if np.all(np.isfinite(p)) else (np.nan, np.nan))
                cols.append(rgb)
                if ph == Phase.PURSUIT and np.all(np.isfinite(p)):
                    pursuers.append(p)
            bodies.set_offsets(np.array(offs))
            bodies.set_facecolors(cols)
            segs, seg_c = [], []
            for b in np.flatnonzero(tr.target[k] >= 0).tolist():
                c = tr.column(int(tr.target[k, b]))
                if c is not None and np.all(np.isfinite(tr.pos[k, [b, c]])):
                    segs.append(tr.pos[k, [b, c]])
                    seg_c.append(cols[c])
            chases.set_segments(segs)
            chases.set_color(seg_c)
            for n, (rp, ra) in enumerate(rings):
                vis = n < len(pursuers)
                rp.set_visible(vis)
                ra.set_visible(vis)
                if vis:
                    rp.center = ra.center = tuple(pursuers[n])
            done = [c for c in pic.captures if c[0] <= tr.t[k] + 1e-9]
            stars.set_offsets(np.array([(c[1], c[2]) for c in done]) if done
                              else np.zeros((0, 2)))
            n_p = int(np.sum(tr.phase[k] == Phase.PURSUIT))
            cap = f"  capture: {done[0][3]} at {done[0][0]:.1f} s" if done else ""
            title.set_text(f"t={tr.t[k]:5.2f} s  pursuing {n_p}{cap}")
            fig.canvas.draw()
            img = np.asarray(fig.canvas.buffer_rgba())[..., :3]
            writer.append_data(img)
            bar.update()
    finally:
        bar.close()
        writer.close()
        plt.close(fig)
    return AnimateSummary(str(out), n_frames, t0, t1, size_px, out.stat().st_size)


def animate_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito animate`."""
    s = animate(args.input, args.out, fps=args.fps, speed=args.speed, start=args.start,
                end=args.end, size_px=args.size, trail_s=args.trail,
                progress=args.progress)
    print(f"{s.output}: {s.frames} frames, t = {s.sim_start_s:.2f} .. {s.sim_end_s:.2f} s, "
          f"{s.bytes / 1e6:.2f} MB")
    return 0

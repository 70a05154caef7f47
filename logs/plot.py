"""`mosquito plot`: a recorded run in the paper's three views (matplotlib, Agg backend).

- Fig. 8a: every body's position at the end of the run with the trajectory of the last
  `tail_s` seconds (5 s in the paper), the protected point O and the perception ranges of the
  pursuer; with several intruders, each in its own colour, and every stretch of a guardian's
  tail spent pursuing an intruder drawn over in that intruder's colour (who chased whom);
- Fig. 8b: the radial and tangential speed averaged over the guardians, |v_r| and |v_t| [m/s],
  against |h_des| [m^2/s] over time (the tangential speed follows |h_des|);
- Fig. 9: the distance from each pursuer to its target during pursuit [m], with rho_p (where
  pursuit starts) and rho_a (capture radius r_cap, Definition 1) marked (with several
  intruders, coloured by the target).

The panels draw what `logs.api.RunData` gives any notebook: the arrays, `speed_split()`,
`pursuit_intervals()` and `distance()`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agent.errors import LogError
from agent.extras import require
from agent.messages import INTRUDER_ID
from logs.api import RunData
from logs.console import warn
from logs.reader import McapLog, open_log


def plot_run(log: McapLog, out: Path, tail_s: float = 5.0, at_s: float | None = None,
             dpi: int = 110) -> Path:
    """Write the three panels of `log` to the PNG `out` (panel (a) at time `at_s`, default the
    end of the run); return its path."""
    matplotlib = require("matplotlib", "plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = RunData(log)
    run.load("pose", "cmd")  # one pass over the file
    if run.ticks.size == 0:
        raise LogError(f"{log.path}: no pose cells to plot")
    fig = plt.figure(figsize=(12, 6.2))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.25), hspace=0.38, wspace=0.22)
    trajectories(fig.add_subplot(grid[:, 0]), run, tail_s, at_s)
    speeds(fig.add_subplot(grid[0, 1]), run)
    pursuit_distance(fig.add_subplot(grid[1, 1]), run)
    info = run.info
    name = run.scenario.name if run.scenario else "?"
    n_g = int(np.count_nonzero(run.body_kinds == "guardian"))
    fig.suptitle(f"{info.swarm}: {name}, seed {info.seed}, {n_g} guardians "
                 f"({info.mode or 'unknown mode'})", fontsize=11)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=dpi, bbox_inches="tight")
    except OSError as exc:
        raise LogError(f"cannot write {out}: {exc.strerror}") from None
    finally:
        plt.close(fig)
    return out


def trajectories(ax, run: RunData, tail_s: float, at_s: float | None = None) -> None:
    """Fig. 8a: positions at time at_s (default: the last tick) with tails of tail_s seconds."""
    t, pos, scenario = run.t, run.pos, run.scenario
    guardians = np.flatnonzero(run.body_kinds == "guardian")  # the recorded guardians
    k = t.size - 1
    if at_s is not None:
        k = min(k, max(0, int(np.searchsorted(t, at_s))))
    lo = int(np.searchsorted(t, t[k] - tail_s))
    cmap = _guardian_colours(guardians.size)
    for n, j in enumerate(guardians):
        ax.plot(pos[lo:k + 1, j, 0], pos[lo:k + 1, j, 1], "-", lw=1.0, color=cmap[n],
                alpha=0.8)
        ax.plot(*pos[k, j], "o", ms=5, color=cmap[n])
        ax.annotate(str(int(run.body_ids[j])), pos[k, j], fontsize=7, xytext=(3, 3),
                    textcoords="offset points")
    # the view: the guardians' tails (the swarm), not wherever the intruder has flown off to
    g = pos[lo:k + 1][:, guardians].reshape(-1, 2)
    g = g[np.isfinite(g).all(axis=1)]
    reach = 1.0 if scenario is None else scenario.perception.rho_a
    half = max(float(np.max(np.abs(g))) if g.size else 0.0, reach) * 1.15
    r_t = run.intruder_pos
    if run.intruder_ids.size > 1:
        _intruders(ax, run, lo, k, half)
    elif r_t is not None:
        ax.plot(r_t[lo:k + 1, 0], r_t[lo:k + 1, 1], "--", lw=1.2, color="crimson")
        x, y = r_t[k]
        if np.isfinite(x) and max(abs(x), abs(y)) <= half:
            ax.plot(x, y, "^", ms=7, color="crimson", label="intruder")
        elif np.isfinite(x):
            ax.plot([], [], "^", color="crimson", label=f"intruder (off view at {x:.1f}, {y:.1f})")
    ax.plot(0, 0, "P", ms=9, color="forestgreen", label="O")
    if scenario is not None:
        p = scenario.perception
        for r, style in ((p.rho_p, ":"), (p.rho_a, "--")):
            ax.add_patch(_circle((0, 0), r, style))
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"(a) positions at t = {t[k]:.1f} s, tails of the last {tail_s:g} s",
                 fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)


def intruder_colour(body_id: int):
    """The colour of an intruder with several (the first, 1000, crimson as when alone)."""
    return INTRUDER_COLOURS[(int(body_id) - INTRUDER_ID) % len(INTRUDER_COLOURS)]


#: intruders' colours (matplotlib names), the first as a lone intruder's
INTRUDER_COLOURS = ("crimson", "darkviolet", "darkgoldenrod", "teal", "saddlebrown", "deeppink",
                    "olive", "navy")


def _intruders(ax, run: RunData, lo: int, k: int, half: float) -> None:
    """Every intruder's track and position in its colour (labelled with its id and who chased
    it), and the guardians' pursuit stretches in [lo, k] in the colour of their target."""
    pos = run.pos
    chasers: dict[int, list[int]] = {}
    for iv in run.pursuit_intervals():
        g, tgt = iv["guardian"], iv["target"]
        j = run.column(g)
        a, b = max(iv["start"], lo), min(iv["end"], k + 1)
        if j is None or tgt < 0 or a >= b:
            continue
        if g not in chasers.setdefault(tgt, []):
            chasers[tgt].append(g)
        ax.plot(pos[a:b, j, 0], pos[a:b, j, 1], "-", lw=3.0, alpha=0.55,
                color=intruder_colour(tgt), solid_capstyle="round")
    for i in run.intruder_ids.tolist():
        j, colour = run.column(i), intruder_colour(i)
        ax.plot(pos[lo:k + 1, j, 0], pos[lo:k + 1, j, 1], "--", lw=1.2, color=colour)
        who = chasers.get(i)
        label = f"intruder {i}" + (f", chased by {', '.join(map(str, sorted(who)))}" if who
                                   else "")
        x, y = pos[k, j]
        if np.isfinite(x) and max(abs(x), abs(y)) <= half:
            ax.plot(x, y, "^", ms=7, color=colour, label=label)
        elif np.isfinite(x):
            ax.plot([], [], "^", color=colour, label=f"{label} (off view at {x:.1f}, {y:.1f})")


def speeds(ax, run: RunData) -> None:
    """Fig. 8b: mean |v_r| and |v_t| over the guardians, with |h_des| on a second axis."""
    t, h_des = run.t, run.h_des
    v_r, v_t = run.speed_split()
    with np.errstate(all="ignore"):
        ax.plot(t, np.nanmean(np.abs(v_r), axis=1), lw=1.0, label="radial |v_r|")
        ax.plot(t, np.nanmean(np.abs(v_t), axis=1), lw=1.0, label="tangential |v_t|")
    ax.set_ylabel("speed [m/s]")
    ax.set_title("(b) speeds averaged over the guardians, and |h_des|", fontsize=10)
    ax.grid(alpha=0.3)
    if np.isfinite(h_des).any():
        tw = ax.twinx()
        tw.plot(t, np.abs(h_des), color="black", lw=1.2, alpha=0.6, label="|h_des|")
        tw.set_ylabel("|h_des| [m$^2$/s]")
        tw.legend(loc="upper right", fontsize=8)
    else:
        ax.text(0.99, 0.95, "h_des: none (F_angular off)", transform=ax.transAxes, ha="right",
                va="top", fontsize=8)
    ax.legend(loc="upper left", fontsize=8)


def pursuit_distance(ax, run: RunData) -> None:
    """Fig. 9: distance from each pursuer to its target during pursuit, rho_p and rho_a."""
    scenario = run.scenario
    intervals = run.pursuit_intervals()
    several = run.intruder_ids.size > 1
    labelled: set[int] = set()
    for iv in intervals:
        if run.column(iv["guardian"]) is None or run.column(iv["target"]) is None:
            continue
        a, b = iv["start"], iv["end"]
        d = run.distance(iv["guardian"], iv["target"])[a:b]
        if several:  # one legend entry per target, the pursuer's id at the start of its curve
            tgt = iv["target"]
            ax.plot(run.t[a:b], d, lw=1.2, color=intruder_colour(tgt),
                    label=None if tgt in labelled else f"chasing intruder {tgt}")
            labelled.add(tgt)
            if np.isfinite(d[0]):
                ax.annotate(str(iv["guardian"]), (run.t[a], d[0]), fontsize=7, xytext=(-2, 2),
                            textcoords="offset points", ha="right", color=intruder_colour(tgt))
        else:
            ax.plot(run.t[a:b], d, lw=1.2, label=f"guardian {iv['guardian']}")
    if scenario is not None:
        p = scenario.perception
        ax.axhline(p.rho_p, ls=":", color="grey", label=r"$\rho_p$")
        ax.axhline(p.rho_a, ls="--", color="grey", label=r"$\rho_a = r_{cap}$")
    if not intervals:
        ax.text(0.5, 0.5, "no pursuit in this run", transform=ax.transAxes, ha="center")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to target [m]")
    ax.set_title("(c) pursuit: distance to the target", fontsize=10)
    top = scenario.perception.rho_a * 1.2 if scenario is not None else None
    ax.set_ylim(0, top)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)


def _guardian_colours(n: int) -> list:
    matplotlib = require("matplotlib", "plot")
    cmap = matplotlib.colormaps["tab20" if n > 10 else "tab10"]
    return [cmap(i % cmap.N) for i in range(n)]


def _circle(center, r: float, style: str):
    from matplotlib.patches import Circle

    return Circle(center, r, fill=False, ls=style, color="forestgreen", alpha=0.6)


def plot_command(args: argparse.Namespace) -> int:
    """The handler of `mosquito plot`."""
    log = open_log(args.path)
    warn(log.warnings)
    plot_run(log, args.out, tail_s=args.tail, at_s=args.at)
    print(f"wrote {args.out}")
    return 0

"""PNG figures of the sweeps (matplotlib, Agg backend): Fig. 5 c/d, Fig. 6 a-c, Section IV-C.

Each function takes the JSON-safe dict a `simulator.reproduce` sweep returned and writes one
small PNG (100 dpi, a few tens of kB), so a figure can be redrawn from a saved JSON file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    from agent.extras import require

    require("matplotlib", "plot").use("Agg")
    return require("matplotlib.pyplot", "plot")


def _grid(table: list[list[float | None]]) -> np.ndarray:
    return np.array([[np.nan if x is None else x for x in row] for row in table], dtype=float)


def _edges(axis: list[float]) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    if a.size == 1:
        return np.array([a[0] - 0.5, a[0] + 0.5])
    mid = 0.5 * (a[1:] + a[:-1])
    return np.concatenate([[2 * a[0] - mid[0]], mid, [2 * a[-1] - mid[-1]]])


def fig5(result: dict[str, Any], path: str | Path) -> Path:
    """P_capture over (v_max, R_min), grey where no orbit exists, the circular boundary
    R_min = v_max^2 / u_max, level curves of eps and omega (Fig. 5 b) and the best cell."""
    plt = _plt()
    v, r = np.asarray(result["v_max"]), np.asarray(result["r_min"])
    p = _grid(result["p_capture"])
    u = result["u_max"]
    fig, ax = plt.subplots(figsize=(5.2, 4.2), dpi=100)
    ax.set_facecolor("0.8")
    mesh = ax.pcolormesh(_edges(v), _edges(r), p, vmin=0.0, vmax=1.0, cmap="viridis",
                         shading="flat")
    fig.colorbar(mesh, ax=ax, label="P_capture")
    vv = np.linspace(0.0, v.max() * 1.05, 200)
    ax.plot(vv, vv * vv / u, color="white", lw=1.5, label="circular: R_min = v_max² / u_max")
    vg, rg = np.meshgrid(np.linspace(1e-3, v.max() * 1.05, 120),
                         np.linspace(0, r.max() * 1.05, 120))
    from agent import theory

    eps, omega = theory.eps_omega_from_orbit(rg, vg, v_t=result["v_t"], u_max=u,
                                             rho_p=result["scenario"]["perception"]["rho_p"],
                                             rho_a=result["scenario"]["perception"]["rho_a"])
    omega = np.where(omega <= 1.0, omega, np.nan)
    eps = np.where(np.isfinite(omega), eps, np.nan)
    cs = ax.contour(vg, rg, eps, levels=[0.25, 0.5, 1.0, 1.5], colors="w", linewidths=0.6,
                    linestyles="--")
    ax.clabel(cs, fmt="ε=%.2g", fontsize=7)
    cs2 = ax.contour(vg, rg, omega, levels=[0.25, 0.5, 0.75], colors="0.3", linewidths=0.6,
                     linestyles=":")
    ax.clabel(cs2, fmt="ω=%.2g", fontsize=7)
    b = result["best"]
    ax.plot(b["v_max"], b["r_min"], marker="*", ms=13, color="red", mec="k",
            label=f"max P = {b['p']:.2f} (ε={b['eps']:.2f}, ω={b['omega']:.2f})")
    ax.set_xlim(0, _edges(v)[-1])
    ax.set_ylim(_edges(r)[0], _edges(r)[-1])
    ax.set_xlabel("v_max [m/s]")
    ax.set_ylabel("R_min [m]")
    ax.set_title(f"Fig. 5: N = {result['n_guardians']}, α = {result['alpha']:.2g}, "
                 f"Γ = {result['gamma']:.2g}, {result['trials']} trials/cell", fontsize=9)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    return _save(fig, path)


def fig6(result: dict[str, Any], path: str | Path) -> Path:
    """Three panels over (Gamma, alpha): P_capture at the optimum, optimal eps, optimal omega,
    with the boundaries of Fig. 3 (Gamma = 1, Cor. 2, Cor. 1)."""
    plt = _plt()
    a, g = np.asarray(result["alpha"]), np.asarray(result["gamma"])
    panels = [("p_capture", "(a) P_capture at the optimum", (0, 1)),
              ("eps_opt", "(b) optimal energy ε", (0, max(result["eps"]))),
              ("omega_opt", "(c) optimal roundness ω", (0, 1))]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), dpi=100)
    aa = np.linspace(0.02, 0.98, 100)
    from agent import theory

    for ax, (key, title, (lo, hi)) in zip(axes, panels, strict=True):
        mesh = ax.pcolormesh(_edges(g), _edges(a), _grid(result[key]), vmin=lo, vmax=hi,
                             cmap="viridis", shading="flat")
        fig.colorbar(mesh, ax=ax)
        ax.plot(np.ones_like(aa), aa, "w-", lw=1, label="Γ = 1 (Prop. 1)")
        ax.plot(theory.gamma_cor2(aa), aa, "w--", lw=1, label="Cor. 2")
        ax.plot(theory.gamma_cor1(aa), aa, "w:", lw=1, label="Cor. 1")
        ax.set_xlim(_edges(g)[0], _edges(g)[-1])
        ax.set_ylim(_edges(a)[0], _edges(a)[-1])
        ax.set_xlabel("Γ")
        ax.set_ylabel("α")
        ax.set_title(title, fontsize=9)
    axes[0].legend(loc="lower right", fontsize=6, framealpha=0.6)
    fig.suptitle(f"Fig. 6: N = 12, {result['trials']} trials per orbit, "
                 f"{len(result['eps'])} x {len(result['omega'])} orbits (ε, ω) per point",
                 fontsize=9)
    return _save(fig, path)


def testbed(result: dict[str, Any], path: str | Path) -> Path:
    """Left: static-guardian threshold in Gamma over latency (simulated, ideal bang-bang with
    delay, the paper's 1.78); right: P_capture of one swarming guardian over latency."""
    plt = _plt()
    c = result["curve"]
    lat = np.asarray(c["latency_s"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=100)
    th = np.array([np.nan if x is None else x for x in c["static_threshold_gamma"]])
    ax1.plot(lat, th, "o-", ms=3, label="simulated, eq. (5)")
    ax1.plot(lat, c["static_threshold_ideal_gamma"], "k--", lw=1,
             label="full u_max after the delay (closed form)")
    ax1.axhline(1.0, color="0.5", lw=0.8, label="Prop. 1 (no latency): Γ = 1")
    pp = result["paper"]
    ax1.plot([pp["latency_s"]], [pp["static_threshold_gamma"]], "r*", ms=12,
             label="paper: 1.78 at ~170 ms")
    ax1.set_xlabel("actuation latency [s]")
    ax1.set_ylabel("static-guardian threshold Γ")
    ax1.set_title("Prop. 1's easiest case, one static guardian", fontsize=9)
    ax1.legend(fontsize=7)
    sw = c["swarm"]
    p = np.array([s["p"] for s in sw])
    lo = np.array([s["ci95"][0] for s in sw])
    hi = np.array([s["ci95"][1] for s in sw])
    pe = np.array([np.nan if s["p_given_encounter"] is None else s["p_given_encounter"]
                   for s in sw])
    ax2.fill_between(lat, lo, hi, alpha=0.3)
    ax2.plot(lat, p, "o-", ms=3, label="P_capture (95 % CI)")
    ax2.plot(lat, pe, "s-", ms=3, label="P_capture given an encounter")
    ax2.errorbar([pp["latency_s"]], [pp["swarm_p_capture"]],
                 yerr=[[pp["swarm_p_capture"] - pp["swarm_ci95"][0]],
                       [pp["swarm_ci95"][1] - pp["swarm_p_capture"]]],
                 fmt="r*", ms=12, capsize=3, label="paper: 6/21 (95 % CI)")
    ax2.set_ylim(0, 1)
    ax2.set_xlabel("actuation latency [s]")
    ax2.set_ylabel("P_capture")
    ax2.set_title(f"one swarming guardian, Γ = {result['swarm_gamma']} "
                  f"(v_T = {result['swarm_v_t']:.2f} m/s)", fontsize=9)
    ax2.legend(fontsize=7)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return path

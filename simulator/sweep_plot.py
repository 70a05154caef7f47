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
    """Two panels, P_capture (simulated pursuit) and P_align (eq. 6 at the encounter), over
    (v_max, R_min): grey where no orbit exists, the circular boundary R_min = v_max^2 / u_max,
    level curves of eps and omega (Fig. 5 b), and each criterion's optimum (star, with its
    fresh-seed estimate in the legend)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10.4, 4.2), dpi=100)
    for ax, key, best, label in ((axes[0], "p_capture", "best", "P_capture"),
                                 (axes[1], "p_align", "best_align", "P_align (eq. 6)")):
        _fig5_panel(fig, ax, result, key, result[best], label)
    fig.suptitle(f"Fig. 5: N = {result['n_guardians']}, α = {result['alpha']:.2g}, "
                 f"Γ = {result['gamma']:.2g}, {result['trials']} trials/cell", fontsize=9)
    return save_figure(fig, path)


def _fig5_panel(fig, ax, result: dict[str, Any], key: str, b: dict[str, Any],
                label: str) -> None:
    v, r = np.asarray(result["v_max"]), np.asarray(result["r_min"])
    p = _grid(result[key])
    u = result["u_max"]
    ax.set_facecolor("0.8")
    vmax = 1.0 if key == "p_capture" else max(0.05, float(np.nanmax(p)))
    mesh = ax.pcolormesh(_edges(v), _edges(r), p, vmin=0.0, vmax=vmax, cmap="viridis",
                         shading="flat")
    fig.colorbar(mesh, ax=ax, label=label)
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
    fresh = b.get("fresh") or {}
    again = f", fresh {fresh['p']:.2f}" if fresh.get("p") is not None else ""
    ax.plot(b["v_max"], b["r_min"], marker="*", ms=13, color="red", mec="k",
            label=f"max {b['p']:.2f}{again} (ε={b['eps']:.2f}, ω={b['omega']:.2f})")
    ax.set_xlim(0, _edges(v)[-1])
    ax.set_ylim(_edges(r)[0], _edges(r)[-1])
    ax.set_xlabel("v_max [m/s]")
    ax.set_ylabel("R_min [m]")
    ax.set_title(label, fontsize=9)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)


def fig6(result: dict[str, Any], path: str | Path) -> Path:
    """Two rows of three panels over (Gamma, alpha), one row per capture criterion (simulated
    pursuit; eq. 6 at the encounter): P at the optimum re-estimated on fresh seeds, the optimal
    eps, the optimal omega, with the boundaries of Fig. 3 (Gamma = 1, Cor. 2, Cor. 1)."""
    plt = _plt()
    a, g = np.asarray(result["alpha"]), np.asarray(result["gamma"])
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.8), dpi=100)
    aa = np.linspace(0.02, 0.98, 100)
    from agent import theory

    for row, (suffix, name) in enumerate((("", "P_capture"), ("_align", "P_align (eq. 6)"))):
        p_key = "p_capture_fresh" if not suffix else "p_align_fresh"
        top = 1.0 if not suffix else max(0.05, float(np.nanmax(_grid(result[p_key]))))
        panels = [(p_key, f"(a) {name} at the optimum, fresh seeds", (0, top)),
                  ("eps_opt" + suffix, f"(b) optimal energy ε, {name}", (0, max(result["eps"]))),
                  ("omega_opt" + suffix, f"(c) optimal roundness ω, {name}", (0, 1))]
        for ax, (key, title, (lo, hi)) in zip(axes[row], panels, strict=True):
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
    axes[0][0].legend(loc="lower right", fontsize=6, framealpha=0.6)
    fig.suptitle(f"Fig. 6: N = 12, {result['trials']} trials per orbit, "
                 f"{len(result['eps'])} x {len(result['omega'])} orbits (ε, ω) per point, "
                 f"optima re-run on {result['fresh_trials']} fresh seeds", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _testbed_dt(ax, rows: list[dict[str, Any]], latency: float, paper: float) -> None:
    """The dt table: the pure delay's simulated threshold over the tick, the closed form at the
    delay of whole ticks, and at one tick more (the encounter up to a tick late); ticks where
    the latency is no whole number of ticks apart."""
    whole = sorted((r for r in rows if abs(r["effective_delay_s"] - latency) < 1e-9),
                   key=lambda r: r["dt"])
    other = [r for r in rows if r not in whole]
    dt = [r["dt"] for r in whole]
    ax.fill_between(dt, [r["closed_form_gamma"] for r in whole],
                    [r["closed_form_tick_late_gamma"] for r in whole], color="0.85",
                    label="closed form, delay .. delay + dt")
    ax.plot(dt, [r["closed_form_gamma"] for r in whole], "k--", lw=1,
            label=f"closed form at {latency} s")
    ax.plot(dt, [r["static_threshold_gamma"] for r in whole], "o-", ms=3,
            label="simulated (0.01 grid)")
    for r in other:
        ax.errorbar([r["dt"]], [r["static_threshold_gamma"]], fmt="s", ms=4, color="C1",
                    label=f"dt = {r['dt']} s: {r['delay_ticks']} ticks = "
                    f"{r['effective_delay_s']:.3g} s (closed form {r['closed_form_gamma']:.3f})")
    ax.axhline(paper, color="r", lw=0.8, ls=":", label=f"paper: {paper}")
    ax.set_xscale("log")
    ax.set_xticks([r["dt"] for r in rows], [f"{r['dt'] * 1000:g}\n({r['delay_ticks']})"
                                            for r in rows], fontsize=7)
    ax.minorticks_off()
    ax.set_xlabel("tick dt [ms] (ticks of delay)")
    ax.set_ylabel("static-guardian threshold Γ")
    ax.set_title(f"pure delay of {latency} s over the tick", fontsize=9)
    ax.legend(fontsize=6)


def testbed(result: dict[str, Any], path: str | Path) -> Path:
    """Left: static-guardian threshold in Gamma over latency (simulated, ideal bang-bang with
    delay and with a lag of that size, the latency models, the paper's 1.78); middle (with a
    dt table): the threshold over the tick; right: P_capture of one swarming guardian over
    latency, and at the latency under the other definitions of a trial."""
    plt = _plt()
    from agent import theory

    c = result["curve"]
    lat = np.asarray(c["latency_s"])
    rows = result.get("dt_table")
    fig, axes = plt.subplots(1, 3 if rows else 2, figsize=(14 if rows else 10, 3.8), dpi=100)
    ax1, ax2 = axes[0], axes[-1]
    th = np.array([np.nan if x is None else x for x in c["static_threshold_gamma"]])
    ax1.plot(lat, th, "o-", ms=3, label="simulated, eq. (5)")
    ax1.plot(lat, c["static_threshold_ideal_gamma"], "k--", lw=1,
             label="full u_max after the delay (closed form)")
    per = result["scenario"]["perception"]
    ax1.plot(lat, theory.gamma_prop1_latency(result["scenario"]["vehicle"]["u_max"],
                                             per["rho_a"], per["rho_p"], 0.0, lat),
             "k:", lw=1, label="first-order lag instead (closed form)")
    for m, mk in zip(result.get("latency_models", {}).get("models", []), "sDv^", strict=False):
        ax1.plot([result["latency_s"]], [m["static_threshold_gamma"]], mk, ms=5, mfc="none",
                 label=f"{m['name']}: delay {m['delay_s']} + lag {m['lag_s']} s")
    ax1.axhline(1.0, color="0.5", lw=0.8, label="Prop. 1 (no latency): Γ = 1")
    pp = result["paper"]
    ax1.plot([pp["latency_s"]], [pp["static_threshold_gamma"]], "r*", ms=12,
             label="paper: 1.78 at ~170 ms")
    ax1.set_xlabel("actuation latency [s]")
    ax1.set_ylabel("static-guardian threshold Γ")
    ax1.set_title("Prop. 1's easiest case, one static guardian", fontsize=9)
    ax1.legend(fontsize=6)
    if rows:
        _testbed_dt(axes[1], rows, result["latency_s"], pp["static_threshold_gamma"])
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
    laws = result.get("swarm_definitions", {}).get("laws", [])
    x0 = result["latency_s"]
    for i, law in enumerate(laws):
        name, shift = ("aware", 0.008) if law["h_des"] is None else ("all", -0.008 * i)
        d = law[name]
        if d is None or d["p"] is None:
            continue
        what = ("radial, given the intruder within ρ_a" if law["h_des"] is None
                else f"h_des = {law['h_des']} (every intruder met)")
        ax2.errorbar([x0 + shift], [d["p"]], yerr=[[d["p"] - d["ci95"][0]],
                                                   [d["ci95"][1] - d["p"]]],
                     fmt="^" if law["h_des"] is None else "v", ms=4, capsize=2, label=what)
    ax2.set_ylim(0, 1)
    ax2.set_xlabel("actuation latency [s]")
    ax2.set_ylabel("P_capture")
    ax2.set_title(f"one swarming guardian, Γ = {result['swarm_gamma']} "
                  f"(v_T = {result['swarm_v_t']:.2f} m/s)", fontsize=9)
    ax2.legend(fontsize=7)
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """Lay out, write (creating its folder) and close a figure; every sweep's plot ends here."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return path


def sensitivity(result: dict[str, Any], path: str | Path) -> Path:
    """Per map (N over Gamma, miss distance over Gamma) two heatmaps, P_capture and P_align
    (eq. 6), each cell printed; Gammas whose orbit cannot meet eq. (6) (v_max < v_T - v0) are
    marked ∅ under P_align."""
    plt = _plt()
    maps = [(m, label, m[key]) for m, label, key in
            ((result["n_map"], "N guardians", "n_guardians"),
             (result["miss_map"], "d / (R_reach + ρ_p)", "miss_fraction")) if m]
    fig, axes = plt.subplots(len(maps), 2, figsize=(9.5, 3.3 * len(maps)), dpi=100,
                             squeeze=False)
    for row, (m, label, rows) in zip(axes, maps, strict=True):
        ticks = [f"{g:g}" for g in m["gamma"]]
        marked = [t + ("" if o["align_possible"] else "\n∅")
                  for t, o in zip(ticks, m["orbits"], strict=True)]
        for ax, key, name, xt in ((row[0], "p_capture", "P_capture (Definition 1)", ticks),
                                  (row[1], "p_align", "P_align (eq. 6, v0)", marked)):
            p = _grid(m[key])
            mesh = ax.imshow(p, vmin=0.0, vmax=1.0, cmap="viridis", origin="lower",
                             aspect="auto")
            for (i, j), x in np.ndenumerate(p):
                ax.text(j, i, f"{x:.2f}", ha="center", va="center", fontsize=6.5,
                        color="k" if x > 0.6 else "w")
            ax.set_xticks(range(len(xt)), xt, fontsize=7)
            ax.set_yticks(range(len(rows)), [f"{r:g}" for r in rows], fontsize=7)
            ax.set_xlabel("Γ", fontsize=8)
            ax.set_ylabel(label, fontsize=8)
            where = ("line through O" if m["map"] == "n"
                     else f"N = {m['n_guardians']}")
            ax.set_title(f"{name}, {where}", fontsize=8.5)
            fig.colorbar(mesh, ax=ax, fraction=0.05)
    fig.suptitle(f"Sensitivity at Fig. 6's optimal orbits (α = {result['alpha']:.2g}), "
                 f"{result['trials']} trials/cell; ∅: v_max < v_T − v0", fontsize=9)
    return save_figure(fig, path)

"""The handler of `mosquito theory`: the capture conditions of Section III for one
(alpha, Gamma), and Fig. 3.

    mosquito theory --alpha 0.5 --gamma 0.9 [--json]
    mosquito theory --u-max 6 --rho-a 0.6 --rho-p 0.4 --v-t 2.9 [--c 4] [--json]
    mosquito theory --plot fig3.png [--alpha A --gamma G]

The numbers come from `agent.theory` (eqs. 1, 2, 6, 7, 8); this module checks the arguments
(registered in `agent.commands`), prints and draws (matplotlib, the `[plot]` extra). Bad
arguments raise `ConfigError`, which the CLI turns into one line and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from agent.errors import ConfigError

_MEANING = {
    "R1": "a guardian at rest when pursuit starts never captures (Prop. 1, eq. 1)",
    "R2": "a circling swarm is guaranteed to capture (Cor. 2, eq. 8); a static one is not",
    "R3": "a guardian at rest is guaranteed to capture (Cor. 1, eq. 7)",
    None: "between Gamma = 1 and the Cor. 2 curve: the paper neither guarantees nor rules out "
    "capture",
}
_PHYSICAL = ("u_max", "rho_a", "rho_p", "v_t")


def _point(args: argparse.Namespace) -> tuple[float, float, dict | None] | None:
    """(alpha, Gamma, physical parameters or None) from the arguments, or None if none given."""
    nondim = {k: getattr(args, k) for k in ("alpha", "gamma") if getattr(args, k) is not None}
    phys = {k: getattr(args, k) for k in _PHYSICAL if getattr(args, k) is not None}
    if nondim and (phys or args.c is not None):
        raise ConfigError(
            "give either --alpha/--gamma or --u-max/--rho-a/--rho-p/--v-t [--c], not both"
        )
    for name, value in {**nondim, **phys, "c": args.c}.items():
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"--{name.replace('_', '-')} = {value} must be a finite number")
    if nondim:
        missing = [k for k in ("alpha", "gamma") if k not in nondim]
        if missing:
            raise ConfigError(f"--{missing[0]} is missing: give both --alpha and --gamma")
        alpha, gamma = nondim["alpha"], nondim["gamma"]
        if not 0.0 < alpha < 1.0:
            raise ConfigError(f"--alpha = {alpha} must be in (0, 1): alpha = rho_p / rho_a, "
                              "rho_p < rho_a (A2)")
        if not gamma > 0.0:
            raise ConfigError(f"--gamma = {gamma} must be > 0")
        return alpha, gamma, None
    if phys or args.c is not None:
        missing = [k for k in _PHYSICAL if k not in phys]
        if missing:
            flags = ", ".join("--" + k.replace("_", "-") for k in missing)
            raise ConfigError(f"missing {flags}: the physical form needs --u-max, --rho-a, "
                              "--rho-p and --v-t")
        for name, value in {**phys, "c": args.c}.items():
            if value is not None and not value > 0:
                raise ConfigError(f"--{name.replace('_', '-')} = {value} must be > 0")
        if not phys["rho_p"] < phys["rho_a"]:
            raise ConfigError(f"--rho-p = {phys['rho_p']} must be smaller than --rho-a = "
                              f"{phys['rho_a']} (assumption A2)")
        if args.c is not None and not args.c < phys["u_max"] / phys["rho_a"]:
            raise ConfigError(f"--c = {args.c} breaks eq. (3): c < u_max / rho_a = "
                              f"{phys['u_max'] / phys['rho_a']:.6g}")
        from agent import theory

        alpha, gamma = theory.alpha_gamma(phys["u_max"], phys["rho_a"], phys["rho_p"],
                                          phys["v_t"])
        return alpha, gamma, phys
    return None


def summary(alpha: float, gamma: float, phys: dict | None = None, c: float | None = None
            ) -> dict:
    """The JSON object of `mosquito theory --json`."""
    from agent import theory

    out = {
        "alpha": alpha,
        "gamma": gamma,
        "region": theory.region(alpha, gamma),
        "thresholds": {k: float(v) for k, v in theory.thresholds(alpha).items()},
        "v0_over_vt": theory.v0_over_vt(alpha, gamma),
    }
    if phys is not None:
        out["physical"] = dict(phys)
        out["v0"] = theory.v0_physical(phys["u_max"], phys["rho_a"], phys["rho_p"])
        if c is not None:
            out["c"] = c
            out["capture_speed_bound"] = theory.capture_speed_bound(c, phys["rho_a"],
                                                                    phys["rho_p"])
    return out


def _text(s: dict) -> str:
    t = s["thresholds"]
    name = s["region"] or "none"
    lines = [
        f"alpha = {s['alpha']:.6g}, Gamma = {s['gamma']:.6g}: region {name}",
        f"  {_MEANING[s['region']]}",
        f"Gamma boundaries at alpha = {s['alpha']:.6g}:",
        f"  Prop. 1 (eq. 1)  Gamma = {t['prop1']:.6g}    below: R1",
        f"  Cor. 2  (eq. 8)  Gamma = {t['cor2']:.6g}    above: circling swarm captures",
        f"  Cor. 1  (eq. 7)  Gamma = {t['cor1']:.6g}    above: R3",
        f"Prop. 2 (eq. 6): v0 / v_T = {s['v0_over_vt']:.6g}",
    ]
    if "v0" in s:
        lines[-1] += f", v0 = {s['v0']:.6g} m/s"
    if "capture_speed_bound" in s:
        lines.append(f"capture guaranteed for gain c = {s['c']:.6g} if ||v_T/P(t0)|| <= "
                     f"sqrt(c (rho_a^2 - rho_p^2)) = {s['capture_speed_bound']:.6g} m/s")
    return "\n".join(lines)


def draw_fig3(path: Path, point: tuple[float, float] | None = None) -> Path:
    """Draw Fig. 3 of the paper (regions R1, R2, R3 over alpha in (0, 1), log Gamma) to `path`."""
    import numpy as np

    from agent import theory
    from agent.extras import require

    require("matplotlib", "plot").use("Agg")
    plt = require("matplotlib.pyplot", "plot")

    a = np.linspace(1e-3, 0.999, 600)
    g1, g2, g3 = (np.asarray(theory.thresholds(a)[k]) for k in ("prop1", "cor2", "cor1"))
    lo, hi = 0.1, 100.0
    fig, ax = plt.subplots(figsize=(5.0, 3.8), dpi=110)
    ax.fill_between(a, lo, g1, color="#f4b6b6", lw=0)
    ax.fill_between(a, g1, g2, color="#eeeeee", lw=0)
    ax.fill_between(a, g2, np.minimum(g3, hi), color="#b9d7f0", lw=0)
    ax.fill_between(a, np.minimum(g3, hi), hi, color="#bfe5bf", lw=0)
    ax.plot(a, g1, "k-", lw=1.4, label="Prop. 1, eq. (1): $\\Gamma = 1$")
    ax.plot(a, g2, "r-", lw=1.4, label="Cor. 2, eq. (8)")
    ax.plot(a, g3, "b-", lw=1.4, label="Cor. 1, eq. (7): $\\Gamma = 2/(1-\\alpha)$")
    ax.text(0.5, 0.3, "$\\mathcal{R}_1$", ha="center", va="center", fontsize=14)
    ax.text(0.72, 2.6, "$\\mathcal{R}_2$", ha="center", va="center", fontsize=14)
    ax.text(0.3, 15.0, "$\\mathcal{R}_3$", ha="center", va="center", fontsize=14)
    ax.text(0.86, 1.3, "no\nguarantee", ha="center", va="center", fontsize=6, color="0.3")
    if point is not None:
        ax.plot([point[0]], [point[1]], "k*", ms=10, label=f"({point[0]:.3g}, {point[1]:.3g})")
    ax.set_yscale("log")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("$\\alpha = \\rho_p / \\rho_a$")
    ax.set_ylabel("$\\Gamma = 2 u_{max} (\\rho_a + \\rho_p) / v_T^2$")
    ax.set_title("Fig. 3: conditions for target capture", fontsize=10)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    path = Path(path)
    try:
        fig.savefig(path)
    except OSError as exc:
        raise ConfigError(f"--plot {str(path)!r}: cannot write the figure ({exc})") from None
    finally:
        plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    """The handler: classify the point, print it (text or `--json`), draw `--plot`."""
    point = _point(args)
    if point is None and args.plot is None:
        raise ConfigError("give --alpha and --gamma, or --u-max --rho-a --rho-p --v-t, "
                          "or --plot FILE.png (see mosquito theory --help)")
    s = summary(*point, c=args.c) if point is not None else {}
    if args.plot is not None:
        draw_fig3(args.plot, point[:2] if point else None)
        s["plot"] = str(args.plot)
        if not args.json:
            print(f"Fig. 3 written to {args.plot}")
    if args.json:
        print(json.dumps(s))
    elif point is not None:
        print(_text(s))
    return 0

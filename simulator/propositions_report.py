"""The tables of docs/theory.md ("What the tests found"), computed by `simulator.propositions`.

Each function runs one table's simulations and returns a `Table`: the settings it used (one
line) and the rows as markdown, in the layout of the page. `bench/theory_tables.py` prints them;
the defaults are the sizes the page quotes. Deterministic for a given seed. Units are the
nondimensional ones of `simulator.propositions` (u_max = 1, rho_a = 1, time in s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent import theory
from agent.config import load_scenario
from simulator import propositions as prop

GAIN_FRACS = (0.1, 0.3, 0.5, 0.7, 0.99)
"""c / (u_max / rho_a) of the Prop. 2 tables (eq. (3): below 1)"""
DAMPINGS = (0.01, 0.05, 0.2, 1.0, 5.0, 30.0)
"""b sqrt(rho_a / u_max) of the Prop. 2 tables"""
PROP1_ROWS = ((0.99, 1.0), (0.99, 3.0), (0.99, 10.0), (0.99, 30.0), (0.99, 100.0), (0.99, 0.3),
              (0.5, 10.0), (0.2, 3.0))
"""(c / (u_max / rho_a), b) of the Prop. 1 threshold table"""


@dataclass(frozen=True)
class Table:
    """One table of docs/theory.md: what it ran with and its markdown."""

    name: str
    """the `--table` name"""
    settings: str
    """one line: seed, batch sizes, dt, horizon"""
    header: tuple[str, ...]
    """the column titles"""
    rows: tuple[tuple[str, ...], ...]
    """the cells, formatted"""
    data: dict = field(default_factory=dict, compare=False)
    """the numbers behind the cells (numpy arrays), for tests"""

    def markdown(self) -> str:
        rule = "|" + "---|" * len(self.header)
        body = ["| " + " | ".join(cells) + " |" for cells in self.rows]
        return "\n".join(["| " + " | ".join(self.header) + " |", rule, *body])


def _num(x: float) -> str:
    return f"{x:g}"


def _bracket(lo: float, hi: float) -> str:
    return f"{hi:.5f} (bracket {lo:.7g}-{hi:.7g})"


def prop1_table(seed: int = 0, *, rounds: int = 3, dt: float = 1e-3, alpha: float = 0.5,
                rows=PROP1_ROWS) -> Table:
    """Prop. 1: the empirical capture threshold in Gamma (`prop1_threshold`) per (c, b) row.

    Consecutive rows with the same c and the same result are printed as one row.
    """
    cf, b = (np.array(x, float) for x in zip(*rows, strict=True))
    lo, hi = prop.prop1_threshold(alpha, cf, b, np.random.default_rng(seed), rounds=rounds,
                                  dt=dt)
    out: list[list[str]] = []
    for c_i, b_i, lo_i, hi_i in zip(cf, b, lo, hi, strict=True):
        cells = [_num(c_i), _num(b_i), _bracket(lo_i, hi_i)]
        if out and out[-1][0] == cells[0] and out[-1][2] == cells[2]:
            out[-1][1] += f", {cells[1]}"
        else:
            out.append(cells)
    width = 2.1 / 40**rounds
    settings = (f"seed {seed}, alpha = {alpha:g}, a guardian at rest and the target's line "
                f"through it, Gamma refined {rounds} times on 41 points from [0.9, 3] (bracket "
                f"{width:.2g} wide; the threshold is its upper end, the smallest Gamma captured), "
                f"dt = {dt * 1e3:g} ms, horizon 30 s with the energy certificate")
    return Table("prop1", settings, ("c / (u_max / rho_a)", "b", "threshold Gamma"),
                 tuple(tuple(r) for r in out), {"cf": cf, "b": b, "lo": lo, "hi": hi})


def delay_table(seed: int = 0, *, rounds: int = 3, preset: str = "testbed") -> Table:
    """Prop. 1 with the preset's actuation delay: strong gains and the preset's own gains.

    Nondimensional: c rho_a / u_max, b sqrt(rho_a / u_max), tau sqrt(u_max / rho_a); the tick
    is tau / 100 with the delay (whole ticks, exact) and 1 ms without.
    """
    s = load_scenario(preset)
    u, ra, rp, delay = s.vehicle.u_max, s.perception.rho_a, s.perception.rho_p, s.vehicle.delay_s
    alpha, tau = rp / ra, delay * math.sqrt(u / ra)
    c_p, b_p = s.gains.c * ra / u, s.gains.b * math.sqrt(ra / u)
    cases = (("strong", 0.99, 3.0, tau), (f"`{preset}` preset", c_p, b_p, 0.0),
             (f"`{preset}` preset", c_p, b_p, tau))
    rows, lo_all, hi_all = [], [], []
    for label, c_i, b_i, tau_i in cases:
        dt = tau_i / 100 if tau_i else 1e-3
        lo, hi = prop.prop1_threshold(alpha, c_i, b_i, np.random.default_rng(seed), lo=1.0,
                                      rounds=rounds, dt=dt, delay=tau_i)
        bound = theory.gamma_prop1_delay(u, ra, rp, delay if tau_i else 0.0)
        rows.append((label, f"{c_i:.3g}", f"{b_i:.3g}", f"{delay if tau_i else 0:g} s",
                     _bracket(lo, hi), f"{bound:.4g}"))
        lo_all.append(lo)
        hi_all.append(hi)
    settings = (f"seed {seed}, the `{preset}` preset's alpha = {rp:g} / {ra:g} and delay "
                f"{delay:g} s (tau = {tau:.4g} nondimensional), Gamma refined {rounds} times on "
                f"41 points from [1, 3], dt = tau / 100 and horizon 15 s with the delay, "
                f"dt = 1 ms and horizon 30 s with the energy certificate without")
    return Table("delay", settings, ("gains", "c / (u_max / rho_a)", "b (nondimensional)",
                                     "delay", "threshold Gamma", "`gamma_prop1_delay`"),
                 tuple(rows), {"lo": np.array(lo_all), "hi": np.array(hi_all)})


def _escape_cell(fraction: float, sup: float) -> str:
    return f"{'0' if fraction == 0 else f'{fraction:.2f}'} ({sup:.2f})"


def escape_table(seed: int = 0, *, encounters: int = 200, dt: float = 5e-3, t_max: float = 20.0,
                 alpha: float = 0.5, gain_fracs=GAIN_FRACS, dampings=DAMPINGS) -> Table:
    """Prop. 2 as stated: per (c, b), the escape fraction of encounters within v0 of eq. (6).

    The same `encounters` in every cell (`escape_fractions`); the largest excursion beside it.
    """
    cf, b = np.meshgrid(np.array(gain_fracs, float), np.array(dampings, float), indexing="ij")
    frac, sup = prop.escape_fractions(cf, b, encounters, np.random.default_rng(seed),
                                      alpha=alpha, dt=dt, t_max=t_max)
    rows = tuple((_num(c_i), *(_escape_cell(f, m) for f, m in zip(fr, su, strict=True)))
                 for c_i, fr, su in zip(gain_fracs, frac, sup, strict=True))
    settings = (f"seed {seed}, {encounters} random entering encounters with ||v_T/P(t0)|| <= v0 "
                f"(uniform in the disk, every 8th radial; the same ones in every cell), "
                f"alpha = {alpha:g}, dt = {dt * 1e3:g} ms, horizon {t_max:g} s; largest "
                f"excursion in parentheses [rho_a]")
    return Table("escape", settings, ("c / c_max \\ b", *map(_num, dampings)), rows,
                 {"cf": cf, "b": b, "fraction": frac, "sup": sup})


def _floor3(x: float) -> str:
    """x rounded down to 3 decimals (a grid value such as 0.45 = 0.4499999... stays 0.450)."""
    return f"{math.floor(x * 1000 + 1e-9) / 1000:.3f}"


def critical_table(*, directions: int = 5, rounds: int = 3, points: int = 41, dt: float = 5e-3,
                   t_max: float = 100.0, alpha: float = 0.5, gain_fracs=GAIN_FRACS,
                   dampings=DAMPINGS) -> Table:
    """Prop. 2's critical speed per (c, b), worst over entry directions (`critical_speeds`) [v0].

    Printed rounded down to 3 decimals, beside the proof's bound sqrt(c rho_a / u_max) v0.
    """
    cf, b = np.meshgrid(np.array(gain_fracs, float), np.array(dampings, float), indexing="ij")
    lo, hi = prop.critical_speeds(cf, b, alpha=alpha, directions=directions, rounds=rounds,
                                  points=points, dt=dt, t_max=t_max)
    speed = lo.min(-1)
    bound = theory.capture_speed_bound(np.array(gain_fracs), prop.RHO_A, alpha * prop.RHO_A)
    bound = bound / theory.v0_physical(prop.U_MAX, prop.RHO_A, alpha * prop.RHO_A)
    rows = tuple((_num(c_i), *(_floor3(x) for x in sp), f"{bd:.3f}")
                 for c_i, sp, bd in zip(gain_fracs, speed, bound, strict=True))
    width = 3.0 / (points - 1) ** rounds
    settings = (f"no random draws, alpha = {alpha:g}, {directions} entry directions from radial "
                f"to tangential, the speed refined {rounds} times on {points} points from "
                f"[0, 3] v0 (bracket {width:.2g} v0 wide, its lower end rounded down), capture "
                f"by the energy certificate, dt = {dt * 1e3:g} ms, horizon {t_max:g} s")
    return Table("critical", settings,
                 ("c / c_max \\ b", *map(_num, dampings), "proof's bound"), rows,
                 {"cf": cf, "b": b, "lo": lo, "hi": hi, "speed": speed, "bound": bound})


def presets_table(seed: int = 0, *, encounters: int = 400, dt: float = 5e-3,
                  t_max: float = 20.0, presets=("fig5", "static", "testbed")) -> Table:
    """Prop. 2 with the presets' gains: escapes among random encounters within v0, no delay."""
    rows, frac_all, sup_all = [], [], []
    for name in presets:
        s = load_scenario(name)
        u, ra, rp = s.vehicle.u_max, s.perception.rho_a, s.perception.rho_p
        c_p, b_p = s.gains.c * ra / u, s.gains.b * math.sqrt(ra / u)
        frac, sup = prop.escape_fractions(c_p, b_p, encounters, np.random.default_rng(seed),
                                          alpha=rp / ra, dt=dt, t_max=t_max)
        rows.append((f"`{name}`", f"{rp / ra:.3g}", f"{c_p:.3g}", f"{b_p:.3g}",
                     f"{round(float(frac) * encounters)} of {encounters}", f"{float(sup):.2f}"))
        frac_all.append(frac)
        sup_all.append(sup)
    settings = (f"seed {seed}, {encounters} random entering encounters with ||v_T/P(t0)|| <= v0 "
                f"per preset (uniform in the disk, every 8th radial), no delay, "
                f"dt = {dt * 1e3:g} ms, horizon {t_max:g} s")
    return Table("presets", settings, ("preset", "alpha", "c / (u_max / rho_a)",
                                       "b (nondimensional)", "escapes", "largest excursion"),
                 tuple(rows), {"fraction": np.array(frac_all), "sup": np.array(sup_all)})

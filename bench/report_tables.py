"""The tables of docs/reproduction.md (Fig. 5, Fig. 6, the two capture criteria, the sensitivity
maps, several intruders, velocity alignment), printed from the committed sweep results in
docs/data, so that the report quotes the JSON and nothing else.

    .venv/bin/python bench/report_tables.py [--data docs/data]
        [--only fig5 fig6 sensitivity intruders alignment]

tests/test_reproduction_data.py checks that every line this prints is in docs/reproduction.md.
Regenerate the JSON itself with bench/make_figures.py (the commands are in the report).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _ci(ci: list[float]) -> str:
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def _pm(d: dict) -> str:
    lo, hi = d["ci95"]
    return f"{d['difference']:+.4f} [{lo:+.4f}, {hi:+.4f}]"


def fig5_rows(results: list[dict]) -> list[str]:
    """One row per (Gamma, criterion): the optimum, its P on the sweep's, the screening and the
    confirmation seeds, and its paired differences with each other shape's champion."""
    rows = ["| Gamma | criterion | optimum (R_min, v_max) | eps, omega, shape | P: sweep seeds "
            "| screening | confirmation | minus best circular | minus best blended | minus best "
            "radial |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for crit, key in (("capture", "best"), ("align", "best_align")):
            b = r[key]
            pair = [("(itself)" if s == b["shape"] else "-") if b["paired"][s] is None else
                    f"{_pm(b['paired'][s])} {b['paired'][s]['verdict']}"
                    for s in ("circular", "blended", "radial")]
            wide = f" (v_max to {r['v_max'][-1]:g})" if r["v_max"][-1] > 2.5 + 1e-9 else ""
            rows.append(
                f"| {r['gamma']:g}{wide} | {crit} | ({b['r_min']:.3f} m, {b['v_max']:.3f} m/s) | "
                f"{b['eps']:.2f}, {b['omega']:.2f}, {b['shape']} | {b['p']:.3f} | "
                f"{b['screen']['p']:.3f} | {b['fresh']['p']:.3f} {_ci(b['fresh']['ci95'])} | "
                + " | ".join(pair) + " |")
    return rows


def fig6_rows(r: dict) -> list[str]:
    """Per (alpha, Gamma): P at the optimum re-estimated on fresh seeds, with the optimum's
    eps / omega, for each criterion."""
    rows = []
    for crit, p_key, suffix in (("capture", "p_capture", ""), ("align", "p_align", "_align")):
        rows.append(f"| {crit}: alpha \\ Gamma | " + " | ".join(f"{g:g}" for g in r["gamma"])
                    + " |")
        rows.append("|---|" + "---|" * len(r["gamma"]))
        for i, a in enumerate(r["alpha"]):
            cells = [f"{r[p_key + '_fresh'][i][j]:.3f} / {r['eps_opt' + suffix][i][j]:.2f} / "
                     f"{r['omega_opt' + suffix][i][j]:.2f}" for j in range(len(r["gamma"]))]
            rows.append(f"| {a:g} | " + " | ".join(cells) + " |")
        rows.append("")
    return rows[:-1]


def _gamma_head(first: str, gammas: list[float]) -> list[str]:
    return [f"| {first} | " + " | ".join(f"{g:g}" for g in gammas) + " |",
            "|---|" + "---|" * len(gammas)]


def _eo(eps: float, omega: float) -> str:
    return f"({eps:g}, {omega:g})"


def sensitivity_orbit_rows(r: dict) -> list[str]:
    """The orbit each Gamma flies (its Fig. 6 optimum), its reach and eq. (6)'s speed bound."""
    o = r["n_map"]["orbits"]
    return [*_gamma_head("Gamma", [x["gamma"] for x in o]),
            "| (eps, omega) | " + " | ".join(_eo(x["eps"], x["omega"]) for x in o) + " |",
            "| R_min, v_max | " + " | ".join(f"{x['r_min']:.3f} m, {x['v_max']:.3f} m/s"
                                             for x in o) + " |",
            "| R_apo, R_reach | " + " | ".join(f"{x['r_apo']:.3f}, {x['reach']:.3f} m"
                                               for x in o) + " |",
            "| v_T, v_T - v0 | " + " | ".join(f"{x['v_t']:.2f}, {x['v_t_minus_v0']:.2f} m/s"
                                              for x in o) + " |"]


def sensitivity_n_rows(m: dict) -> list[str]:
    """P_capture / P_align over (N, Gamma), the line through O."""
    return [*_gamma_head("N \\ Gamma", m["gamma"]),
            *(f"| {n} | " + " | ".join(f"{m['p_capture'][i][j]:.3f} / {m['p_align'][i][j]:.3f}"
                                       for j in range(len(m["gamma"]))) + " |"
              for i, n in enumerate(m["n_guardians"]))]


def sensitivity_search_rows(s: dict) -> list[str]:
    """P (eps, omega) of the best orbit of the search per (N, Gamma), for each criterion."""
    rows = _gamma_head("N \\ Gamma", s["gamma"])
    for crit, label in (("capture", "P_capture"), ("align", "P_align")):
        for i, n in enumerate(s["n_guardians"]):
            cells = [f"{b['p']:.3f} {_eo(b['eps'], b['omega'])}" for b in s[f"best_{crit}"][i]]
            rows.append(f"| {f'{label}, {n}' if i == 0 else n} | " + " | ".join(cells) + " |")
    return rows


def sensitivity_miss_rows(m: dict) -> list[str]:
    """P_capture / P_align / P_encounter (d) over (d / (R_reach + rho_p), Gamma), N fixed."""
    return [*_gamma_head("f \\ Gamma", m["gamma"]),
            *(f"| {f:g} | " + " | ".join(
                f"{m['p_capture'][i][j]:.3f} / {m['p_align'][i][j]:.3f} / "
                f"{m['p_encounter'][i][j]:.3f} ({m['miss_distance'][i][j]:.2f} m)"
                for j in range(len(m["gamma"]))) + " |"
              for i, f in enumerate(m["miss_fraction"]))]


def _signed(x: float) -> str:
    return f"{round(x, 3) + 0.0:+.3f}"


def sensitivity_check_rows(r: dict) -> list[str]:
    """The numbers the readings rest on, per Gamma: each guardian's own capture probability q
    if the N = 4 row were 4 independent tries, how far 1 - (1 - q)^N is from the rest of the
    column; how much the best orbit of the search beats the fixed one (P_capture), and in how
    many N the fixed orbit is within the best's 95 % interval; the widest interval."""
    m, s = r["n_map"], r["n_map"]["search"]
    ns, cols = m["n_guardians"], range(len(m["gamma"]))
    q = [1.0 - (1.0 - m["p_capture"][0][j]) ** (1.0 / ns[0]) for j in cols]
    dev = [[1.0 - (1.0 - q[j]) ** n - m["p_capture"][i][j] for i, n in enumerate(ns) if i]
           for j in cols]
    gain = [[s["best_capture"][i][j]["p"] - m["p_capture"][i][j] for i in range(len(ns))]
            for j in cols]
    top = [max(range(len(ns)), key=lambda i, g=g: g[i]) for g in gain]
    held = [sum(o[0] in s["best_capture"][i][j]["plateau"] for i in range(len(ns)))
            for j, o in zip(cols, s["orbits"], strict=True)]
    half = {c: max((hi - lo) / 2 for mp in (m, r["miss_map"]) if mp
                   for row in mp[f"ci95_{c}"] for lo, hi in row) for c in ("capture", "align")}
    return [*_gamma_head("Gamma", m["gamma"]),
            f"| q = 1 - (1 - P_{ns[0]})^(1/{ns[0]}) | " + " | ".join(f"{x:.3f}" for x in q)
            + " |",
            f"| 1 - (1 - q)^N minus P, N = {ns[1]}-{ns[-1]} | "
            + " | ".join(f"{_signed(min(d))} to {_signed(max(d))}" for d in dev) + " |",
            "| best of the search minus the fixed orbit, largest (N) | "
            + " | ".join(f"{_signed(g[t])} ({ns[t]})" for g, t in zip(gain, top, strict=True))
            + " |",
            "| fixed orbit within the best's 95 % interval | "
            + " | ".join(f"{h} of {len(ns)} N" for h in held) + " |",
            "",
            f"Largest 95 % half-width over both maps: {half['capture']:.3f} (P_capture), "
            f"{half['align']:.3f} (P_align)."]


def sensitivity_rows(r: dict) -> list[str]:
    """Every table of the Sensitivity section, blank-line separated: the orbits, the N map,
    the search (if run), the miss-distance map (if run), the checks behind the readings."""
    parts = [sensitivity_orbit_rows(r)]
    if r["n_map"]:
        parts.append(sensitivity_n_rows(r["n_map"]))
        if r["n_map"].get("search"):
            parts += [sensitivity_search_rows(r["n_map"]["search"]), sensitivity_check_rows(r)]
    if r["miss_map"]:
        parts.append(sensitivity_miss_rows(r["miss_map"]))
    return [line for part in parts for line in (*part, "")][:-1]


def _cells(r: dict) -> dict[tuple, dict]:
    return {(c["gamma"], c["strategy"], c["assignment"], c["k"]): c for c in r["cells"]}


def intruders_capture_rows(r: dict) -> list[str]:
    """Per (Gamma, strategy, rule), for each K: P(every body) / P(at least one) / mean fraction
    captured under Definition 1."""
    cells = _cells(r)
    rows = ["| Gamma (orbit) | strategy | rule | " + " | ".join(f"K = {k}" for k in r["ks"])
            + " |", "|---|---|---|" + "---|" * len(r["ks"])]
    for o in r["orbits"]:
        g = o["gamma"]
        for s in r["strategies"]:
            for a in r["assignments"]:
                x = [cells[g, s, a, k]["capture"] for k in r["ks"]]
                rows.append(f"| {g:g} ({o['orbit_of_gamma']:g}) | {s} | {a} | " + " | ".join(
                    f"{c['p_all']:.3f} / {c['p_any']:.3f} / {c['mean_fraction']:.3f}"
                    for c in x) + " |")
    return rows


def intruders_align_rows(r: dict) -> list[str]:
    """Per (Gamma, strategy), for each K and rule: P(at least one body aligned) under eq. (6),
    none / nearer."""
    cells = _cells(r)
    rules = " / ".join(r["assignments"])
    rows = ["| Gamma | strategy | " + " | ".join(f"K = {k}: {rules}" for k in r["ks"]) + " |",
            "|---|---|" + "---|" * len(r["ks"])]
    for g in r["gammas"]:
        for s in r["strategies"]:
            rows.append(f"| {g:g} | {s} | " + " | ".join(" / ".join(
                f"{cells[g, s, a, k]['align']['p_any']:.3f}" for a in r["assignments"])
                for k in r["ks"]) + " |")
    return rows


def intruders_effect_rows(r: dict) -> list[str]:
    """nearer - none of P(every body captured), Definition 1, paired on the same seeds."""
    eff = {(e["gamma"], e["strategy"], e["k"]): e for e in r["assignment_effect"]}
    rows = ["| Gamma | strategy | " + " | ".join(f"K = {k}" for k in r["ks"]) + " |",
            "|---|---|" + "---|" * len(r["ks"])]
    for g in r["gammas"]:
        for s in r["strategies"]:
            rows.append(f"| {g:g} | {s} | " + " | ".join(
                _pm(eff[g, s, k]["capture"]["all"]) for k in r["ks"]) + " |")
    return rows


def intruders_reference_rows(r: dict, data: Path) -> list[str]:
    """K = 1 straight/none on the Fig. 5 sweeps' seeds against their committed optimum."""
    rows = ["| Gamma | orbit (R_min, v_max) | seeds | this study, K = 1 straight, none | "
            "docs/data/fig5_gamma*.json best |", "|---|---|---|---|---|"]
    for x in r["reference"]:
        f5 = load(data, f"fig5_gamma{x['gamma']:g}")
        b = f5["best"] if f5 else None
        ref = "-" if b is None else f"{b['p']:.3f} ({b['k']}/{b['n']})"
        rows.append(f"| {x['gamma']:g} | ({x['r_min']:.3f} m, {x['v_max']:.3f} m/s) | "
                    f"{x['seed']} .. {x['seed'] + x['trials'] - 1} | {x['p_capture']:.3f} "
                    f"({x['k_capture']}/{x['trials']}) | {ref} |")
    return rows


def intruders_rows(r: dict, data: Path) -> list[str]:
    """Every table of the several-intruders section, blank-line separated, and the largest
    95 % half-widths."""
    half = {m: max((c["capture"][f"ci95_{m}"][1] - c["capture"][f"ci95_{m}"][0]) / 2
                   for c in r["cells"]) for m in ("all", "any", "fraction")}
    parts = [intruders_reference_rows(r, data), intruders_capture_rows(r),
             intruders_align_rows(r), intruders_effect_rows(r),
             [f"Largest 95 % half-width, Definition 1: {half['all']:.3f} (P(all)), "
              f"{half['any']:.3f} (P(any)), {half['fraction']:.3f} (fraction, Hoeffding)."]]
    return [line for part in parts for line in (*part, "")][:-1]


def alignment_rows(r: dict) -> list[str]:
    """The velocity-alignment map: per (K_align, Gamma) P_capture [95 %] / P_align; P_capture
    minus K_align = 0 on the same seeds; the swarm's energy and speed at the arrival window's
    start over t = 0, and the largest 95 % half-widths."""
    gam, rows = r["gamma"], range(len(r["gains"]))
    orbit = "| orbit (R_min, v_max) | " + " | ".join(
        f"{o['r_min']:.3f} m, {o['v_max']:.3f} m/s (Gamma {o['orbit_of_gamma']:g})"
        for o in r["orbits"]) + " |"
    cells = [*_gamma_head("K_align [1/s] \\ Gamma", gam), orbit,
             *(f"| {r['gains'][i]:g} | " + " | ".join(
                 f"{r['p_capture'][i][j]:.3f} {_ci(r['ci95_capture'][i][j])} / "
                 f"{r['p_align'][i][j]:.3f}" for j in range(len(gam))) + " |" for i in rows)]
    diff = [*_gamma_head("K_align [1/s] \\ Gamma", gam),
            *(f"| {r['gains'][i]:g} | " + " | ".join(
                _pm(r["diff_capture"][i][j]) for j in range(len(gam))) + " |"
              for i in rows if r["gains"][i] != 0.0)]
    energy = [*_gamma_head("K_align [1/s] \\ Gamma", gam),
              "| t_in [s] | " + " | ".join(f"{t:g}" for t in r["t_s"][0]) + " |",
              *(f"| {r['gains'][i]:g} | " + " | ".join(
                  f"{r['energy_ratio'][i][j]:.3f} / {r['speed_ratio'][i][j]:.3f}"
                  for j in range(len(gam))) + " |" for i in rows)]
    half = {c: max((hi - lo) / 2 for row in r[f"ci95_{c}"] for lo, hi in row)
            for c in ("capture", "align")}
    note = (f"Largest 95 % half-width: {half['capture']:.3f} (P_capture), "
            f"{half['align']:.3f} (P_align); {r['trials']} trials per cell, rho_align = "
            f"{r['rho_align']:g} m.")
    return [line for part in (cells, diff, energy, [note]) for line in (*part, "")][:-1]


def _ms(d: dict) -> str:
    return "-" if d["mean"] is None else f"{d['mean']:.3f} ± {d['std']:.3f}"


def shape_tracking_rows(r: dict) -> list[str]:
    """Commanded against achieved (eps, omega), mean ± std over the guardians."""
    rows = ["| Gamma | commanded (eps, omega) | start | eq. (14) | achieved eps | achieved omega |",
            "|---|---|---|---|---|---|"]
    for c in r["tracking"]:
        start = "rest" if c["start"] == "rest" else "Fig. 5 orbit ({:.3f}, {:.3f})".format(
            c["start_orbit"]["eps"], c["start_orbit"]["omega"])
        rows.append(f"| {c['gamma']:g} | ({c['eps']:.3f}, {c['omega']:.2f}) | {start} | "
                    f"{'on' if c['avoid'] else 'off'} | {_ms(c['eps_achieved'])} | "
                    f"{_ms(c['omega_achieved'])} |")
    return rows


def shape_capture_rows(r: dict) -> list[str]:
    """P_capture / P_align of each variant, the committed Fig. 6 optimum's P beside."""
    names = ("ideal", "shape_orbit", "shape_rest", "shape_rest_avoid")
    rows = ["| alpha | Gamma | orbit (eps, omega) | fig6.json P_capture | paper law, ideal orbits"
            " | shape, from the orbits | shape, from rest | shape, from rest, eq. (14) |",
            "|---|---|---|---|---|---|---|---|"]
    for c in r["capture"]:
        m = c["committed"]
        rows.append(f"| {c['alpha']:g} | {c['gamma']:g} | ({c['eps']:.3f}, {c['omega']:.2f}) | "
                    f"{m['p']:.3f} ({m['k']}/{m['n']}) | " + " | ".join(
                        f"{c[n]['p']:.3f} / {c[n]['p_align']:.3f}" for n in names) + " |")
    return rows


def shape_effect_rows(r: dict) -> list[str]:
    """shape - ideal of P_capture, paired on the same seeds."""
    names = ("shape_orbit", "shape_rest", "shape_rest_avoid")
    rows = ["| alpha | Gamma | from the orbits | from rest | from rest, eq. (14) |",
            "|---|---|---|---|---|"]
    for c in r["capture"]:
        rows.append(f"| {c['alpha']:g} | {c['gamma']:g} | " + " | ".join(
            _pm(c[n]["minus_ideal"]) for n in names) + " |")
    return rows


def shape_rows(r: dict) -> list[str]:
    """Every table of the orbit-shape section, blank-line separated."""
    parts = [shape_tracking_rows(r), shape_capture_rows(r), shape_effect_rows(r)]
    return [line for part in parts for line in (*part, "")][:-1]


def load(data: Path, name: str) -> dict | None:
    path = data / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def tables(data: Path, only: list[str] | None = None) -> dict[str, list[str]]:
    out = {}
    f5 = [x for x in (load(data, "fig5_gamma0.5"), load(data, "fig5_gamma0.9"),
                      load(data, "fig5_gamma0.5_wide")) if x]
    if f5 and (not only or "fig5" in only):
        out["fig5"] = fig5_rows(f5)
    f6 = load(data, "fig6")
    if f6 and (not only or "fig6" in only):
        out["fig6"] = fig6_rows(f6)
    sens = load(data, "sensitivity")
    if sens and (not only or "sensitivity" in only):
        out["sensitivity"] = sensitivity_rows(sens)
    intr = load(data, "intruders")
    if intr and (not only or "intruders" in only):
        out["intruders"] = intruders_rows(intr, data)
    align = load(data, "alignment")
    if align and (not only or "alignment" in only):
        out["alignment"] = alignment_rows(align)
    shape = load(data, "shape")
    if shape and (not only or "shape" in only):
        out["shape"] = shape_rows(shape)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "docs" / "data")
    ap.add_argument("--only", nargs="*", choices=("fig5", "fig6", "sensitivity", "intruders",
                                                  "alignment", "shape"), default=None)
    a = ap.parse_args()
    for name, rows in tables(a.data, a.only).items():
        print(f"<!-- {name}: bench/report_tables.py --only {name} -->")
        print("\n".join(rows))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())

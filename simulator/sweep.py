"""Running many Monte Carlo cells: on this machine's cores or on a Dask cluster.

A sweep is a list of cells; a cell is a scenario (dotted-key overrides of a base scenario) and
a number of trials. Trial k of every cell uses the seed s_k = seed + k (`batch.trial_seeds`), so
cell c's trial k is exactly ``mosquito run --seed s_k`` of cell c's scenario, and neighbouring
cells see the same intruder headings and guardian phases (common random numbers: the map is
smoother than independent draws would make it). A cell's result depends on nothing but its
scenario and its seeds, so it is the same for any number of workers, any chunking and any
cluster.

Work is cut into tasks of about `TASK_TRIALS` trials (a big cell is split across tasks, small
cells with the same physics share one batch) and run in a `ProcessPoolExecutor` (all cores by
default), in-process for one worker, or with ``dask=ADDRESS`` on a `distributed.Client` (the
`[dask]` extra). A tqdm progress bar on stderr (the `[plot]` extra) counts trials.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.config import Scenario, with_overrides
from simulator.batch import (
    Draws,
    Outcome,
    Trials,
    align_speeds,
    draw,
    place,
    simulate,
    trial_seeds,
)
from simulator.stats import clopper_pearson

#: trials per task: big enough for numpy to be efficient, small enough to balance and report
TASK_TRIALS = 1000

#: keys that only change a trial's initial conditions, not the physics `simulate` integrates
_INITIAL_ONLY = {"swarm": ("r_min", "v_max", "eps", "omega", "ring_radius", "spin")}


@dataclass(frozen=True)
class CellResult:
    """Monte Carlo estimate of one cell."""

    k: int
    """trials captured"""
    n: int
    """trials run"""
    encounters: int
    """trials in which some guardian started a pursuit (a close encounter, within rho_p)"""
    mean_t_capture: float
    """mean capture time over captured trials [s] (NaN if none)"""
    k_align: int | None = None
    """trials with a first encounter at a relative speed <= eq. (6)'s v0 (`run_cells(align=)`)"""
    k_align_bound: int | None = None
    """the same with the bound of Prop. 2's proof, sqrt(c (rho_a^2 - rho_p^2))"""
    captured: np.ndarray | None = field(default=None, compare=False, repr=False)
    """(n,) bool, trial by trial (trial k: seed + k): for paired comparisons"""
    aligned: np.ndarray | None = field(default=None, compare=False, repr=False)
    """(n,) bool, trial by trial: eq. (6) with v0 (with `align`)"""

    @property
    def p(self) -> float:
        return self.k / self.n if self.n else float("nan")

    def ci(self, confidence: float = 0.95) -> tuple[float, float]:
        return clopper_pearson(self.k, self.n, confidence)

    @property
    def p_align(self) -> float:
        return self.k_align / self.n if self.n and self.k_align is not None else float("nan")

    def ci_align(self, confidence: float = 0.95) -> tuple[float, float]:
        return clopper_pearson(self.k_align or 0, self.n, confidence)

    @property
    def p_align_bound(self) -> float:
        return (self.k_align_bound / self.n if self.n and self.k_align_bound is not None
                else float("nan"))

    def criterion(self, name: str) -> tuple[int, float, tuple[float, float]]:
        """(k, p, ci95) under a capture criterion: "capture" (simulated pursuit, Definition 1),
        "align" (an encounter within eq. (6)'s v0) or "align_bound" (within the proof's bound)."""
        k = {"capture": self.k, "align": self.k_align, "align_bound": self.k_align_bound}[name]
        if k is None:
            raise ValueError(f"criterion {name!r} was not recorded: run_cells(align=True)")
        return k, k / self.n, clopper_pearson(k, self.n)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.ci()
        t = None if np.isnan(self.mean_t_capture) else round(float(self.mean_t_capture), 4)
        out = {"k": self.k, "n": self.n, "p": self.p, "ci95": [lo, hi],
               "encounters": self.encounters, "mean_t_capture_s": t}
        if self.k_align is not None:
            out.update({"k_align": self.k_align, "p_align": self.p_align,
                        "ci95_align": list(self.ci_align()), "k_align_bound": self.k_align_bound,
                        "p_align_bound": self.p_align_bound})
        return out


def physics_key(sc: Scenario) -> Scenario:
    """What `simulate` integrates: the scenario without the values that only set up trials. A
    plug-in swarming law may resolve its parameters against the whole scenario (a `bind`, e.g.
    the shape law's orbit from v_T), so with one the intruder stays in the key."""
    swarm = dataclasses.replace(sc.swarm, **{k: None for k in ("r_min", "v_max", "eps", "omega")},
                                ring_radius=1.0, spin=type(sc.swarm.spin).RANDOM)
    intruder = sc.intruder if sc.swarm.law != "paper" else type(sc.intruder)(v_t=1.0)
    return dataclasses.replace(sc, name="", seed=0, swarm=swarm, intruder=intruder)


def cell_scenarios(base: Scenario, cells: Sequence[Mapping[str, Any]]) -> list[Scenario]:
    """Each cell's validated scenario (ConfigError names the cell's bad value)."""
    return [with_overrides(base, ov) for ov in cells]


def _per_cell(trials: int | Sequence[int], cells: int) -> list[int]:
    return [int(trials)] * cells if isinstance(trials, int) else [int(t) for t in trials]


def plan(scenarios: Sequence[Scenario], trials: int | Sequence[int], seed: int,
         task_trials: int = TASK_TRIALS, one_pursuit: bool = False, align: bool = False
         ) -> list[dict[str, Any]]:
    """Cut the cells into tasks of about `task_trials` trials; each task shares one physics.

    trials: per cell, or one number for all."""
    units_by_key: dict[Scenario, list[dict[str, Any]]] = {}
    for c, (sc, n) in enumerate(zip(scenarios, _per_cell(trials, len(scenarios)), strict=True)):
        for start in range(0, n, task_trials):
            unit = {"cell": c, "scenario": sc, "start": start,
                    "count": min(task_trials, n - start)}
            units_by_key.setdefault(physics_key(sc), []).append(unit)
    tasks = []
    for units in units_by_key.values():
        batch: list[dict[str, Any]] = []
        size = 0
        for unit in units:
            if batch and size + unit["count"] > task_trials:
                tasks.append({"seed": seed, "one_pursuit": one_pursuit, "align": align,
                              "units": batch})
                batch, size = [], 0
            batch.append(unit)
            size += unit["count"]
        if batch:
            tasks.append({"seed": seed, "one_pursuit": one_pursuit, "align": align,
                          "units": batch})
    tasks.sort(key=_cost, reverse=True)  # longest first: the pool's tail is short
    return tasks


def _cost(task: Mapping[str, Any]) -> float:
    """A guess of a task's work: trials x the time the intruder takes to arrive."""
    total = 0.0
    for u in task["units"]:
        i = u["scenario"].intruder
        arrival = i.arrival_s if i.arrival_s is not None else i.arrival_window_s[1]
        total += u["count"] * u["scenario"].swarm.n * (arrival + 1.0)
    return total


_DRAWS: dict[tuple, Draws] = {}


def _draws(sc: Scenario, seed: int, start: int, count: int) -> Draws:
    """The variates of seeds seed+start .. (they depend on the formation kind only); cached."""
    w, i = sc.swarm, sc.intruder
    key = (w.n, w.formation, w.spin, i.heading_deg is None, i.arrival_s is None, seed, start,
           count)
    if key not in _DRAWS:
        if len(_DRAWS) > 64:
            _DRAWS.clear()
        _DRAWS[key] = draw(sc, trial_seeds(seed, count, start))
    return _DRAWS[key]


def run_task(task: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Run one task (picklable in and out): one `simulate` over all its units' trials."""
    parts, scenarios = [], []
    for unit in task["units"]:
        sc = unit["scenario"]
        scenarios.append(sc)
        parts.append(place(sc, _draws(sc, task["seed"], unit["start"], unit["count"])))
    align = task.get("align", False)
    speeds = align_speeds(scenarios[0]) if align else None  # the same physics in every unit
    out = simulate(scenarios[0], Trials.concat(parts), one_pursuit=task.get("one_pursuit", False),
                   align=min(speeds) if speeds else None)
    aligned = out.aligned(speeds[0]) if speeds else None
    bound = out.aligned(speeds[1]) if speeds else None
    results, at = [], 0
    for unit in task["units"]:
        sl = slice(at, at + unit["count"])
        at += unit["count"]
        cap = out.captured[sl]
        res = {"cell": unit["cell"], "start": unit["start"], "k": int(cap.sum()),
               "n": int(cap.size), "encounters": int(np.isfinite(out.t_encounter[sl]).sum()),
               "sum_t_capture": float(np.nansum(out.t_capture[sl])), "captured": cap.copy()}
        if speeds:
            res.update({"k_align": int(aligned[sl].sum()), "k_align_bound": int(bound[sl].sum()),
                        "aligned": aligned[sl].copy()})
        results.append(res)
    return results


def _progress(total: int, desc: str, enabled: bool | None):
    from agent.progress import bar

    return bar(total, desc, "trial", enabled=enabled)


def execute(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int | None,
            dask: str | None = None) -> Iterable[tuple[Any, Any]]:
    """Yield (task, fn(task)) for every task, in completion order: in this process (workers
    1, or one task), in a pool of `workers` processes (None: all cores), or on the Dask
    scheduler at address `dask`. `fn` must be picklable (a module-level function). Shared by
    every sweep (`run_cells`, `simulator.intruder_study`)."""
    if dask:
        from agent.extras import require

        distributed = require("distributed", "dask")
        Client, dask_completed = distributed.Client, distributed.as_completed

        with Client(dask, timeout="10s") as client:
            futures = client.map(fn, tasks, pure=False)
            index = {f.key: t for f, t in zip(futures, tasks, strict=True)}
            for fut in dask_completed(futures):
                yield index[fut.key], fut.result()
        return
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(tasks) == 1:
        for t in tasks:
            yield t, fn(t)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(fn, t): t for t in tasks}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()


def run_cells(base: Scenario, cells: Sequence[Mapping[str, Any]], *,
              trials: int | Sequence[int], seed: int,
              workers: int | None = None, dask: str | None = None,
              progress: bool | None = None, desc: str = "sweep",
              one_pursuit: bool = False, align: bool = False,
              task_trials: int = TASK_TRIALS) -> list[CellResult]:
    """Estimate P_capture in every cell with `trials` trials each (seeds seed .. seed+trials-1;
    a sequence gives each cell its own count).

    workers: processes on this machine (None: all cores; 1: in this process). dask: the address
    of a Dask scheduler to run the tasks on instead. progress: tqdm bar on stderr (None: only if
    stderr is a terminal). one_pursuit: see `batch.simulate`. align: also score eq. (6)'s
    encounter criterion (`CellResult.k_align`, `k_align_bound`; `batch.simulate(align=)`).
    task_trials: trials per task. Each result carries its trials' outcomes in seed order.
    """
    scenarios = cell_scenarios(base, cells)
    tasks = plan(scenarios, trials, seed, task_trials, one_pursuit=one_pursuit, align=align)
    k = np.zeros(len(cells), dtype=np.int64)
    n = np.zeros(len(cells), dtype=np.int64)
    enc = np.zeros(len(cells), dtype=np.int64)
    tsum = np.zeros(len(cells))
    counts = _per_cell(trials, len(cells))
    captured = [np.zeros(m, dtype=bool) for m in counts]
    aligned = [np.zeros(m, dtype=bool) for m in counts] if align else None
    k_al = np.zeros(len(cells), dtype=np.int64)
    k_bd = np.zeros(len(cells), dtype=np.int64)
    with _progress(sum(counts), desc, progress) as bar:
        for _task, res in execute(run_task, tasks, workers, dask):
            bar.update(sum(r["n"] for r in res))
            for r in res:
                c = r["cell"]
                k[c] += r["k"]
                n[c] += r["n"]
                enc[c] += r["encounters"]
                tsum[c] += r["sum_t_capture"]
                captured[c][r["start"]:r["start"] + r["n"]] = r["captured"]
                if aligned is not None:
                    k_al[c] += r["k_align"]
                    k_bd[c] += r["k_align_bound"]
                    aligned[c][r["start"]:r["start"] + r["n"]] = r["aligned"]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_t = np.where(k > 0, tsum / np.maximum(k, 1), np.nan)
    return [CellResult(int(k[c]), int(n[c]), int(enc[c]), float(mean_t[c]),
                       int(k_al[c]) if align else None, int(k_bd[c]) if align else None,
                       captured[c], aligned[c] if aligned is not None else None)
            for c in range(len(cells))]


def run_outcomes(scenario: Scenario, trials: int, seed: int) -> Outcome:
    """Every trial's outcome of one scenario, in this process (for the tests and the report)."""
    return simulate(scenario, place(scenario, draw(scenario, trial_seeds(seed, trials))))

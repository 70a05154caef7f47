"""Time series derived from a recorded run (`logs.run.Run`): what `analyze` and `plot` show.

Speeds are split as in Fig. 8b: radial v_r = (r . v) / |r| and tangential v_t = (r x v) / |r|
[m/s], r and v relative to the protected point O (the origin). Pursuit intervals come from the
commanded phase (lambda of eq. 13). Pure (numpy).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.perception import Phase
from logs.run import Run, Tracks


def speeds(tr: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """(T, G) radial and tangential speed of each guardian [m/s] (Fig. 8b)."""
    return radial_tangential(tr.pos[:, tr.guardians], tr.vel[:, tr.guardians])


def radial_tangential(r: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """v_r and v_t [m/s] of positions r [m] and velocities v [m/s], shape (..., 2) each
    (Fig. 8b); NaN at O, where neither is defined."""
    n = np.sqrt(np.sum(r * r, axis=-1))
    n = np.where(n > 0, n, np.nan)
    v_r = np.sum(r * v, axis=-1) / n
    v_t = (r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]) / n
    return v_r, v_t


def pursuit_intervals(run: Run) -> list[dict[str, Any]]:
    """Every stretch of ticks a guardian commanded the pursuit phase, with its target."""
    c, t = run.commanded, run.tracks.t
    out = []
    for j, gid in enumerate(c.guardian_ids):
        on = c.phase[:, j] == Phase.PURSUIT
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            out.append({"guardian": int(gid), "start": int(a), "end": int(b),
                        "target": int(c.target[a, j]), "t_start_s": float(t[a]),
                        "t_end_s": float(t[b - 1])})
    return out

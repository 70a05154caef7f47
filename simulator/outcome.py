"""Deciding a trial's outcome: Definition 1 on a finite horizon. Pure, vectorized.

Definition 1 calls a capture successful if the target stays within r_cap = rho_a of the pursuer
for all t > t_cap. A run is finite, so: a guardian has captured the intruder once it has been in
the pursuit phase, with the target within rho_a, for `capture_hold_s` without a break. The
pursuit phase ends (an escape) when the target leaves rho_a (A2). The world process (ground-truth
events) and the Monte Carlo engine both use `CaptureTracker`, so they decide alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class CaptureTracker:
    """Per-guardian pursuit hold times over a batch: arrays of shape (..., N)."""

    hold_s: float
    """capture_hold_s of the scenario [s]"""
    held: np.ndarray
    """time each guardian has continuously pursued with the target within rho_a [s]"""
    captured: np.ndarray
    """whether each guardian has captured (latched)"""
    t_capture: np.ndarray
    """time of capture [s], NaN where not captured"""

    @classmethod
    def zeros(cls, shape: tuple[int, ...], hold_s: float) -> CaptureTracker:
        return cls(hold_s, np.zeros(shape), np.zeros(shape, dtype=bool), np.full(shape, np.nan))

    def update(self, pursuing: np.ndarray, t: float, dt: float) -> np.ndarray:
        """Account one tick ending at time t; return which guardians captured at this tick.

        pursuing: (..., N) True where the guardian is in the pursuit phase (lambda = 1) with the
        intruder within rho_a for the whole tick.
        """
        pursuing = np.asarray(pursuing, dtype=bool)
        self.held = np.where(pursuing, self.held + dt, 0.0)
        new = (self.held >= self.hold_s - 1e-9) & ~self.captured
        self.captured = self.captured | new
        self.t_capture = np.where(new, t, self.t_capture)
        return new

    def any_captured(self) -> np.ndarray:
        """(...) whether any guardian of each trial has captured."""
        return np.any(self.captured, axis=-1)

    def capturer(self, j: int = 0) -> int | None:
        """For a tracker over (guardians, intruders): the guardian that captured intruder j
        first (lowest id on a tie), or None."""
        captured = self.captured[:, j]
        if not captured.any():
            return None
        return int(np.argmin(np.where(captured, self.t_capture[:, j], np.inf)))


def intruder_outcomes(tracker: CaptureTracker, ids: Sequence[int], strategies: Sequence[str],
                      closest: Sequence[float | None]) -> list[dict[str, Any]]:
    """Per intruder j: {id, strategy, captured, capturer, t_capture_s, closest_approach_m},
    from a (guardians, intruders) tracker; what the world's and the referee's summaries list."""
    out = []
    for j, (iid, name) in enumerate(zip(ids, strategies, strict=True)):
        who = tracker.capturer(j)
        out.append({
            "id": int(iid),
            "strategy": name,
            "captured": who is not None,
            "capturer": who,
            "t_capture_s": None if who is None else float(tracker.t_capture[who, j]),
            "closest_approach_m": closest[j],
        })
    return out

"""Assembling one tick's inputs from pose cells and clocks that arrive in any order. Pure.

Zenoh keeps order per key, and across keys only within one subscriber, so a cell of tick k may
arrive after tick k's clock. The clock lists the occupied cells; the tick is complete for an
agent once every occupied cell it is subscribed to has arrived. If several ticks are complete
(real time, or after a stall), the agent acts on the newest and skips the older ones; in
lockstep there is never more than one pending tick. The same rule serves both modes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agent.cells import Cell
from agent.controller import Bodies
from agent.messages import Clock, PoseCell


@dataclass
class TickAssembler:
    """Pending cells and clocks of ticks not acted on yet."""

    last: int = -1
    """the last tick acted on (or skipped); older samples are stale"""
    frames: dict[int, dict[Cell, PoseCell]] = field(default_factory=dict)
    clocks: dict[int, tuple[Clock, float]] = field(default_factory=dict)
    """tick -> (clock, monotonic time it arrived)"""
    skipped: int = 0

    def add_cell(self, cell: PoseCell) -> bool:
        """Keep a cell sample; False if its tick is stale (already acted on)."""
        if cell.tick <= self.last:
            return False
        self.frames.setdefault(cell.tick, {})[cell.cell] = cell
        return True

    def add_clock(self, clock: Clock, now: float) -> bool:
        if clock.tick <= self.last:
            return False
        self.clocks[clock.tick] = (clock, now)
        return True

    def missing(self, tick: int, subscribed: frozenset[Cell]) -> set[Cell]:
        """Occupied cells of `tick` within `subscribed` that have not arrived."""
        clock = self.clocks[tick][0]
        have = self.frames.get(tick, {})
        return {c for c in clock.cells if c in subscribed and c not in have}

    def ready(self, subscribed: frozenset[Cell]) -> Clock | None:
        """The newest complete tick, if any (older pending ticks are then skipped)."""
        for tick in sorted(self.clocks, reverse=True):
            if not self.missing(tick, subscribed):
                return self.clocks[tick][0]
        return None

    def oldest_waiting(self) -> tuple[Clock, float] | None:
        """The oldest pending clock and when it arrived (for the late-cell fallback)."""
        if not self.clocks:
            return None
        return self.clocks[min(self.clocks)]

    def take(self, tick: int) -> dict[Cell, PoseCell]:
        """The cells of `tick`; forget it and every older tick (counting skipped clocks)."""
        cells = self.frames.get(tick, {})
        self.skipped += sum(1 for k in self.clocks if k < tick)
        self.last = max(self.last, tick)
        self.frames = {k: v for k, v in self.frames.items() if k > tick}
        self.clocks = {k: v for k, v in self.clocks.items() if k > tick}
        return cells


def usable_bodies(cells: list[PoseCell]) -> tuple[Bodies, frozenset[int]]:
    """The bodies of `cells` an agent may perceive, and the ids dropped as not tracked.

    Motion capture marks each body's tracking-valid flag (`PoseCell.valid`; empty means all
    valid, as the world publishes). A body whose flag is False is left out of perception for
    that frame, never silently used; the agent counts it, and fails safe if it is itself. The
    agent process and `mosquito verify` both build the controller's input with this function.
    """
    if all(not c.valid or all(c.valid) for c in cells):
        return Bodies.merge(cells), frozenset()
    keep, dropped = [], set()
    for c in cells:
        if not c.valid or all(c.valid):
            keep.append(c)
            continue
        idx = [k for k, ok in enumerate(c.valid) if ok]
        dropped.update(i for i, ok in zip(c.ids, c.valid, strict=True) if not ok)
        pos, vel = c.positions[idx], c.velocities[idx]
        keep.append(PoseCell.build(c.src, c.tick, c.t, c.cell, [c.ids[k] for k in idx],
                                   [c.kinds[k] for k in idx], pos, vel, stamp=c.stamp))
    return Bodies.merge(keep), frozenset(dropped)

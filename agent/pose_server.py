"""The pose source's side of the wire: publish a frame's cells, then its clock; serve fetches.

Whoever owns the poses (the world in simulation, the ground station with motion capture) uses
one `PoseServer` per session. For every tick or mocap frame k:

1. `publish(k, t, cells, live)` stores the frame, puts one `PoseCell` per occupied cell on
   `Keys.pose(cx, cy)`, then one `Clock` listing the occupied cells (and, in lockstep, the
   guardians the world waits for). The first `MAX_PUBLISHERS` cells used get a declared
   publisher each, kept until `close()`; any further cell (a body that flew far away, like the
   intruder after its pass) is put through the session. Publishers are never undeclared while
   the server runs: in eclipse-zenoh 1.10 every declare/undeclare leaves a key-expression
   mapping behind in the session (each declaration then scans them all), and after 65,535 of
   them the next declaration spins for ever. Undeclaring cells that had been empty for a
   while hung the world of a 60-minute soak after 49 minutes (docs/deployment.md, "Soak");
   the bytes on the wire are the same either way;
2. a queryable on `Keys.pose_all()` answers fetches for the last `history` frames (see
   `agent.keys.fetch_parameters`): an agent that jumped beyond its subscribed cells, or that
   looks for itself at start-up, gets exactly the cells it needs, and counts them.

`serve(k, t, cells)` stores a frame without publishing it (the world's tick 0, so agents can
find themselves before the run starts). Transport module: imports zenoh.
"""

from __future__ import annotations

import threading
from collections import Counter, OrderedDict
from collections.abc import Iterable, Sequence

import numpy as np
import zenoh

from agent.cells import Cell
from agent.errors import WireError
from agent.keys import Keys, parse_fetch_parameters
from agent.messages import Clock, PoseCell, encode

MAX_PUBLISHERS = 256
"""declared publishers per server at most (the cells used first); beyond, `Session.put`"""


class PoseServer:
    """Publishes pose frames cell by cell and serves recent frames to fetches."""

    def __init__(self, session: zenoh.Session, keys: Keys, src: str, history: int = 64):
        self.session = session
        self.keys = keys
        self.src = src
        self.history = history
        self.published: Counter[str] = Counter()
        """samples put, by key class ("pose", "clock")"""
        self.fetches: Counter[str] = Counter()
        """fetches answered: "cells" (cells sent), "body", "unknown_tick", "bad" """
        self._pubs: dict[Cell, zenoh.Publisher] = {}
        """cell -> the last frame published on it (publishers of cells long empty go)"""
        self._frames: OrderedDict[int, tuple[float, dict[Cell, bytes], dict[int, Cell]]]
        self._frames = OrderedDict()
        self._lock = threading.Lock()
        self._clock_pub = session.declare_publisher(
            keys.clock(), congestion_control=zenoh.CongestionControl.BLOCK)
        self._queryable = session.declare_queryable(
            keys.pose_all(), zenoh.handlers.Callback(self._on_query, indirect=False))

    def _put(self, cell: Cell, payload: bytes) -> None:
        pub = self._pubs.get(cell)
        if pub is None and len(self._pubs) < MAX_PUBLISHERS:
            pub = self._pubs[cell] = self.session.declare_publisher(
                self.keys.pose(*cell), congestion_control=zenoh.CongestionControl.BLOCK)
        if pub is not None:
            pub.put(payload)
        else:
            self.session.put(self.keys.pose(*cell), payload,
                             congestion_control=zenoh.CongestionControl.BLOCK)

    def serve(self, tick: int, t: float, cells: Iterable[PoseCell]) -> dict[Cell, bytes]:
        """Store a frame for fetches (without publishing it); return its cell payloads."""
        payloads = {c.cell: encode(c) for c in cells}
        where = {i: c.cell for c in cells for i in c.ids}
        with self._lock:
            self._frames[int(tick)] = (float(t), payloads, where)
            while len(self._frames) > self.history:
                self._frames.popitem(last=False)
        return payloads

    def publish(self, tick: int, t: float, cells: Sequence[PoseCell],
                live: Iterable[int] = ()) -> Clock:
        """Store, publish every cell of the frame, then its clock; return the clock sent."""
        payloads = self.serve(tick, t, cells)
        for cell, payload in payloads.items():
            self._put(cell, payload)
        self.published["pose"] += len(payloads)
        clock = Clock(src=self.src, tick=int(tick), t=float(t),
                           cells=tuple(sorted(payloads)), live=tuple(int(i) for i in live))
        self._clock_pub.put(encode(clock))
        self.published["clock"] += 1
        return clock

    def _empty(self, tick: int, t: float, cell: Cell) -> bytes:
        none = np.zeros((0, 2))
        return encode(PoseCell.build(self.src, tick, t, cell, (), (), none, none))

    def _on_query(self, query: zenoh.Query) -> None:
        """Zenoh thread: answer from memory only, never block."""
        p = query.parameters
        try:
            tick, cells, body = parse_fetch_parameters(
                {name: p.values(name) for name in ("tick", "cells", "body")})
        except WireError as exc:
            self.fetches["bad"] += 1
            query.reply_err(str(exc).encode())
            return
        with self._lock:
            if tick is None and self._frames:
                tick = next(reversed(self._frames))
            frame = self._frames.get(tick) if tick is not None else None
        if frame is None:
            self.fetches["unknown_tick"] += 1
            query.reply_err(f"{self.src} does not hold tick {tick}".encode())
            return
        t, payloads, where = frame
        if body is not None:
            cell = where.get(body)
            if cell is None:
                self.fetches["unknown_body"] += 1
                query.reply_err(f"body {body} is not in tick {tick}".encode())
                return
            cells = [cell]
            self.fetches["body"] += 1
        for cell in cells:
            payload = payloads.get(cell)
            query.reply(self.keys.pose(*cell),
                        payload if payload is not None else self._empty(tick, t, cell))
            self.fetches["cells"] += 1

    def close(self) -> None:
        self._queryable.undeclare()

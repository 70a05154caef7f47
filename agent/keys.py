"""The key layout of mosquito-swarm: the only place that formats or parses a key string.

Under one prefix per swarm (the swarm name isolates runs that share a network)::

    mosquito/<swarm>/pose/<cx>/<cy>      PoseCell  bodies in pose cell (cx, cy) for one tick/frame
    mosquito/<swarm>/clock               Clock     tick k is complete; lists the occupied cells
    mosquito/<swarm>/cmd/<id>            Command   guardian id's acceleration for tick k
    mosquito/<swarm>/status/<id>         Status    phase, target, counters of guardian id
    mosquito/<swarm>/param/<name>        Param     live parameter (h_des, ...)
    mosquito/<swarm>/event/<kind>        Event     ground truth and faults (capture, lost, ...)
    mosquito/<swarm>/gs/<topic>/<id>     GsTelemetry  ground-station telemetry
    mosquito/<swarm>/alive/<role>/<id>   liveliness tokens (no payload)

The payloads are `agent.messages`; the cell geometry is `agent.cells`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from agent.cells import Cell
from agent.errors import WireError

PREFIX = "mosquito"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def check_name(what: str, name: str) -> str:
    """Swarm names, parameter names, event kinds: letters, digits, '_' and '-' only."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise WireError(f"{what} {name!r} must be letters, digits, '_' or '-' (no '/', '*', ' ')")
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions of one swarm."""

    swarm: str

    def __post_init__(self) -> None:
        check_name("swarm name", self.swarm)

    @property
    def root(self) -> str:
        return f"{PREFIX}/{self.swarm}"

    def all(self) -> str:
        return f"{self.root}/**"

    def pose(self, cx: int, cy: int) -> str:
        return f"{self.root}/pose/{int(cx)}/{int(cy)}"

    def pose_all(self) -> str:
        return f"{self.root}/pose/*/*"

    def clock(self) -> str:
        return f"{self.root}/clock"

    def cmd(self, gid: int) -> str:
        return f"{self.root}/cmd/{int(gid)}"

    def cmd_all(self) -> str:
        return f"{self.root}/cmd/*"

    def status(self, gid: int) -> str:
        return f"{self.root}/status/{int(gid)}"

    def status_all(self) -> str:
        return f"{self.root}/status/*"

    def param(self, name: str) -> str:
        return f"{self.root}/param/{check_name('parameter name', name)}"

    def param_all(self) -> str:
        return f"{self.root}/param/*"

    def event(self, kind: str) -> str:
        return f"{self.root}/event/{check_name('event kind', kind)}"

    def event_all(self) -> str:
        return f"{self.root}/event/*"

    def gs(self, topic: str, vid: int) -> str:
        return f"{self.root}/gs/{check_name('telemetry topic', topic)}/{int(vid)}"

    def gs_all(self) -> str:
        return f"{self.root}/gs/**"

    def alive(self, role: str, ident: int | str = 0) -> str:
        return f"{self.root}/alive/{check_name('role', role)}/{ident}"

    def alive_role(self, role: str) -> str:
        return f"{self.root}/alive/{check_name('role', role)}/*"

    def alive_all(self) -> str:
        return f"{self.root}/alive/**"

    def parse(self, key: str) -> tuple[str, tuple[str, ...]]:
        """Split a key of this swarm into (topic, args): ('pose', ('3', '-1')), ('clock', ())."""
        prefix = self.root + "/"
        if not key.startswith(prefix):
            raise WireError(f"key {key!r} is not under {prefix}")
        parts = key[len(prefix) :].split("/")
        topic, args = parts[0], tuple(parts[1:])
        expected = {"pose": 2, "clock": 0, "cmd": 1, "status": 1, "param": 1, "event": 1,
                    "gs": 2, "alive": 2}
        if topic not in expected or len(args) != expected[topic]:
            raise WireError(f"key {key!r} does not fit the key layout (agent/keys.py)")
        return topic, args

    def pose_cell(self, key: str) -> Cell | None:
        """The cell (cx, cy) of a pose key of this swarm, or None if `key` is not one."""
        head = self.root + "/pose/"
        if not key.startswith(head):
            return None
        parts = key[len(head) :].split("/")
        if len(parts) != 2:
            return None
        try:
            return (int(parts[0]), int(parts[1]))
        except ValueError:
            return None


# ---- fetching pose cells (the pose source's queryable) ---------------------------------------
#
# Whoever publishes poses (the world, the ground station) also serves them on a queryable
# declared on `Keys.pose_all()`, for an agent that needs a cell it is not subscribed to (after a
# jump, and to find itself at start-up). Selector parameters:
#
#     tick=K        the tick or mocap frame (default: the newest one the source holds)
#     cells=1,2|3,-4  the cells wanted; each is answered on its own pose key, an empty cell with
#                   a PoseCell of no bodies
#     body=I        instead of cells: the one cell that holds body I
#
# An unknown tick, or a body not present, is answered with a reply error.


def fetch_parameters(tick: int | None = None, cells: Iterable[Cell] | None = None,
                     body: int | None = None) -> str:
    """The selector parameters of a pose fetch (see above)."""
    parts = []
    if tick is not None:
        parts.append(f"tick={int(tick)}")
    if cells is not None:
        parts.append("cells=" + "|".join(f"{int(cx)},{int(cy)}" for cx, cy in cells))
    if body is not None:
        parts.append(f"body={int(body)}")
    return ";".join(parts)


def parse_fetch_parameters(params: dict[str, list[str]]
                           ) -> tuple[int | None, list[Cell], int | None]:
    """(tick, cells, body) from a fetch's parameters (name -> values); raise WireError."""
    try:
        tick = int(params["tick"][0]) if params.get("tick") else None
        body = int(params["body"][0]) if params.get("body") else None
        cells = []
        for value in params.get("cells") or []:
            for text in value.split("|"):
                if text:
                    cx, cy = text.split(",")
                    cells.append((int(cx), int(cy)))
    except (ValueError, IndexError):
        raise WireError(
            f"pose fetch parameters {params!r} are not tick=K;cells=x,y|..;body=I") from None
    if body is None and not cells:
        raise WireError("pose fetch names neither cells=... nor body=...")
    return tick, cells, body



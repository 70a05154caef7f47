"""Network namespaces and veth pairs for multi-host tests, always removed afterwards.

One test's "machines" are namespaces named `<prefix><name>` (the prefix is unique per test
run); each link is a veth pair between two of them with a /30 of 10.213.x.0 on it, so they can
reach each other and nothing else (no route leaves the test's namespaces). `close()` kills
whatever still runs in them, then deletes them (their veth ends go with them); it runs on
failure too (use it as a context manager or fixture). Needs root and `ip` (iproute2); without
them `unavailable()` says why and the tests skip.

Verified on the project's machines: `ip netns add`, veth pairs and `ip -n NS addr/link` work
as root; `tc ... netem` does not (the kernel lacks sch_netem), so a link is cut with
`ip link set DEV down` and restored with `up`.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import uuid
from dataclasses import dataclass


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed: {r.stderr.strip()}")
    return r


def unavailable() -> str | None:
    """Why namespaces cannot be made here, or None."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "network namespaces need iproute2 (`ip`)"
    probe = f"mqp{uuid.uuid4().hex[:8]}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass(frozen=True)
class Link:
    """A veth pair: device and address on each side."""

    a: str
    b: str
    dev_a: str
    dev_b: str
    addr_a: str
    addr_b: str


class Netns:
    """The namespaces and links of one test."""

    def __init__(self) -> None:
        self.prefix = f"mq{uuid.uuid4().hex[:6]}"
        self.spaces: list[str] = []
        self.links: list[Link] = []

    def __enter__(self) -> Netns:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def add(self, name: str) -> str:
        """A namespace with its loopback up; its full name."""
        ns = self.prefix + name
        _ip("netns", "add", ns)
        self.spaces.append(ns)
        _ip("-n", ns, "link", "set", "lo", "up")
        return ns

    def link(self, a: str, b: str) -> Link:
        """A veth pair between namespaces a and b with 10.213.<k>.1/30 (a) and .2/30 (b)."""
        k = len(self.links) + 1
        if k > 63:
            raise ValueError("at most 63 links per test")
        dev_a, dev_b = f"{self.prefix}a{k}", f"{self.prefix}b{k}"  # <= 15 characters
        _ip("link", "add", dev_a, "type", "veth", "peer", "name", dev_b)
        link = Link(a, b, dev_a, dev_b, f"10.213.{k}.1", f"10.213.{k}.2")
        self.links.append(link)
        for ns, dev, addr in ((a, dev_a, link.addr_a), (b, dev_b, link.addr_b)):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
        return link

    def set_up(self, link: Link, up: bool) -> None:
        """Cut (down) or restore (up) a link, from side a (the peer loses carrier too)."""
        _ip("-n", link.a, "link", "set", link.dev_a, "up" if up else "down")

    def exec(self, ns: str) -> list[str]:
        """The command prefix that runs a program inside `ns` (ip execs it: same pid)."""
        return ["ip", "netns", "exec", ns]

    def pids(self, ns: str) -> list[int]:
        r = _ip("netns", "pids", ns, check=False)
        return [int(p) for p in r.stdout.split()]

    def close(self) -> list[int]:
        """Kill what still runs inside, delete every namespace; the pids that were left."""
        left = []
        for ns in self.spaces:
            for pid in self.pids(ns):
                left.append(pid)
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for ns in self.spaces:
            _ip("netns", "del", ns, check=False)
        for link in self.links:  # normally gone with their namespace
            _ip("link", "del", link.dev_a, check=False)
        self.spaces, self.links = [], []
        return left

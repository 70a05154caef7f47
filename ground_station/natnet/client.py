"""NatNet client: Motive's frames over UDP, multicast or unicast. Node module (sockets).

- Multicast (Motive's default): frames arrive on the data port (1511) from group 239.255.42.99,
  joined on the `local` interface. A command socket still sends NAT_CONNECT to the server's
  command port (1510) to learn the NatNet version from NAT_SERVERINFO.
- Unicast: the command socket sends NAT_CONNECT, receives the server info and then the frames
  (the server streams to the address that connected), and sends NAT_KEEPALIVE every
  `keepalive_s` (Motive drops silent unicast clients).

Version: a frame does not say its NatNet version, and read with the wrong one a 3.x frame looks
corrupt. So no frame is parsed before the server info arrives (they are dropped and counted,
`frames_before_info`); NAT_CONNECT is repeated every 0.25 s. If no server info has come after
`info_timeout_s`, the client says so on `log` (what to check in Motive) and reads the frames by
their layout (`parse.detect_version`) until one comes.

Reconnect: after `SILENT_S` without a frame, a `natnet_fault` "silent" event (and "end" when
frames return), and NAT_CONNECT again every 0.25 s until a server info answers (a restarted
Motive forgets its unicast clients). `infos` counts the server infos and `info_changes` the ones
that differ from the previous (another version or clock: Motive restarted); the frame handler
reads both (`natnet.stream.FrameStream.accept`).

Every datagram is parsed by `parse.parse` with bounds checks; a bad one is dropped and counted
by reason (`truncated`, `corrupt`, `oversized`, `unknown_id`, ...) - never a crash. Frames go to
`on_frame(frame, t_arrival_ns)` on the receiving thread, with `time.perf_counter_ns()` taken
right after the receive (the start of the latency the bench measures); `rx_s`, read inside
`on_frame`, is the kernel's receive time of that datagram [s, time.time() clock] (Linux
SO_TIMESTAMPNS), which a stall of this process does not bunch up.
"""

from __future__ import annotations

import math
import socket
import struct
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable

from agent.errors import HardwareError
from ground_station.natnet import pack
from ground_station.natnet.parse import (
    NAT_DISCONNECT,
    FrameOfData,
    NatNetError,
    ServerInfo,
    Version,
    check_version,
    detect_version,
    is_frame,
    parse,
)
from ground_station.vehicles import MocapConfig, MocapTransport

RECV_BYTES = 65536
SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
"""Linux's SO_TIMESTAMPNS (the socket module does not name it): kernel receive timestamps"""
CONNECT_EVERY_S = 0.25
"""NAT_CONNECT period while waiting for a server info [s]"""
SILENT_S = 0.5
"""no frame for this long: a "silent" natnet_fault, and NAT_CONNECT again [s]"""
WARN_EVERY_S = 30.0
"""the no-server-info warning is repeated this rarely [s]"""


class NatNetClient:
    """Receives NatNet frames in a thread; `start`, then `stop`."""

    def __init__(self, cfg: MocapConfig, on_frame: Callable[[FrameOfData, int], None],
                 on_info: Callable[[ServerInfo], None] | None = None, *,
                 on_event: Callable[[str, dict], None] | None = None, log=None) -> None:
        """`on_event(kind, data)`: the client's Events ("natnet_fault" silent start/end);
        `log`: where its warnings go (stderr)."""
        self.cfg = cfg
        self.on_frame, self.on_info, self.on_event = on_frame, on_info, on_event
        self.log = log or sys.stderr
        self.version: Version | None = None
        """the NatNet version frames are read with: None until the server info arrives"""
        self.version_source = ""
        """"server info", or "frames" (read from their layout: no server info came)"""
        self.server_info: ServerInfo | None = None
        self.infos = 0
        """server infos accepted so far"""
        self.info_changes = 0
        """server infos that differed from the one before (Motive restarted, or changed)"""
        self.counts: Counter[str] = Counter()
        self.last_error = ""
        self.rx_s = 0.0
        """kernel receive time of the frame being delivered [s] (read in on_frame)"""
        self.info_event = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._cmd: socket.socket | None = None
        self._data: socket.socket | None = None
        self._t_start = 0.0
        self._last_frame_mono: float | None = None
        self._silent_since: float | None = None
        self._warned_at = -math.inf

    @property
    def multicast(self) -> bool:
        return self.cfg.transport is MocapTransport.MULTICAST

    def _server(self) -> tuple[str, int]:
        return self.cfg.server, self.cfg.command_port

    def start(self) -> None:
        c = self.cfg
        try:
            self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
            self._cmd.bind((c.local, 0))
            self._cmd.settimeout(0.2)
            socks = [self._cmd]
            if self.multicast:
                d = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
                d.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                d.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                d.bind((c.multicast_group, c.data_port))  # Linux: only this group's datagrams
                iface = "0.0.0.0" if c.local == "0.0.0.0" else c.local
                d.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                             socket.inet_aton(c.multicast_group) + socket.inet_aton(iface))
                d.settimeout(0.2)
                self._data = d
                socks.append(d)
        except OSError as exc:
            self.close_sockets()
            raise HardwareError(
                f"cannot open the NatNet sockets ({exc}): is another client bound to data port "
                f"{c.data_port}, and is {c.local} a local interface?") from None
        for sock in socks:
            _stamp(sock)
        self._t_start = time.monotonic()
        for sock in socks:
            t = threading.Thread(target=self._recv_loop, args=(sock,), daemon=True,
                                 name="natnet-recv")
            t.start()
            self._threads.append(t)
        t = threading.Thread(target=self._command_loop, daemon=True, name="natnet-cmd")
        t.start()
        self._threads.append(t)

    # ---- the command socket: connect, keep alive, reconnect ------------------------------------
    def _command_loop(self) -> None:
        """NAT_CONNECT until a server info arrives (again after a silence); unicast keep-alive;
        the silence events and the no-server-info warning."""
        next_connect = next_keepalive = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            self._watch_silence(now)
            asking = self.server_info is None or self._silent_since is not None
            try:
                if asking and now >= next_connect:
                    self._cmd.sendto(pack.connect_request(self.cfg.natnet_version),
                                     self._server())
                    self.counts["connect_sent"] += 1
                    next_connect = now + CONNECT_EVERY_S
                elif not asking and not self.multicast and now >= next_keepalive:
                    self._cmd.sendto(pack.keepalive_request(), self._server())
                    self.counts["keepalive_sent"] += 1
                    next_keepalive = now + self.cfg.keepalive_s
            except OSError:
                self.counts["send_errors"] += 1
            if self.server_info is None and now - self._t_start >= self.cfg.info_timeout_s:
                self._warn_no_info(now)
            self._stop.wait(0.05)

    def _watch_silence(self, now: float) -> None:
        last = self._last_frame_mono
        if last is None or self._silent_since is not None or now - last < SILENT_S:
            return
        self._silent_since = last
        self.counts["silences"] += 1
        print(f"natnet: no frame from Motive for {now - last:.1f} s: reconnecting (is Motive "
              "still streaming?)", file=self.log, flush=True)
        if self.on_event:
            self.on_event("natnet_fault", {"fault": "silent", "phase": "start", "count": 0,
                                           "silent_s": now - last})

    def _warn_no_info(self, now: float) -> None:
        if now - self._warned_at < WARN_EVERY_S:
            return
        self._warned_at = now
        c, n = self.cfg, self.counts["frames_before_info"]
        seen = (f"{n} frames arrived meanwhile, unread until their version is known"
                if n else "and no frames either")
        reading = (f"; reading the frames as NatNet {self.version[0]}.{self.version[1]}, "
                   "detected from their layout" if self.version else "")
        err = f" (last error: {self.last_error})" if self.last_error else ""
        print(f"natnet: no server info from Motive at {c.server}:{c.command_port} after "
              f"{now - self._t_start:.0f} s ({seen}){reading}{err}. Check in Motive's "
              "Streaming pane that streaming is on, its Local Interface is the network of this "
              f"computer and Transmission Type is {c.transport.value}; that {c.server} is "
              "Motive's address (--natnet-server) and UDP ports "
              f"{c.command_port} (command) and {c.data_port} (data) pass the firewalls",
              file=self.log, flush=True)

    # ---- receiving ------------------------------------------------------------------------------
    def _recv_loop(self, sock: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                data, rx_s = _receive(sock)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                self.counts["recv_errors"] += 1
                continue
            t_arrival = time.perf_counter_ns()
            self.counts["packets"] += 1
            if self.version is None and is_frame(data):
                self._early_frame(data)
                continue
            try:
                msg = parse(data, self.version or self.cfg.natnet_version)
            except NatNetError as exc:
                self.counts[f"dropped_{exc.reason}"] += 1
                self.counts["dropped"] += 1
                self.last_error = str(exc)
                continue
            if isinstance(msg, FrameOfData):
                self._frame(msg, t_arrival, rx_s)
            elif isinstance(msg, ServerInfo):
                self._info(msg)
            else:
                self.counts[f"message_{msg.id}"] += 1

    def _early_frame(self, data: bytes) -> None:
        """A frame before the server info: dropped and counted; after `info_timeout_s`, its
        layout may tell the version (then the next frames are read with it)."""
        self.counts["frames_before_info"] += 1
        self._last_frame_mono = time.monotonic()
        if time.monotonic() - self._t_start < self.cfg.info_timeout_s:
            return
        version = detect_version(data)
        if version is not None and self.version is None:
            self.version, self.version_source = version, "frames"
            print(f"natnet: no server info yet: reading the frames as NatNet "
                  f"{version[0]}.{version[1]}{'+' if version >= (4, 1) else '.x'}, detected "
                  "from their layout", file=self.log, flush=True)

    def _info(self, info: ServerInfo) -> None:
        self.counts["server_info"] += 1
        try:
            version = check_version(info.version)
        except NatNetError as exc:
            self.counts["dropped_unsupported_version"] += 1
            self.last_error = str(exc)
            return
        if self.server_info is not None and info != self.server_info:
            self.info_changes += 1
        self.version, self.version_source = version, "server info"
        self.server_info = info
        self.infos += 1
        self.info_event.set()
        if self.on_info:
            self.on_info(info)

    def _frame(self, frame: FrameOfData, t_arrival: int, rx_s: float) -> None:
        self.counts["frames"] += 1
        now = time.monotonic()
        self._last_frame_mono = now
        if self._silent_since is not None:
            silent_s, self._silent_since = now - self._silent_since, None
            if self.on_event:
                self.on_event("natnet_fault", {"fault": "silent", "phase": "end", "count": 0,
                                               "silent_s": silent_s})
        self.rx_s = rx_s
        self.on_frame(frame, t_arrival)

    def close_sockets(self) -> None:
        for sock in (self._cmd, self._data):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass

    def stop(self) -> None:
        self._stop.set()
        if self._cmd is not None and not self.multicast and self.server_info is not None:
            try:
                self._cmd.sendto(pack.packet(NAT_DISCONNECT, b"\0"),
                                 self._server())
            except OSError:
                pass
        for t in self._threads:
            t.join(1.0)
        self.close_sockets()


_ANCILLARY = socket.CMSG_SPACE(16)


def _stamp(sock: socket.socket) -> None:
    """Ask the kernel for receive timestamps (Linux); without them rx_s is time.time()."""
    if SO_TIMESTAMPNS is not None:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        except OSError:
            pass


def _receive(sock: socket.socket) -> tuple[bytes, float]:
    """One datagram and its receive time [s, time.time() clock]."""
    data, ancillary, _flags, _addr = sock.recvmsg(RECV_BYTES, _ANCILLARY)
    for level, kind, raw in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(raw) >= 16:
            sec, ns = struct.unpack_from("qq", raw)
            return data, sec + ns * 1e-9
    return data, time.time()

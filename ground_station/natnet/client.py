"""NatNet client: Motive's frames over UDP, multicast or unicast. Node module (sockets).

- Multicast (Motive's default): frames arrive on the data port (1511) from group 239.255.42.99,
  joined on the `local` interface. A command socket still sends NAT_CONNECT to the server's
  command port (1510) to learn the NatNet version from NAT_SERVERINFO; until it answers, the
  configured version is assumed.
- Unicast: the command socket sends NAT_CONNECT, receives the server info and then the frames
  (the server streams to the address that connected), and sends NAT_KEEPALIVE every
  `keepalive_s` (Motive drops silent unicast clients); NAT_CONNECT is repeated until the server
  answers.

Every datagram is parsed by `parse.parse` with bounds checks; a bad one is dropped and counted
by reason (`truncated`, `corrupt`, `oversized`, `unknown_id`, ...) - never a crash. Frames go to
`on_frame(frame, t_arrival_ns)` on the receiving thread, with `time.perf_counter_ns()` taken
right after `recvfrom` (the start of the latency the bench measures).
"""

from __future__ import annotations

import socket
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
    check_version,
    parse,
)
from ground_station.vehicles import MocapConfig, MocapTransport

RECV_BYTES = 65536
RESTART_GAP = 1000
"""a frame number this far below the last one means Motive restarted, not a late datagram"""


class NatNetClient:
    """Receives NatNet frames in a thread; `start`, then `stop`."""

    def __init__(self, cfg: MocapConfig, on_frame: Callable[[FrameOfData, int], None],
                 on_info: Callable[[ServerInfo], None] | None = None) -> None:
        self.cfg = cfg
        self.on_frame, self.on_info = on_frame, on_info
        self.version = cfg.natnet_version
        self.server_info: ServerInfo | None = None
        self.counts: Counter[str] = Counter()
        self.last_frame: int | None = None
        self.last_error = ""
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._cmd: socket.socket | None = None
        self._data: socket.socket | None = None
        self.info_event = threading.Event()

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
            t = threading.Thread(target=self._recv_loop, args=(sock,), daemon=True,
                                 name="natnet-recv")
            t.start()
            self._threads.append(t)
        t = threading.Thread(target=self._command_loop, daemon=True, name="natnet-cmd")
        t.start()
        self._threads.append(t)

    def _command_loop(self) -> None:
        """NAT_CONNECT until the server info arrives; unicast: keep-alive forever."""
        while not self._stop.is_set():
            try:
                if self.server_info is None:
                    self._cmd.sendto(pack.connect_request(self.version), self._server())
                    self.counts["connect_sent"] += 1
                elif not self.multicast:
                    self._cmd.sendto(pack.keepalive_request(), self._server())
                    self.counts["keepalive_sent"] += 1
                else:
                    return  # multicast: nothing more to say
            except OSError:
                self.counts["send_errors"] += 1
            self._stop.wait(0.25 if self.server_info is None else self.cfg.keepalive_s)

    def _recv_loop(self, sock: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                data, _addr = sock.recvfrom(RECV_BYTES)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                self.counts["recv_errors"] += 1
                continue
            t_arrival = time.perf_counter_ns()
            self.counts["packets"] += 1
            try:
                msg = parse(data, self.version)
            except NatNetError as exc:
                self.counts[f"dropped_{exc.reason}"] += 1
                self.counts["dropped"] += 1
                self.last_error = str(exc)
                continue
            if isinstance(msg, FrameOfData):
                self._frame(msg, t_arrival)
            elif isinstance(msg, ServerInfo):
                self._info(msg)
            else:
                self.counts[f"message_{msg.id}"] += 1

    def _info(self, info: ServerInfo) -> None:
        self.counts["server_info"] += 1
        try:
            self.version = check_version(info.version)
        except NatNetError as exc:
            self.counts["dropped_unsupported_version"] += 1
            self.last_error = str(exc)
            return
        self.server_info = info
        self.info_event.set()
        if self.on_info:
            self.on_info(info)

    def _frame(self, frame: FrameOfData, t_arrival: int) -> None:
        self.counts["frames"] += 1
        if self.last_frame is not None:
            gap = frame.frame - self.last_frame
            if gap < -RESTART_GAP:  # Motive restarted streaming: numbering starts afresh
                self.counts["frame_restarts"] += 1
            elif gap <= 0:
                self.counts["frames_out_of_order"] += 1
                return
            else:
                self.counts["frames_missed"] += gap - 1
        self.last_frame = frame.frame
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

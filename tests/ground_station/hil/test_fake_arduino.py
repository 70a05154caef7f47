"""`mosquito fake-arduino` over a real pty, driven by the ground station's SerialLink."""

from __future__ import annotations

import json
import threading
import time

from ground_station import framing
from ground_station.framing import FrameType, StatusFlag
from ground_station.hil.fake_arduino import FakeArduino, PtyPort
from ground_station.serial_link import SerialLink
from tests.support import wait_for


class Lines:
    """JSON lines of a child's stdout, collected by a thread."""

    def __init__(self, proc):
        self.items: list[dict] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc):
        for line in proc.stdout:
            self.items.append(json.loads(line))

    def first(self, pred, what, timeout=20.0):
        return wait_for(lambda: next((x for x in self.items if pred(x)), None), timeout, what)


def test_fake_arduino_process_over_a_pty(procs):
    p = procs.start(["agent.cli", "fake-arduino", "--port", "pty", "--print"], text=True)
    out = Lines(p)
    port = out.first(lambda x: x.get("event") == "listening", "the listening line")["port"]
    assert port.startswith("/dev/pts/")
    statuses: list[framing.Frame] = []
    link = SerialLink(port, vid=3, on_status=lambda vid, f, now: statuses.append(f))
    try:
        ready = link.open(ready_timeout_s=10)
        assert StatusFlag.READY in ready.flags and StatusFlag.FAILSAFE in ready.flags
        link.config([1100, 1500, 1500, 1500])
        link.arm(True)
        sent = []
        for k in range(10):
            values = [1200 + k, 1500, 1600 - k, 1400]
            sent.append((link.channels(values)[0], values))
            time.sleep(0.02)
        # a frame whose CRC is wrong is dropped and counted, not acknowledged
        bad = bytearray(framing.encode_channels(200, [1900, 1900, 1900, 1900]))
        bad[-2] ^= 0xFF
        link.port.write(bytes(bad))
        seq, _, _ = link.channels([1234, 1500, 1500, 1500])
        wait_for(lambda: any(f.seq == seq for f in statuses), 10, "the last ack")
        # armed and following (a stall of the test > 100 ms may show a failsafe in between)
        assert any(StatusFlag.ARMED in f.flags and StatusFlag.FAILSAFE not in f.flags
                   for f in statuses)
        assert next(f for f in statuses if f.seq == seq).arduino_drops == 1
        assert link.counts.acked >= 12 and link.counts.rtt_ms_max > 0
        # silence: the 100 ms failsafe, announced by an unsolicited status and a JSON event
        out.first(lambda x: x.get("event") == "failsafe" and x["on"], "the failsafe event")
        wait_for(lambda: StatusFlag.FAILSAFE in link.flags, 10, "a FAILSAFE status")
    finally:
        link.close()
    frames = [x for x in out.items if "seq" in x]
    assert all(set(x) == {"seq", "type", "channels", "mono"} for x in frames)
    assert [x["mono"] for x in frames] == sorted(x["mono"] for x in frames)
    by_seq = {x["seq"]: {k: v for k, v in x.items() if k != "mono"} for x in frames}
    for s, values in sent:
        assert by_seq[s] == {"seq": s, "type": FrameType.CHANNELS, "channels": values}
    assert 200 not in by_seq
    assert {"seq": by_seq[seq]["seq"], "type": 1, "channels": [1234, 1500, 1500, 1500]} == \
        by_seq[seq]
    assert any(x["type"] == FrameType.CONFIG and x["channels"] == [1100, 1500, 1500, 1500]
               for x in frames)


def test_ppm_double_buffer_and_failsafe_in_process():
    """The emulation's rules, frame by frame: swap at the boundary, failsafe after 100 ms."""
    port = PtyPort()
    ppm = []
    board = FakeArduino(port, channels=4, on_ppm=lambda ch, fs, armed: ppm.append((ch, fs)))
    t = 100.0
    board.handle(framing.Frame(FrameType.CHANNELS, 1, (1300, 1500, 1500, 1500)), t)
    assert board.frame_boundary(t) == ([1000, 1500, 1500, 1500], True)  # disarmed
    board.handle(framing.Frame(FrameType.ARM, 2, (1,)), t)
    assert board.frame_boundary(t + 0.01) == ([1300, 1500, 1500, 1500], False)
    board.handle(framing.Frame(FrameType.CHANNELS, 3, (1400, 1500, 1500, 1500)), t + 0.02)
    # the new values wait in the pending buffer until the next boundary
    assert board.s.active == [1300, 1500, 1500, 1500]
    assert board.frame_boundary(t + 0.03) == ([1400, 1500, 1500, 1500], False)
    assert board.frame_boundary(t + 0.02 + 0.099)[1] is False
    assert board.frame_boundary(t + 0.02 + 0.1001) == ([1000, 1500, 1500, 1500], True)
    board.handle(framing.Frame(FrameType.CHANNELS, 4, (5000, 100, 1500, 1500)), t + 0.2)
    assert board.frame_boundary(t + 0.21) == ([2200, 800, 1500, 1500], False)  # clamped
    port.close()


def _fault(kind: str, index: int = 0):
    from agent.faults import Fault

    return Fault(index=index, kind=kind, start=0, end=1, vehicles=(0,))


class Host:
    """A bare host end on a serial path (serial_for_url), frames out, status frames in."""

    def __init__(self, path: str):
        import serial

        self.port = serial.serial_for_url(path, baudrate=115200, timeout=0.02)
        self.decoder = framing.Decoder(types=frozenset({int(FrameType.STATUS)}))
        self.statuses: list[framing.Frame] = []
        self.seq = 0

    def send(self, ftype: int, words) -> None:
        self.seq = self.seq % 255 + 1
        self.port.write(framing.encode(ftype, self.seq, tuple(words)))

    def poll(self) -> list[framing.Frame]:
        self.statuses += self.decoder.feed(self.port.read(256))
        return self.statuses

    def fly(self, board) -> None:
        """READY, configure, arm, stream channels until the board follows."""
        def ready():
            self.send(FrameType.ARM, [0])  # a ping: opening flushed the boot status
            return any(StatusFlag.READY in f.flags for f in self.poll())
        wait_for(ready, 10, "READY")
        self.send(FrameType.CONFIG, [1100, 1500, 1500, 1500])
        self.send(FrameType.ARM, [1])

        def following():
            self.send(FrameType.CHANNELS, [1300, 1500, 1500, 1500])
            self.poll()
            return board.s.armed and board.s.failsafe[0] == 1100 and not board.s.in_failsafe
        wait_for(following, 10, "the board armed, configured and following")


def test_unplug_replug_and_reset_behind_one_stable_path(tmp_path):
    """serial_unplug closes the pty and removes the path; the replug is a new pty behind the
    same path and a boot; arduino_reset reboots: READY with sequence 0, disarmed, the
    firmware's failsafe values."""
    import os

    import serial

    from ground_station.hil.fake_arduino import DEFAULT_FAILSAFE

    link = str(tmp_path / "arduino0")
    said, ppm, failsafe = [], [], []
    board = FakeArduino(PtyPort(link), channels=4, reopen=lambda: PtyPort(link),
                        emit=said.append, boot_s=0.05,
                        on_ppm=lambda ch, fs, armed: ppm.append((ch, fs)),
                        on_failsafe=failsafe.append)
    threading.Thread(target=board.run, daemon=True).start()
    hosts = []
    try:
        hosts.append(Host(link))
        hosts[0].fly(board)
        board.fault(_fault("serial_unplug"), "start")
        wait_for(lambda: not os.path.lexists(link), 10, "the device gone")
        wait_for(lambda: failsafe and failsafe[-1] is True, 10, "the board off")
        n_ppm = len(ppm)

        def dead():
            try:
                hosts[0].send(FrameType.CHANNELS, [1300, 1500, 1500, 1500])
                hosts[0].poll()
            except (serial.SerialException, OSError):
                return True
        wait_for(dead, 10, "the host's port failing")
        assert len(ppm) == n_ppm  # unpowered: no PPM
        board.fault(_fault("serial_unplug"), "end")
        wait_for(lambda: os.path.lexists(link), 10, "the device back")
        wait_for(lambda: board.boots == 1, 10, "the boot")
        hosts.append(Host(link))  # the same path as before: the station reopens what it knows
        host = hosts[-1]  # (opening flushes the boot status, as with a real Nano: ping)
        host.send(FrameType.ARM, [0])
        wait_for(lambda: host.poll(), 10, "a status")
        boot = host.statuses[0]
        assert boot.seq == host.seq and StatusFlag.READY in boot.flags
        assert StatusFlag.ARMED not in boot.flags and StatusFlag.FAILSAFE in boot.flags
        assert board.s.failsafe == list(DEFAULT_FAILSAFE[:4])
        host.fly(board)
        assert len(ppm) > n_ppm  # the PPM runs again
        # a reset: state back to the firmware's, READY again with sequence 0
        host.statuses.clear()
        board.fault(_fault("arduino_reset", 1), "start")
        wait_for(lambda: board.boots == 2, 10, "the reboot")
        wait_for(lambda: any(f.seq == 0 for f in host.poll()), 10, "the boot status")
        boot = next(f for f in host.statuses if f.seq == 0)
        assert StatusFlag.READY in boot.flags and StatusFlag.ARMED not in boot.flags
        assert board.s.failsafe == list(DEFAULT_FAILSAFE[:4]) and not board.s.armed
        wait_for(lambda: ppm[-1] == (list(DEFAULT_FAILSAFE[:4]), True), 10,
                 "the firmware's failsafe values on the PPM")
    finally:
        board.stop()
        for h in hosts:
            h.port.close()
        board.port.close()
    kinds = [(x.get("event"), x.get("fault"), x.get("phase")) for x in said]
    assert kinds == [("fault", "serial_unplug", "start"), ("fault", "serial_unplug", "end"),
                     ("booted", None, None), ("fault", "arduino_reset", "start"),
                     ("booted", None, None)]
    assert said[1]["port"] == link and failsafe.count(True) >= 2
    assert not os.path.lexists(link)  # closed: the path goes with the board

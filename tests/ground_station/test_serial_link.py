"""The serial link: a port that does not answer is refused with a clear message; writes never
wait on the port; an unplugged port is reopened and restored, and an Arduino reset is seen and
undone. Real ptys and the firmware's emulation (`hil.fake_arduino`) on the other end."""

from __future__ import annotations

import threading
import time

import pytest

from agent.errors import HardwareError
from ground_station import framing
from ground_station.framing import FrameType, StatusFlag
from ground_station.hil.fake_arduino import FakeArduino, PtyPort
from ground_station.serial_link import LinkBusy, LinkDown, SerialLink
from tests.support import wait_for

FAILSAFE = (1100, 1500, 1500, 1500)


def test_serial_link_without_an_arduino_times_out():
    # loop:// echoes our own frames back: no status frame, so no READY
    link = SerialLink("loop://", vid=7)
    with pytest.raises(HardwareError, match="no READY status from the Arduino on 'loop://'"):
        link.open(ready_timeout_s=0.3)
    with pytest.raises(HardwareError, match="cannot open serial port"):
        SerialLink("/dev/does-not-exist", vid=1).open(0.1)


class Board:
    """A fake Arduino on a pty (behind `link`, a stable path), run by a thread."""

    def __init__(self, link: str | None = None):
        self.port = PtyPort(link)
        self.frames: list[framing.Frame] = []
        self.board = FakeArduino(self.port, on_frame=self.frames.append)
        self.thread = threading.Thread(target=self.board.run, daemon=True)
        self.thread.start()

    def unplug(self):
        self.board.stop()
        self.thread.join(2)
        self.port.close()

    def got(self, ftype, words=None) -> bool:
        return any(f.type == ftype and (words is None or tuple(f.words) == tuple(words))
                   for f in list(self.frames))


def test_a_port_nobody_reads_never_blocks_and_frames_stay_whole():
    board = Board()
    link = SerialLink(board.port.name, vid=2)
    link.open(ready_timeout_s=10)
    board.board.stop()  # the Arduino stops reading; its pty stays open: the buffer fills
    board.thread.join(2)
    sent, slowest = [], 0.0
    try:
        for k in range(200_000):
            t = time.monotonic()
            try:
                sent.append(link.channels([1000 + k % 1000, 1500, 1500, 1500])[0])
                busy = False
            except LinkBusy:
                busy = True
            slowest = max(slowest, time.monotonic() - t)
            if busy:
                break
        assert busy, "the pty buffer never filled"
        # the old link waited 0.5 s (write_timeout) in every write to a stuck port; this bound
        # leaves room for the machine's stalls (20-150 ms)
        assert slowest < 0.4, slowest
        assert link.counts.busy == 1 and link.up
        # the Arduino reads again: a frame a full buffer cut short is finished first
        dec = framing.Decoder()
        got = []
        while data := board.port.read(0.05):
            got += dec.feed(data)
        seq, _, _ = link.channels([1234, 1500, 1500, 1500])
        while data := board.port.read(0.2):
            got += dec.feed(data)
    finally:
        link.close()
        board.port.close()
    assert dec.counts.crc_errors == 0 and dec.counts.length_errors == 0
    assert [f.seq for f in got] == [s for s in sent + [seq]]  # every frame written, whole
    assert 0 not in {f.seq for f in got}  # the host's sequence skips 0 (the boot status's)


def test_unplugged_and_plugged_back_the_link_restores_failsafe_and_arming(tmp_path):
    path = str(tmp_path / "arduino3")  # a stable name, as /dev/serial/by-id/... is
    board = Board(path)
    faults: list[tuple[str, dict]] = []
    link = SerialLink(path, vid=3, on_fault=lambda vid, f, d: faults.append((f, d)),
                      retry_s=0.05)
    try:
        link.open(ready_timeout_s=10)
        link.config(FAILSAFE)
        link.arm(True)
        wait_for(lambda: StatusFlag.ARMED in link.flags, 10, "armed")
        board.unplug()  # the pty closes, its path goes away
        wait_for(lambda: faults, 10, "the unplugged fault")
        assert faults[0][0] == "unplugged" and "read failed" in faults[0][1]["error"]
        assert not link.up
        t = time.monotonic()
        with pytest.raises(LinkDown):
            link.channels([1500] * 4)
        assert time.monotonic() - t < 0.4  # down: refused at once, nothing waits
        board = Board(path)  # plugged back: a new pty behind the same path, a fresh board
        wait_for(lambda: len(faults) >= 2, 20, "the replugged fault")
        assert faults[1] == ("replugged", {"url": path, "rearmed": True})
        wait_for(lambda: board.got(FrameType.CONFIG, FAILSAFE) and board.got(FrameType.ARM, (1,)),
                 10, "the failsafe values and the arming restored")
        wait_for(lambda: StatusFlag.ARMED in link.flags, 10, "armed again")
        seq, _, _ = link.channels([1300, 1500, 1500, 1500])
        wait_for(lambda: any(f.seq == seq for f in board.frames), 10, "frames flow again")
    finally:
        link.close()
        board.unplug()
    assert link.counts.unplugged == 1 and link.counts.replugged == 1


def test_an_arduino_reset_is_seen_and_undone():
    board = Board()
    faults: list[tuple[str, dict]] = []
    link = SerialLink(board.port.name, vid=4, on_fault=lambda vid, f, d: faults.append((f, d)))
    try:
        link.open(ready_timeout_s=10)
        link.config(FAILSAFE)
        link.arm(True)
        wait_for(lambda: StatusFlag.ARMED in link.flags, 10, "armed")
        # the firmware's boot status (it echoes sequence 0, which the host never sends)
        board.frames.clear()
        board.port.write(framing.encode_status(0, StatusFlag.READY | StatusFlag.FAILSAFE, 0))
        wait_for(lambda: faults, 10, "the reset")
        assert faults[0][0] == "arduino_reset" and faults[0][1]["rearmed"] is True
        wait_for(lambda: board.got(FrameType.CONFIG, FAILSAFE) and board.got(FrameType.ARM, (1,)),
                 10, "the failsafe values and the arming restored")
        # a reset whose boot status was lost: ARMED clears while the host has it armed
        wait_for(lambda: StatusFlag.ARMED in link.flags, 10, "armed again")
        seq, _, _ = link.channels([1500] * 4)  # its acknowledgement follows the ARMED status
        wait_for(lambda: link.last_status.seq == seq, 10, "the acknowledgement")
        board.board.handle(framing.Frame(FrameType.ARM, 77, (0,)), time.monotonic())
        wait_for(lambda: len(faults) >= 2, 10, "the second reset")
        assert faults[1][0] == "arduino_reset"
        wait_for(lambda: StatusFlag.ARMED in link.flags, 10, "re-armed")
    finally:
        link.close()
        board.unplug()
    assert link.counts.resets == 2


def test_an_injected_unplug_holds_the_port_closed_for_its_window():
    board = Board()
    faults: list[tuple[str, float]] = []
    link = SerialLink(board.port.name, vid=5, retry_s=0.05,
                      on_fault=lambda vid, f, d: faults.append((f, time.monotonic())))
    try:
        link.open(ready_timeout_s=10)
        t = time.monotonic()
        link.unplug(0.5)
        wait_for(lambda: len(faults) >= 2, 20, "unplugged, then replugged")
    finally:
        link.close()
        board.unplug()
    assert [f for f, _ in faults] == ["unplugged", "replugged"]
    assert faults[1][1] - t >= 0.5  # not reopened before the window ends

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
    assert all(set(x) == {"seq", "type", "channels"} for x in frames)
    by_seq = {x["seq"]: x for x in frames}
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

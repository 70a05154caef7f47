"""The Arduino firmware, built with avr-gcc and run in simavr with its UART on a pty.

The host side is the project's own: `ground_station.framing` frames written through pyserial
(`serial.serial_for_url` on the pty). The harness (firmware/sim/harness.c) reports every edge of
the PPM pin with the simulated cycle counter (16 MHz: 16 cycles per us); the test rebuilds the
PPM frames from those edges and checks them against what was commanded: pulse widths within
1 us, the 22.5 ms frame, the failsafe values once no valid frame has arrived for 100 ms, and
that frames with a bad CRC change nothing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import serial

from ground_station import framing
from ground_station.framing import FrameType, StatusFlag
from tests.support import ROOT, wait_for

FIRMWARE = ROOT / "ground_station" / "firmware"
CYCLES_PER_US = 16
INSTALL = ("install the AVR toolchain and simulator: sudo ground_station/firmware/"
           "install-toolchain.sh (Debian packages gcc-avr avr-libc simavr libsimavr-dev "
           "libsimavrparts1 libelf-dev pkg-config)")


def _missing_toolchain() -> str | None:
    for tool in ("avr-gcc", "avr-objcopy", "make", "gcc", "pkg-config"):
        if shutil.which(tool) is None:
            return f"{tool} not found"
    if subprocess.run(["pkg-config", "--exists", "simavr"]).returncode != 0:
        return "simavr development files (pkg-config simavr) not found"
    return None


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> dict[str, Path]:
    why = _missing_toolchain()
    if why:
        pytest.skip(f"{why}: {INSTALL}")
    out = tmp_path_factory.mktemp("firmware")
    elves = {}
    for polarity in ("normal", "inverted"):
        d = out / polarity
        subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={d}", f"POLARITY={polarity}"],
                       check=True, capture_output=True)
        elves[polarity] = d / "ppm.elf"
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", "simavr"], check=True,
                           capture_output=True, text=True).stdout.split()
    harness = out / "harness"
    subprocess.run(["gcc", "-O2", str(FIRMWARE / "sim" / "harness.c"), *flags, "-lelf",
                    "-lutil", "-o", str(harness)], check=True, capture_output=True)
    elves["harness"] = harness
    return elves


class Harness:
    """The simulator process and the events it prints."""

    def __init__(self, procs, build, polarity="normal", seconds=20.0):
        self.p = procs.start([str(build["harness"]), str(build[polarity]), "--seconds",
                              str(seconds)], python_module=False, text=True)
        self.lines: list[str] = []
        self.done = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        line = wait_for(lambda: next((x for x in self.lines if x.startswith("PTY ")), None),
                        20, "the harness's PTY line")
        self.pty = line.split()[1]

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line.strip())
        self.done.set()

    def stop(self):
        self.p.send_signal(2)
        assert self.done.wait(20), "harness did not stop"

    def edges(self) -> list[tuple[int, int]]:
        return [(int(c), int(v)) for k, c, v in (x.split() for x in self.lines
                                                  if x.startswith("E "))]

    def rx(self) -> list[tuple[int, int]]:
        return [(int(c), int(b, 16)) for k, c, b in (x.split() for x in self.lines
                                                      if x.startswith("R "))]


class Host:
    """The ground station's side of the pty: frames out, status frames in."""

    def __init__(self, pty: str):
        self.port = serial.serial_for_url(pty, baudrate=115200, timeout=0.02)
        self.status: list[framing.Frame] = []
        self.seq = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        dec = framing.Decoder()
        while not self._stop.is_set():
            self.status += [f for f in dec.feed(self.port.read(64)) if f.type == FrameType.STATUS]

    def send(self, raw: bytes):
        self.port.write(raw)
        self.port.flush()

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) % 256
        return self.seq

    def close(self):
        self._stop.set()
        self._t.join(2)
        self.port.close()


@dataclass
class PpmFrame:
    start: int
    """cycle of the first leading edge"""
    decided: int
    """cycle at which the firmware chose this frame's values (start of the preceding sync)"""
    channels: list[float]
    """[us]: spacing of successive leading edges"""
    pulses: list[float]
    """[us]"""
    period: float | None = None
    """[us] to the next frame's first leading edge"""


def ppm_frames(edges, active=1, n=8) -> list[PpmFrame]:
    lead = [c for c, v in edges if v == active]
    trail = [c for c, v in edges if v != active]
    frames, k = [], 0
    while k + n < len(lead):
        t = [x for x in trail if x > lead[k]]
        sync_before = max((x for x in trail if x < lead[k]), default=None)
        gap_before = (lead[k] - sync_before) / CYCLES_PER_US if sync_before else 0.0
        if sync_before is None or gap_before < 3000:  # not a frame start
            k += 1
            continue
        group = lead[k:k + n + 1]
        chans = [(b - a) / CYCLES_PER_US for a, b in zip(group, group[1:], strict=False)]
        pulses = [(tr - ld) / CYCLES_PER_US for ld, tr in zip(group, t[:n + 1], strict=False)]
        frames.append(PpmFrame(lead[k], sync_before, chans, pulses))
        k += n + 1
    for a, b in zip(frames, frames[1:], strict=False):
        a.period = (b.start - a.start) / CYCLES_PER_US
    return frames


#: one byte on the wire at 115200 baud, 8N1 (10 bits) [cycles]
BYTE_CYCLES = 10 * 1_000_000 * CYCLES_PER_US // 115200


def completed_frames(rx) -> list[tuple[int, framing.Frame]]:
    """(cycle of the last byte, frame) for every valid frame in what the UART received."""
    return [(lo, f) for lo, _, f in completed_frames_between(rx)]


def completed_frames_between(rx) -> list[tuple[int, int, framing.Frame]]:
    """(earliest, latest cycle at which the firmware can have its last byte, frame) for every
    valid frame the harness handed to the UART. The harness logs a byte when it enters simavr's
    input FIFO; after a burst (the host or the harness stalled, then several frames came at
    once) the UART delivers it one byte time after the one before, up to BYTE_CYCLES later per
    byte queued: the latest bound."""
    dec, out, wire = framing.Decoder(), [], -BYTE_CYCLES
    for cycle, b in rx:
        wire = max(cycle, wire + BYTE_CYCLES)
        out += [(cycle, wire, f) for f in dec.feed(bytes([b]))]
    return out


def _expected_at(events, decided) -> tuple[str, float] | None:
    """What a PPM frame decided at `decided` must carry given the frames completed before it
    ("A": the last channels, "FS": failsafe) and the silence [ms], or None where it cannot be
    said: before arming or within 2 frames of it, a frame completed within 1 ms of the
    decision, or silence within 2 ms of the 100 ms edge."""
    before = [(c, f) for c, f in events if c < decided]
    arms = [c for c, f in before if f.type == FrameType.ARM and f.words[0]]
    if not arms or decided - arms[-1] < 2 * 16000:
        return None
    chans = [(c, f) for c, f in before if f.type == FrameType.CHANNELS]
    silence_ms = (decided - max(arms[-1], chans[-1][0])) / (1000 * CYCLES_PER_US)
    if decided - chans[-1][0] < 16000 or 98.0 <= silence_ms <= 102.0:
        return None
    return ("FS" if silence_ms > 100.0 else "A"), silence_ms


def wait_status(host, pred, what, timeout=10.0):
    return wait_for(lambda: next((s for s in reversed(host.status) if pred(s)), None), timeout,
                    what)


FS = [1100, 1501, 1502, 1503, 1504, 1505, 1506, 1507]
A = [1234, 1600, 1400, 1777, 1000, 2000, 1500, 1313]
B = [1900, 1100, 1900, 1100, 1900, 1100, 1900, 1100]


def test_ppm_failsafe_and_crc_in_simavr(procs, build):
    sim = Harness(procs, build)
    host = Host(sim.pty)
    bad_seqs = set()
    try:
        # opening the port loses the boot READY (pyserial flushes input): ping with a disarm
        deadline = time.monotonic() + 10
        while not host.status and time.monotonic() < deadline:
            host.send(framing.encode_arm(host.next_seq(), False))
            time.sleep(0.05)
        ready = wait_status(host, lambda s: StatusFlag.READY in s.flags, "a READY status")
        assert StatusFlag.FAILSAFE in ready.flags and StatusFlag.ARMED not in ready.flags
        host.send(framing.encode_config(host.next_seq(), FS))
        host.send(framing.encode_channels(host.next_seq(), A))
        arm_seq = host.next_seq()
        host.send(framing.encode_arm(arm_seq, True))
        wait_status(host, lambda s: s.seq == arm_seq and StatusFlag.ARMED in s.flags, "armed")
        for k in range(30):  # 0.6 s of valid frames, every other one followed by a bad CRC
            host.send(framing.encode_channels(host.next_seq(), A))
            if k % 2:
                seq = host.next_seq()
                bad = bytearray(framing.encode_channels(seq, B))
                bad[-1] ^= 0x40
                bad_seqs.add(seq)
                host.send(bytes(bad))
            time.sleep(0.02)
        last_seq = host.next_seq()
        host.send(framing.encode_channels(last_seq, A))  # the last valid frame, then silence
        wait_status(host, lambda s: s.seq == last_seq and StatusFlag.FAILSAFE in s.flags,
                    "the unsolicited failsafe status after 100 ms of silence", timeout=10)
        time.sleep(0.15)
    finally:
        host.close()
        sim.stop()

    frames = ppm_frames(sim.edges())
    between = completed_frames_between(sim.rx())
    events = [(lo, f) for lo, _, f in between]
    latest = [(hi, f) for _, hi, f in between]
    assert sum(1 for _, f in events if f.seq in bad_seqs) == 0, "a bad frame passed the CRC"
    assert not {s.seq for s in host.status} & bad_seqs, "a bad frame was acknowledged"
    assert host.status[-1].arduino_drops == len(bad_seqs) == 15

    checked = {"A": 0, "FS": 0}
    for fr in frames[:-1]:
        assert abs(fr.period - 22500.0) <= 1.0, fr
        assert all(abs(p - 300.0) <= 1.0 for p in fr.pulses), fr
        assert all(abs(c - b) > 50 for c, b in zip(fr.channels, B, strict=True)), \
            f"bad-CRC values reached the PPM output: {fr}"
        # the firmware had each frame's last byte between the two bounds: say what the frame
        # must carry only where both give the same answer
        early, late = _expected_at(events, fr.decided), _expected_at(latest, fr.decided)
        if early is None or late is None or early[0] != late[0]:
            continue
        key, silence_ms = early
        expected = FS if key == "FS" else A  # every channels frame sent carries A
        assert all(abs(c - e) <= 1.0 for c, e in zip(fr.channels, expected, strict=True)), (
            f"{key} expected after {silence_ms:.1f} ms of silence, got {fr.channels}")
        checked[key] += 1
    # 0.6 s of valid frames is ~26 PPM frames; 0.25 s of silence is at least 4 failsafe frames
    assert checked["A"] >= 15 and checked["FS"] >= 4, checked


def test_inverted_polarity(procs, build):
    sim = Harness(procs, build, polarity="inverted", seconds=0.1)
    assert sim.done.wait(30)
    edges = sim.edges()
    frames = ppm_frames(edges, active=0)
    assert edges[-1][1] == 1  # idle high between pulses
    assert len(frames) >= 2
    for fr in frames[:-1]:  # disarmed at boot: the default failsafe, throttle low
        assert all(abs(c - e) <= 1.0 for c, e in
                   zip(fr.channels, [1000] + [1500] * 7, strict=True)), fr
        assert all(abs(p - 300.0) <= 1.0 for p in fr.pulses)
        assert abs(fr.period - 22500.0) <= 1.0


def test_check_links_against_the_simulated_firmware(procs, build, tmp_path):
    """`mosquito ground-station --check-links`, the bench check of docs/hardware.md, passes
    against the real firmware: READY, armed, following, then its own failsafe once silent."""
    sim = Harness(procs, build)
    vehicles = tmp_path / "one.toml"
    vehicles.write_text(f'[[vehicle]]\nid = 0\nrigid_body = 1\nserial = "{sim.pty}"\n')
    p = procs.start(["agent.cli", "ground-station", "--vehicles", str(vehicles), "--swarm",
                     "check", "--check-links"], text=True)
    out, err = p.communicate(timeout=60)
    sim.stop()
    res = json.loads(out.strip().splitlines()[-1])
    assert res["armed"] and res["following"] and res["failsafe"], res
    # 100 ms of silence, then up to one 22.5 ms PPM frame until the sync gap, then the status
    # (on a loaded machine simavr runs behind the wall clock: a late bound only)
    assert 95.0 <= res["failsafe_after_ms"] <= 600.0, res
    assert p.returncode == (0 if res["failsafe_after_ms"] < 300 else 1), out + err

"""The frame stream's accounting, frame by frame: lost frames, bursts, late datagrams, Motive
restarts, and the ticks and times it puts on the wire (monotonic across a restart)."""

from __future__ import annotations

import pytest

from ground_station.natnet.stream import BURST_MIN, LOST_EVERY_S, FrameStream

RATE = 100.0


def feed(stream, frames, rx0=1000.0, mono0=50.0, spacing=None, **kw):
    """Feed (frame number, Motive timestamp) pairs received one period apart (or `spacing`)."""
    out, faults = [], []
    for k, (n, ts) in enumerate(frames):
        dt = (1 / RATE) if spacing is None else spacing
        acc, f = stream.accept(n, ts, rx0 + k * dt, mono0 + k * dt, **kw)
        out.append(acc)
        faults += f
    return out, faults


def test_a_clean_stream_is_delivered_as_motive_numbers_it():
    s = FrameStream()
    got, faults = feed(s, [(500 + k, 7.0 + k / RATE) for k in range(20)])
    assert [a.tick for a in got] == list(range(500, 520))  # ticks are Motive's frame numbers
    assert got[0].t == 0.0 and got[-1].t == pytest.approx(19 / RATE)  # t since the first frame
    assert faults == [] and s.counts["frames_missed"] == 0
    assert s.period == pytest.approx(1 / RATE)


def test_lost_frames_are_counted_and_merged_into_one_event_per_second():
    s = FrameStream()
    frames = [(k, k / RATE) for k in range(1, 201) if not 50 <= k < 60 and k not in (120, 130)]
    got, faults = feed(s, frames)
    assert s.counts["frames_missed"] == 12
    lost = [f for f in faults if f["fault"] == "frames_lost"]
    # the first gap at once; the two later ones (within LOST_EVERY_S of it) merged into one
    # event, sent with the first frame received a second after the first event
    assert LOST_EVERY_S == 1.0
    assert lost == [{"fault": "frames_lost", "frame": 50, "count": 10, "gaps": 1},
                    {"fault": "frames_lost", "frame": 120, "count": 2, "gaps": 2}]
    assert all(a is not None for a in got)


def test_a_burst_is_reported_when_it_ends_with_the_number_of_frames_in_it():
    s = FrameStream()
    _, faults = feed(s, [(k, k / RATE) for k in range(1, 11)])
    # frames 11..15 held and received 50 us apart, then the stream goes on
    acc_faults = []
    for k in range(11, 16):
        acc_faults += s.accept(k, k / RATE, 1000.2 + (k - 11) * 5e-5, 60.0)[1]
    assert acc_faults == []  # still in the burst
    _, end = s.accept(16, 16 / RATE, 1000.21, 60.01)
    assert end == [{"fault": "burst", "frame": 11, "count": 5,
                    "span_ms": pytest.approx(0.2, abs=1e-3)}]
    # two frames together are not a burst worth an event
    s2 = FrameStream()
    feed(s2, [(k, k / RATE) for k in range(1, 11)])
    s2.accept(11, 0.11, 1000.09 + 1e-5, 60.0)
    assert BURST_MIN == 3 and s2.accept(12, 0.12, 1000.2, 60.1)[1] == []


def test_a_late_datagram_is_dropped_not_taken_for_a_restart():
    s = FrameStream()
    feed(s, [(k, k / RATE) for k in range(100, 110)])
    acc, faults = s.accept(105, 1.05, 2000.0, 99.0)  # a late duplicate
    assert acc is None and faults == [] and s.counts["frames_late"] == 1
    acc, faults = s.accept(110, 1.10, 2000.01, 99.01)  # the stream goes on
    assert acc.tick == 110 and not acc.restart and faults == []


@pytest.mark.parametrize("how", ["continues", "server_info", "far_back", "info_changed"])
def test_a_restart_keeps_ticks_and_time_monotonic_on_the_wire(how):
    s = FrameStream()
    got, _ = feed(s, [(k, 30.0 + k / RATE) for k in range(2000, 2100)], mono0=10.0)
    last = got[-1]
    # Motive stops for 1.5 s (monotonic), then numbers and timestamps start over
    mono = 10.0 + 99 / RATE + 1.5
    first = 5 if how == "far_back" else 1500  # 2094 back, or only 599 (less than RESTART_GAP)
    kw = {"new_info": how == "server_info", "changed_info": how == "info_changed"}
    acc, faults = s.accept(first, 1 / RATE, 5000.0, mono, **kw)
    if how == "continues":  # one backwards frame may be a late datagram: wait for the next
        assert acc is None and faults == []
        acc, faults = s.accept(first + 1, 2 / RATE, 5000.01, mono + 0.01)
        mono += 0.01
    assert acc is not None and acc.restart
    assert [f["fault"] for f in faults] == ["server_restart"]
    assert faults[0]["frame"] == last.tick + 1 and faults[0]["last_motive_frame"] == 2099
    assert acc.tick == last.tick + 1  # ticks go on
    assert acc.t == pytest.approx(last.t + (mono - (10.0 + 99 / RATE)))  # and time, with the gap
    nxt, _ = s.accept(faults[0]["motive_frame"] + 1, 10.0, 5001.0, mono + 0.01)
    assert nxt.tick == acc.tick + 1 and nxt.t > acc.t
    assert s.counts["restarts"] == 1


def test_a_changed_server_info_restarts_even_if_numbers_go_on():
    s = FrameStream()
    feed(s, [(k, k / RATE) for k in range(1, 50)])
    acc, faults = s.accept(60, 0.6, 2000.0, 80.0, new_info=True, changed_info=True)
    assert acc.restart and faults[0]["reason"] == "server info changed"

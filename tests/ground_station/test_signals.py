"""A signal delivered while the station's main thread is inside a serial write, holding that
vehicle's lock (issue 12, item 5): the handler only counts, so nothing deadlocks. Poses and
serial frames go on, the station lands and returns on its own; a second signal stops it at once.

The station runs on this test's main thread (where Python runs signal handlers), with the
handlers `launch.install_signals` installs; a hook inside vehicle 0's serial write sends a real
SIGTERM to this process and records that the handler ran right there, inside the write, with
the lock held. (Were the landing run by the handler, as before, it would wait for that lock
forever: the test's timeout would end it.)
"""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from ground_station.flight import FlightPhase
from ground_station.launch import install_signals
from tests.ground_station.test_station_faults import Rig
from tests.support import wait_for


@pytest.mark.timeout(60, method="signal")
@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_inside_a_serial_write_lands_and_a_second_stops(swarm_name, signals):
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers run on the main thread only")
    # no guardians: the watchdog (main thread) writes vehicle 0's failsafe sticks at 25 Hz
    rig = Rig(swarm_name, n=2, duration=60.0, commands=False,
              land_timeout_s=1.5 if signals == 1 else 30.0)
    st, v0 = rig.station, None
    fired: list[dict] = []

    def hooked(raw, write):
        out = write(raw)
        main = threading.current_thread() is threading.main_thread()
        if main and not fired and st.flight.phase is FlightPhase.MISSION:
            before = st._interrupts
            t = time.monotonic()
            os.kill(os.getpid(), signal.SIGTERM)  # a real signal, to this process
            fired.append({"t": t, "lock_held": v0.lock.locked(),
                          "handled_here": st._interrupts == before + 1})
        return out

    def second():  # the second signal, during the landing, from another thread
        wait_for(lambda: fired and st.flight.phase is FlightPhase.LANDING, 60, "the landing")
        wait_for(lambda: rig.clock_rx and rig.clock_rx[-1] > fired[0]["t"] + 0.3, 30,
                 "frames during the landing")
        fired.append({"t": time.monotonic()})
        os.kill(os.getpid(), signal.SIGTERM)

    old = install_signals(st)
    try:
        rig.start(run=False)
        v0 = st.vehicles[0]
        v0.link._write = lambda raw, w=v0.link._write: hooked(raw, w)
        if signals == 2:
            threading.Thread(target=second, daemon=True).start()
        summary = st.run()  # here, on the main thread: it must return on its own
        t_end = time.monotonic()
        wait_for(lambda: rig.of("run_end"), 10, "run_end")
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        rig.close()
    assert fired and fired[0]["lock_held"] and fired[0]["handled_here"], fired
    t_sig = fired[0]["t"]
    # after the signal, inside the write: poses and serial frames went on
    assert sum(1 for t in rig.clock_rx if t_sig < t < t_end) >= 10
    for vid in (0, 1):
        assert sum(1 for t in rig.frame_rx[vid] if t_sig < t < t_end) >= 10, vid
    assert rig.of("run_end")[0].data["reason"] == "interrupted"
    if signals == 1:  # landed: throttle cut, disarmed, done
        assert summary["reason"] == "done" and summary["phase"] == "done"
        assert st.flight.phase is FlightPhase.DONE
    else:  # stopped during the landing, without waiting for it
        assert summary["reason"] == "stopped" and summary["phase"] == "landing"
        assert t_end - fired[1]["t"] < 5.0  # at the loop's next turn (20 ms); generous bound

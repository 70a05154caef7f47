"""The serial link: opening a port that does not answer is refused with a clear message."""

from __future__ import annotations

import pytest

from agent.errors import HardwareError
from ground_station.serial_link import SerialLink


def test_serial_link_without_an_arduino_times_out():
    # loop:// echoes our own frames back: no status frame, so no READY
    link = SerialLink("loop://", vid=7)
    with pytest.raises(HardwareError, match="no READY status from the Arduino on 'loop://'"):
        link.open(ready_timeout_s=0.3)
    with pytest.raises(HardwareError, match="cannot open serial port"):
        SerialLink("/dev/does-not-exist", vid=1).open(0.1)

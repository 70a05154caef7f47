"""NatNet packets written: what `pack` writes, `parse` reads back as the same message."""

from __future__ import annotations

import pytest

from ground_station.natnet import pack
from ground_station.natnet import parse as natnet
from ground_station.natnet.parse import FrameOfData, RigidBody, ServerInfo

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]


@pytest.mark.parametrize("version", VERSIONS)
def test_pack_round_trip(version):
    frame = FrameOfData(
        frame=99, rigid_bodies=(RigidBody(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.5, 1),
                                RigidBody(4, (0.0, 0.5, 0.0), (0.0, 0.5, 0.0, 0.75), 0.0, 0)),
        timecode=1, timecode_sub=2, timestamp=3.5, stamp_mid_exposure=10, stamp_data_received=20,
        stamp_transmit=30, precision_s=7 if version[0] >= 4 else 0,
        precision_frac=8 if version[0] >= 4 else 0, params=1)
    assert natnet.parse(pack.frame_of_data(frame, version), version) == frame
    info = ServerInfo("fake", (3, 1, 0, 0), (*version, 0, 0), 1000, 1511, False, "0.0.0.0")
    assert natnet.parse(pack.server_info(info), version) == info


def test_requests():
    req = pack.connect_request((4, 1))
    msg = natnet.parse(req, (4, 1))
    assert msg.id == natnet.NAT_CONNECT and len(msg.payload) == 271
    assert pack.requested_version(msg.payload) == (4, 1)
    assert natnet.parse(pack.keepalive_request(), (4, 1)).id == natnet.NAT_KEEPALIVE

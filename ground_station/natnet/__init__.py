"""NatNet, OptiTrack Motive's streaming protocol: `parse` (packets read, pure), `pack` (packets
written, pure) and `client` (the UDP client, multicast or unicast)."""

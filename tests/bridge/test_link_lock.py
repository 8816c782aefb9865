"""The link's lock (issue 10, "MAVLink hygiene"), on real 127.0.0.1 sockets with the bridge
node running as in a process (tests/bridge/harness.py): once the autopilot's HEARTBEAT has
been heard, datagrams from any other address are dropped and counted, frames of other
(system, component) ids are dropped and counted, spoofed telemetry and HEARTBEATs change
nothing, and nothing is ever sent to a sender that is not the locked peer: no reply storm.
No wall-clock assertion: generous waits, mechanisms asserted."""
from __future__ import annotations

import socket
import time

from bridge.link import mavlink
from tests.bridge.harness import PeerAutopilot, bridge_config, free_udp_port, running_bridge, wait_until

N_SPOOFERS = 3000
BATCH = 500


def _drain(s: socket.socket) -> int:
    """Datagrams waiting on a non-blocking socket; closes it."""
    n = 0
    try:
        while s.recv(4096):
            n += 1
    except BlockingIOError:
        pass
    s.close()
    return n


def _frame(msg, system: int = 1, component: int = 1) -> bytes:
    return msg.pack(mavlink.MAVLink(None, system, component))


def _armed_px4_heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                             mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1, 0, 4, 3)


def _spoofed_imu():
    return mavlink.MAVLink_highres_imu_message(10**9, 0.0, 0.0, 30.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0b111111)


def test_a_udpin_link_sends_nothing_before_an_autopilot_and_then_only_to_it():
    port = free_udp_port()
    addr = ("127.0.0.1", port)
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{port}")) as h:
        noisy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        noisy.bind(("127.0.0.1", 0))
        noisy.setblocking(False)
        gcs_hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
        for _ in range(20):                                     # a ground station, not an autopilot
            noisy.sendto(_frame(gcs_hb, 255, 190), addr)
        assert wait_until(lambda: h.node.link.unlocked_drops >= 20, 10)
        assert h.node.link.autopilot is None and h.node.link.transport.unaddressed > 0
        with PeerAutopilot(port) as peer:
            assert wait_until(lambda: h.node.fcu.personality == "px4" and peer.messages("HEARTBEAT"), 10)
            got = 0
            for batch in range(N_SPOOFERS // BATCH):                # 3000 source ports, 500 open at a time
                spoofers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(BATCH)]
                for i, s in enumerate(spoofers):
                    s.bind(("127.0.0.1", 0))
                    s.setblocking(False)
                    s.sendto(_frame(_armed_px4_heartbeat()), addr)   # the autopilot's ids, another address
                    s.sendto(_frame(_spoofed_imu()), addr)
                    if i % 100 == 99:                                # bursts the socket buffer holds
                        done = 2 * (BATCH * batch + i + 1)
                        assert wait_until(lambda d=done: h.node.link.foreign >= d, 20)
                n_peer = len(peer.messages("HEARTBEAT"))
                assert wait_until(lambda n=n_peer: len(peer.messages("HEARTBEAT")) > n, 10)  # the link still talks
                got += sum(_drain(s) for s in spoofers)
            assert got + _drain(noisy) == 0                          # nothing went to any other sender
            assert not h.node.fcu.ap.armed and h.last_status().connected


def test_frames_of_other_ids_from_the_locked_address_are_dropped_and_counted():
    port = free_udp_port()
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{port}")) as h, PeerAutopilot(port) as peer:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
        before = h.node.link.foreign_ids
        for comp in (2, 100, 191):
            peer.conn.port.sendto(_frame(_armed_px4_heartbeat(), 1, comp), ("127.0.0.1", port))
        for system in (2, 42):
            peer.conn.port.sendto(_frame(_armed_px4_heartbeat(), system, 1), ("127.0.0.1", port))
        assert wait_until(lambda: h.node.link.foreign_ids >= before + 5, 10)
        time.sleep(0.3)                                        # a few more of the peer's own HEARTBEATs
        assert not h.node.fcu.ap.armed
        assert (h.node.link.autopilot.system_id, h.node.link.autopilot.component_id) == (1, 1)

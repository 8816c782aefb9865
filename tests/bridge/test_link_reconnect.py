"""An autopilot restart over TCP (issues 10 and 17), in real time on 127.0.0.1: the sim's
ArduPilot personality serves TCP as ArduPilot SITL does; it goes away and a fresh one comes
back on the same port (its stream rates at their defaults again). The bridge's TCP client
reconnects from its receive loop (its writes failed at once meanwhile, never blocking) and
discovery runs again: the fresh autopilot is asked for the bridge's rates and its hover
thrust is read. Generous waits, the mechanism asserted."""
from __future__ import annotations

import socket

from bridge.link import mavlink
from tests.bridge.harness import bridge_config, running_bridge, running_sim, wait_until

IMU = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _imu_interval_us(ep) -> float | None:
    """The HIGHRES_IMU interval the sim's TCP client (the bridge) has asked for."""
    peers = [p for link in ep.links for p in link.peers() if p.state is not None]
    return peers[0].state.interval_us(IMU) if peers else None


def test_an_autopilot_restart_over_tcp_reconnects_and_runs_discovery_again():
    port = _free_tcp_port()
    with running_bridge(bridge_config(f"tcp:127.0.0.1:{port}")) as h:
        with running_sim("ardupilot", tcp_port=port) as (_sim, ep, _url):
            assert wait_until(lambda: h.node.fcu.personality == "ardupilot", 15)
            assert wait_until(lambda: _imu_interval_us(ep) == 5000, 15)       # 200 Hz asked for
            assert h.node.link.transport.connects == 1
        assert wait_until(lambda: not h.node.link.transport.connected, 10)
        failed = h.node.link.tx_failed
        assert wait_until(lambda: h.node.link.tx_failed > failed, 10)       # sends fail at once meanwhile
        with running_sim("ardupilot", tcp_port=port) as (_sim2, ep2, _url2):
            assert wait_until(lambda: h.node.link.transport.connects == 2, 15)
            assert wait_until(lambda: h.node.fcu.rediscoveries == 1, 15)
            assert wait_until(lambda: _imu_interval_us(ep2) == 5000, 15)      # the fresh one asked again
            assert wait_until(lambda: h.last_status().connected, 10)

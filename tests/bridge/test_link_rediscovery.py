"""Discovery again on every reconnect (issues 10 and 17), in lockstep against the scripted
peer (exact instants): a HEARTBEAT back after connection_timeout_s of silence, and an
autopilot clock that went back (a reboot), each make the bridge ask for the telemetry rates
again and re-read the hover thrust, which may have changed."""
from __future__ import annotations

import pytest

from bridge.link import mavlink
from tests.bridge.lockstep_harness import lockstep_bridge


def _rate_requests(h) -> int:
    return sum(1 for _, m in h.peer.messages("COMMAND_LONG") if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)


def _hover_reads(h) -> int:
    return sum(1 for _, m in h.peer.messages("PARAM_REQUEST_READ") if m.param_id == "MPC_THR_HOVER")


def _silence(h):
    """Drop everything the peer sends from now on; returns the function that ends it."""
    send = h.peer.send
    h.peer.send = lambda msg: None

    def resume():
        h.peer.send = send
    return resume


def test_a_heartbeat_back_after_a_silence_runs_discovery_again():
    with lockstep_bridge(params={"MPC_THR_HOVER": 0.42}) as h:
        assert (_rate_requests(h), _hover_reads(h)) == (4, 1)
        assert h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(0.42)
        resume = _silence(h)
        h.run_for(4.0)                                   # > connection_timeout_s (3 s)
        assert not h.last_status().connected and h.node.fcu.rediscoveries == 0
        h.peer.params["MPC_THR_HOVER"] = 0.47            # e.g. re-tuned while it was away
        resume()
        assert h.run_until(lambda: h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(0.47), 2.0)
        assert h.run_until(lambda: _rate_requests(h) == 8, 2.0)      # one at a time, each ACKed
        assert h.node.fcu.rediscoveries == 1 and _hover_reads(h) == 2
        h.run_for(2.0)                                   # steady again: no more rediscovery
        assert h.last_status().connected
        assert h.node.fcu.rediscoveries == 1 and _rate_requests(h) == 8


def test_an_autopilot_clock_that_goes_back_is_a_reboot():
    with lockstep_bridge(params={"MPC_THR_HOVER": 0.42}) as h:
        imu = mavlink.MAVLink_highres_imu_message
        h.peer.send(imu(100_000_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0b111111))   # up 100 s
        h.run_for(0.1)
        h.peer.send(imu(300_000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0b111111))       # up 0.3 s: rebooted
        h.run_for(0.3)                                   # the next HEARTBEAT (every 0.2 s)
        assert h.node.fcu.decoder.offset.resets == 1 and h.node.fcu.rediscoveries == 1
        assert h.run_until(lambda: _rate_requests(h) == 8, 2.0) and _hover_reads(h) == 2

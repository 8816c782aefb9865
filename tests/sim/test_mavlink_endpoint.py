"""The sim's MAVLink endpoint against a stock pymavlink client over real 127.0.0.1 sockets
(UDP as PX4 SITL, TCP as ArduPilot SITL), paced in real time. These tests check what goes
over the sockets and never how fast: every wait is a generous deadline. The timing
behaviour (stream rates, failsafe instants, the apply instant of a setpoint) is asserted
exactly in simulated time in test_lockstep_node.py."""
from __future__ import annotations

import os
import socket
import time

import pytest

from schemas.mavlink_protocol import custom_mode, signing_key
from tests.sim.mavlink_harness import attitude_target, command, mavlink, running_sim

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DEADLINE_S = 20.0


def wait_until(cond, timeout_s: float = DEADLINE_S) -> bool:
    """Poll cond until it holds or the deadline passes (a deadline, not a speed assertion)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


@pytest.mark.parametrize("personality,transport,autopilot,mode", [
    ("px4", "udp", mavlink.MAV_AUTOPILOT_PX4, custom_mode("px4", "AUTO.LOITER")),
    ("ardupilot", "tcp", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0),
])
def test_heartbeats_carry_the_personality_over_its_sitl_transport(personality, transport, autopilot, mode):
    with running_sim(personality, transport) as (sim, ep, client):
        hbs = [client.recv_match(type="HEARTBEAT", blocking=True, timeout=DEADLINE_S) for _ in range(2)]
    for hb in hbs:
        assert hb is not None
        assert hb.autopilot == autopilot and hb.type == mavlink.MAV_TYPE_HEXAROTOR
        assert hb.custom_mode == mode and hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_a_setpoint_over_udp_reaches_the_autopilot():
    with running_sim("px4") as (sim, ep, client):
        attitude_target(client, 0.1, 0.0, 0.3)
        assert wait_until(lambda: sim.autopilot.active is not None)
        assert sim.autopilot.active.thrust == pytest.approx(0.3)
        assert sim.autopilot.active.q_wxyz[1] == pytest.approx(0.05, abs=1e-3)   # sin(0.1 / 2)


def test_thrust_body_bit_over_udp_does_not_stop_the_physics_thread():
    with running_sim("px4") as (sim, ep, client):
        q = [1.0, 0.0, 0.0, 0.0]
        client.mav.set_attitude_target_send(0, 1, 1, 0b00100111, q, 0.0, 0.0, 0.0, 0.4)   # bit 5
        assert wait_until(lambda: sim.autopilot.active is not None)
        t0 = sim.now_ns
        assert wait_until(lambda: sim.now_ns > t0 + 200_000_000)       # the physics goes on
        assert ep.thrust_body_unreadable == 1 and ep.handler_errors == 0
        assert sim.autopilot.active.thrust == pytest.approx(0.4)


def test_signed_link_rejects_unsigned_setpoints_and_accepts_signed_ones():
    key = "contractflight-test-key"
    with running_sim("px4", signing_key=key) as (sim, ep, signed):
        for _ in range(20):
            attitude_target(signed, 0.0, 0.0, 0.1)
        assert wait_until(lambda: ep.rejected_unsigned >= 20)
        assert sim.autopilot.accepted_setpoints == 0      # harness client is unsigned so far
        signed.setup_signing(signing_key(key), sign_outgoing=True)
        for _ in range(20):
            attitude_target(signed, 0.0, 0.0, 0.1)
        assert wait_until(lambda: sim.autopilot.accepted_setpoints >= 15)
        ack = command(signed, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == ACCEPTED and sim.autopilot.armed


def test_malformed_mavlink_bytes_are_ignored_without_a_crash():
    with running_sim("px4") as (sim, ep, client):
        hb = client.recv_match(type="HEARTBEAT", blocking=True, timeout=DEADLINE_S)
        addr = ep.links[0].local_address                   # the sim's UDP socket
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = os.urandom
        good = client.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        frame = good.pack(client.mav)
        junk = [rng(300), b"\xfd" * 40, frame[:10], frame[:-2] + b"\x00\x00", b"\xfe\x09" + rng(20), b""]
        for blob in junk * 5:
            raw.sendto(blob, addr)
        raw.close()
        # parsed and dropped, or from a stranger once locked
        assert wait_until(lambda: ep.bad_data + ep.foreign_dropped > 0)
        assert command(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        assert hb is not None and client.recv_match(type="HEARTBEAT", blocking=True, timeout=DEADLINE_S) is not None



def test_a_frame_of_an_unknown_message_id_does_not_lock_the_udp_link_to_its_sender():
    """pymavlink passes unknown ids on as UNKNOWN_<id> unchecked: such a frame (here msgid
    0xFFFFFF, any CRC) from a stranger must not make the sim answer the stranger only."""
    with running_sim("px4") as (sim, ep, client):
        addr = ep.links[0].local_address
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(bytes([0xFD, 1, 0, 0, 7, 9, 9, 0xFF, 0xFF, 0xFF, 0x2A, 0x12, 0x34]), addr)
        raw.close()
        assert wait_until(lambda: ep.received > 0)                    # parsed, as UNKNOWN_16777215
        assert not ep.links[0].locked
        assert command(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        assert ep.links[0].locked and ep.foreign_dropped == 0

def test_param_list_and_timesync_are_answered():
    with running_sim("ardupilot", "tcp") as (sim, ep, client):
        client.mav.param_request_list_send(1, 1)
        names: set[str] = set()
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end and len(names) < len(sim.autopilot.params.names()):
            m = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if m is not None:
                names.add(m.param_id)
        assert {"GUID_TIMEOUT", "GUID_OPTIONS", "MOT_THST_HOVER"} <= names
        client.mav.timesync_send(0, 123456789)
        ts = client.recv_match(type="TIMESYNC", blocking=True, timeout=DEADLINE_S)
        assert ts.ts1 == 123456789 and ts.tc1 > 0

"""The sim's MAVLink endpoint against a stock pymavlink client over real 127.0.0.1 sockets
(the issue's MAVLink must-shows). Runs in real time: each test takes a few seconds."""
from __future__ import annotations

import os
import socket
import time

import pytest

from schemas.mavlink_protocol import px4_custom_mode, signing_key
from tests.sim.mavlink_harness import attitude_target, command, latest, mavlink, param, running_sim, stream_hold

ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED


def _heartbeats(client, seconds: float) -> list[tuple[float, object]]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = client.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        if m is not None:
            out.append((time.monotonic(), m))
    return out


@pytest.mark.parametrize("personality,transport,autopilot,mode", [
    ("px4", "udp", mavlink.MAV_AUTOPILOT_PX4, px4_custom_mode(4, 3)),
    ("ardupilot", "tcp", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0),
])
def test_heartbeat_at_1hz_with_the_personality_autopilot_type(personality, transport, autopilot, mode):
    with running_sim(personality, transport) as (sim, ep, client):
        hbs = _heartbeats(client, 3.3)
    assert 3 <= len(hbs) <= 4
    gaps = [b[0] - a[0] for a, b in zip(hbs, hbs[1:])]
    assert all(0.8 < g < 1.2 for g in gaps), gaps
    for _, hb in hbs:
        assert hb.autopilot == autopilot and hb.type == mavlink.MAV_TYPE_HEXAROTOR
        assert hb.custom_mode == mode and hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _px4_offboard_takeoff(client, store) -> float:
    hover = param(client, "MPC_THR_HOVER")
    command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)
    stream_hold(client, hover, 0.0, 1.2, store)                   # >= 1 s of setpoints first
    assert command(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == ACCEPTED
    assert command(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    return hover


def test_px4_offboard_takeoff_holds_altitude_within_5cm():
    with running_sim("px4") as (sim, ep, client):
        store: dict = {}
        hover = _px4_offboard_takeoff(client, store)
        stream_hold(client, hover, -1.0, 4.0, store)              # climb and settle
        samples = stream_hold(client, hover, -1.0, 2.0, store)
        assert sim.autopilot.mode.name == "OFFBOARD" and sim.autopilot.armed
    zs = [z for _, z in samples]
    assert len(zs) > 50
    assert max(abs(z + 1.0) for z in zs) < 0.05


def test_px4_offboard_refused_without_setpoint_stream():
    with running_sim("px4") as (sim, ep, client):
        assert command(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == DENIED
        stream_hold(client, 0.5, 0.0, 0.5, {})                    # half a second is not enough
        assert command(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == DENIED
        assert sim.autopilot.mode.name == "AUTO.LOITER"


def test_px4_offboard_loss_switches_to_position_hold_after_com_of_loss_t():
    with running_sim("px4") as (sim, ep, client):
        client.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        assert param(client, "COM_OF_LOSS_T") == pytest.approx(0.5)
        command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 20000)
        store: dict = {}
        hover = _px4_offboard_takeoff(client, store)
        stream_hold(client, hover, -1.0, 3.5, store)
        t_stop = time.monotonic()
        t_switch = None
        while time.monotonic() - t_stop < 2.5:
            hb = client.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if hb is not None and hb.custom_mode != px4_custom_mode(6) and t_switch is None:
                t_switch = time.monotonic() - t_stop
                assert hb.custom_mode == px4_custom_mode(3)       # COM_OBL_RC_ACT 0: POSCTL
        z_after = sim.physics.p[2]
        assert sim.autopilot.failsafe == "offboard_lost" and sim.autopilot.armed
    assert t_switch is not None and 0.4 < t_switch < 0.8
    assert abs(z_after + 1.0) < 0.15                              # it holds, it does not fall


def test_ardupilot_guided_nogps_climb_rate_takeoff_holds_altitude_within_5cm():
    with running_sim("ardupilot", "tcp") as (sim, ep, client):
        store: dict = {}
        command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)
        assert command(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 20).result == ACCEPTED
        assert command(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        hover = param(client, "MOT_THST_HOVER")
        stream_hold(client, hover, -1.0, 4.0, store, ardupilot_climb=True)
        samples = stream_hold(client, hover, -1.0, 2.0, store, ardupilot_climb=True)
        assert sim.autopilot.mode.name == "GUIDED_NOGPS"
    zs = [z for _, z in samples]
    assert max(abs(z + 1.0) for z in zs) < 0.05


def test_ardupilot_guid_timeout_levels_and_holds_altitude():
    with running_sim("ardupilot", "tcp") as (sim, ep, client):
        client.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        assert param(client, "GUID_TIMEOUT") == pytest.approx(0.5)
        store: dict = {}
        command(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 20)
        command(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        stream_hold(client, 0.5, -1.0, 3.0, store, ardupilot_climb=True)
        for _ in range(10):
            attitude_target(client, 0.15, 0.0, 0.5)               # leaning right, then silence
            time.sleep(0.02)
        time.sleep(0.3)
        assert sim.autopilot.failsafe == ""
        time.sleep(1.5)
        st = sim.state()
        assert sim.autopilot.failsafe == "guided_timeout" and sim.autopilot.mode.name == "GUIDED_NOGPS"
        latest(client, "", store)
    assert abs(st.q_wxyz[1]) < 0.02 and abs(st.q_wxyz[2]) < 0.02     # level again
    assert abs(st.position_ned_m[2] + 1.0) < 0.2
    assert any("timed out" in t for t in store.get("texts", []))


def test_set_message_interval_changes_a_stream_rate():
    with running_sim("px4") as (sim, ep, client):
        assert command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                       100000).result == ACCEPTED                 # 10 Hz
        time.sleep(0.2)
        client.recv_match(blocking=False)
        counts = {}
        for rate_us, label in ((100000, "10"), (-1, "off"), (5000, "200")):
            if label != "10":
                command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, rate_us)
            while client.recv_match(blocking=False) is not None:
                pass
            n, end = 0, time.monotonic() + 1.0
            while time.monotonic() < end:
                if client.recv_match(type="ATTITUDE", blocking=True, timeout=0.05) is not None:
                    n += 1
            counts[label] = n
    assert 8 <= counts["10"] <= 12
    assert counts["off"] <= 1
    assert counts["200"] >= 150


def test_signed_link_rejects_unsigned_setpoints_and_accepts_signed_ones():
    key = "contractflight-test-key"
    with running_sim("px4", signing_key=key) as (sim, ep, signed):
        for _ in range(20):
            attitude_target(signed, 0.0, 0.0, 0.1)
            time.sleep(0.01)
        time.sleep(0.1)
        assert sim.autopilot.accepted_setpoints == 0      # harness client is unsigned so far
        assert ep.rejected_unsigned >= 20
        signed.setup_signing(signing_key(key), sign_outgoing=True)
        for _ in range(20):
            attitude_target(signed, 0.0, 0.0, 0.1)
            time.sleep(0.01)
        time.sleep(0.1)
        assert sim.autopilot.accepted_setpoints >= 15
        ack = command(signed, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == ACCEPTED and sim.autopilot.armed


def test_malformed_mavlink_bytes_are_ignored_without_a_crash():
    with running_sim("px4") as (sim, ep, client):
        hb = client.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
        addr = ep.links[0].local_address                   # the sim's UDP socket
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = os.urandom
        good = client.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        frame = good.pack(client.mav)
        junk = [rng(300), b"\xfd" * 40, frame[:10], frame[:-2] + b"\x00\x00", b"\xfe\x09" + rng(20), b""]
        for blob in junk * 5:
            raw.sendto(blob, addr)
        raw.close()
        time.sleep(0.2)
        assert ep.bad_data > 0
        assert command(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        assert hb is not None and client.recv_match(type="HEARTBEAT", blocking=True, timeout=2) is not None


def test_param_list_and_timesync_are_answered():
    with running_sim("ardupilot", "tcp") as (sim, ep, client):
        client.mav.param_request_list_send(1, 1)
        names, end = set(), time.monotonic() + 2
        while time.monotonic() < end and len(names) < len(sim.autopilot.params.names()):
            m = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if m is not None:
                names.add(m.param_id)
        assert {"GUID_TIMEOUT", "GUID_OPTIONS", "MOT_THST_HOVER"} <= names
        client.mav.timesync_send(0, 123456789)
        ts = client.recv_match(type="TIMESYNC", blocking=True, timeout=2)
        assert ts.ts1 == 123456789 and ts.tc1 > 0

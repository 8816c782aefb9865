"""The bridge node against a pymavlink autopilot peer the test drives, over real UDP and a
real Zenoh session: setpoint timing (LET), late / NaN setpoints, failsafes, telemetry
stamps, commands with COMMAND_ACK, malformed input."""
from __future__ import annotations

import math
import os
import socket
import time

import msgspec
import pytest

from bridge.link import mavlink
from schemas.messages import AttitudeSetpoint, ImuSample, RangeSample
from services.runtime.liveliness import declare_alive
from tests.bridge.harness import (PeerAutopilot, bridge_config, free_udp_port, running_bridge,
                                  wait_until)

MS = 1_000_000


def _setpoint(roll: float, apply_at_ns: int, thrust_accel: float = 0.0, pitch: float = 0.0) -> AttitudeSetpoint:
    return AttitudeSetpoint(stamp_ns=apply_at_ns - 30 * MS, roll_rad=roll, pitch_rad=pitch,
                            thrust_accel_mps2=thrust_accel, apply_at_ns=apply_at_ns)


def _first_with_roll(peer: PeerAutopilot, roll: float, pitch: float = 0.0) -> tuple[int, object] | None:
    for t, m in peer.messages("SET_ATTITUDE_TARGET"):
        if abs(m.q[1] - math.sin(roll / 2) * math.cos(pitch / 2)) < 1e-6:
            return t, m
    return None


@pytest.fixture()
def px4_bridge():
    port = free_udp_port()
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{port}")) as h, PeerAutopilot(port) as peer:
        assert wait_until(lambda: h.node.personality == "px4", 5)
        yield h, peer


def test_bridge_discovers_px4_and_requests_stream_rates(px4_bridge):
    h, peer = px4_bridge
    assert wait_until(lambda: h.last_status() is not None and h.last_status().autopilot == "px4", 3)
    assert h.last_status().connected
    assert wait_until(lambda: len(peer.messages("COMMAND_LONG")) >= 4, 3)
    asked = {int(m.param1): m.param2 for _, m in peer.messages("COMMAND_LONG")
             if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert asked[mavlink.MAVLINK_MSG_ID_HIGHRES_IMU] == pytest.approx(5000)   # 200 Hz [us]
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION in asked and mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR in asked
    assert wait_until(lambda: peer.messages("HEARTBEAT"), 1.5)        # ours, at 1 Hz
    hb = peer.messages("HEARTBEAT")
    assert hb[0][1].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER


def test_setpoint_goes_out_at_its_apply_at_never_earlier_with_its_quaternion_and_thrust(px4_bridge):
    h, peer = px4_bridge
    pub = h.bus.publisher(AttitudeSetpoint)
    cfg = h.node.config.setpoint
    errors = []
    for k in range(12):
        roll = 0.01 * (k + 1)
        at = time.monotonic_ns() + 30 * MS
        pub.put(_setpoint(roll, at, thrust_accel=0.5, pitch=-0.02))
        time.sleep(0.06)
        first = _first_with_roll(peer, roll, -0.02)
        assert first is not None, f"setpoint {k} never sent"
        t, m = first
        errors.append(t - at)
        assert t >= at                                          # never earlier than its instant
    w, x, y, z = m.q
    assert (w, x) == pytest.approx((math.cos(0.06) * math.cos(-0.01), math.sin(0.06) * math.cos(-0.01)), abs=1e-4)
    g = cfg.gravity_mps2
    assert m.thrust == pytest.approx(cfg.hover_thrust * (g + 0.5) / (g * math.cos(0.12) * math.cos(-0.02)), rel=1e-5)
    assert m.type_mask == 0b111
    errors.sort()
    print(f"LET error p50 {errors[len(errors) // 2] / 1e6:.3f} ms, max {errors[-1] / 1e6:.3f} ms")
    assert errors[len(errors) // 2] < 10 * MS                   # generous: a shared, loaded machine


def test_setpoint_is_streamed_at_50hz_between_mpc_outputs(px4_bridge):
    h, peer = px4_bridge
    h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.05, time.monotonic_ns()))
    time.sleep(0.05)
    n0 = len(peer.messages("SET_ATTITUDE_TARGET"))
    time.sleep(0.2)                                             # no new setpoint (< stale_after_s)
    n = len(peer.messages("SET_ATTITUDE_TARGET")) - n0
    assert n >= 8, n                                            # 50 Hz -> 10 in 0.2 s


def test_late_setpoint_is_applied_at_once_and_counted(px4_bridge):
    h, peer = px4_bridge
    t_pub = time.monotonic_ns()
    h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.07, t_pub - 20 * MS))
    assert wait_until(lambda: _first_with_roll(peer, 0.07) is not None, 2)
    assert _first_with_roll(peer, 0.07)[0] - t_pub < 50 * MS
    assert wait_until(lambda: h.last_status().late_setpoints == 1, 2)


def test_nan_setpoint_is_rejected_counted_and_never_sent(px4_bridge):
    h, peer = px4_bridge
    pub = h.bus.publisher(AttitudeSetpoint)
    pub.put(_setpoint(0.03, time.monotonic_ns()))
    pub.put(AttitudeSetpoint(roll_rad=math.nan, pitch_rad=0.0, thrust_accel_mps2=0.0, apply_at_ns=time.monotonic_ns()))
    pub.put(AttitudeSetpoint(roll_rad=0.0, pitch_rad=0.0, thrust_accel_mps2=math.inf, apply_at_ns=time.monotonic_ns()))
    assert wait_until(lambda: h.last_status().rejected_setpoints == 2, 2)
    time.sleep(0.1)
    assert all(all(math.isfinite(c) for c in m.q) and math.isfinite(m.thrust)
               for _, m in peer.messages("SET_ATTITUDE_TARGET"))
    assert h.node.health.last_error.startswith("setpoint")


def test_stale_setpoints_level_hover_then_px4_safe_mode_request_on_fcu_status():
    port = free_udp_port()
    cfg = bridge_config(f"udpin:127.0.0.1:{port}", stale_after_s=0.25, safe_mode_after_s=0.5)
    with running_bridge(cfg) as h, PeerAutopilot(port) as peer:
        assert wait_until(lambda: h.node.personality == "px4", 5)
        pub = h.bus.publisher(AttitudeSetpoint)
        for _ in range(5):
            pub.put(_setpoint(0.2, time.monotonic_ns()))
            time.sleep(0.02)
        t_last = time.monotonic_ns()
        assert wait_until(lambda: h.last_status().failsafe == "stale_setpoint", 2)
        assert wait_until(lambda: any(m.command == mavlink.MAV_CMD_DO_SET_MODE
                                      for _, m in peer.messages("COMMAND_LONG")), 2)
        mode_cmd = [(t, m) for t, m in peer.messages("COMMAND_LONG") if m.command == mavlink.MAV_CMD_DO_SET_MODE][0]
        assert (mode_cmd[1].param2, mode_cmd[1].param3) == (4.0, 6.0)       # AUTO.LAND
        assert 0.7 * 1e9 <= mode_cmd[0] - t_last <= 1.5 * 1e9                # 0.25 s stale + 0.5 s hover
        hover = [m for t, m in peer.messages("SET_ATTITUDE_TARGET") if t > t_last + 300 * MS]
        assert hover and all(abs(m.q[1]) < 1e-9 and abs(m.q[2]) < 1e-9 for m in hover)
        assert all(m.thrust == pytest.approx(h.node.config.setpoint.hover_thrust) for m in hover)
        pub.put(_setpoint(0.2, time.monotonic_ns()))                        # no automatic recovery
        time.sleep(0.1)
        assert h.last_status().failsafe == "stale_setpoint"
        assert h.command("reset_failsafe").ok
        assert wait_until(lambda: h.last_status().failsafe == "", 1)


def test_critical_service_liveliness_loss_triggers_failsafe():
    port = free_udp_port()
    cfg = bridge_config(f"udpin:127.0.0.1:{port}", critical_services=["mpc"], stale_after_s=5.0)
    with running_bridge(cfg) as h, PeerAutopilot(port):
        token = declare_alive(h.session, h.vehicle, "mpc")
        time.sleep(0.3)
        assert h.last_status().failsafe == ""
        t0 = time.monotonic()
        token.undeclare()
        assert wait_until(lambda: h.last_status().failsafe == "dead:mpc", 2)
        assert time.monotonic() - t0 < 0.5
        assert not h.command("reset_failsafe").ok                     # still dead
        assert h.command("reset_failsafe", "force").ok


def test_telemetry_arrives_on_fcu_topics_with_stamps_on_the_stack_clock(px4_bridge):
    h, peer = px4_bridge
    imu, rng = [], []
    h.bus.subscribe(ImuSample, imu.append)
    h.bus.subscribe(RangeSample, rng.append)
    time.sleep(0.1)
    boot = time.monotonic_ns() - 7_000 * MS                      # the autopilot booted 7 s ago
    sent = []
    for i in range(40):
        t = time.monotonic_ns()
        sent.append(t)
        us = (t - boot) // 1000
        peer.send(mavlink.MAVLink_highres_imu_message(us, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03, 0, 0, 0, 1013.0,
                                                      0, 0, 25.0, 0b111111))
        if i % 5 == 0:
            peer.send(mavlink.MAVLink_distance_sensor_message((t - boot) // MS, 5, 1000, 123, 0, 0, 25, 255))
        time.sleep(0.005)
    assert wait_until(lambda: len(imu) >= 38 and len(rng) >= 7, 3)
    assert imu[-1].accel_mps2 == pytest.approx((0.1, -0.2, -9.8)) and imu[-1].gyro_radps[2] == pytest.approx(0.03)
    late = imu[10:]
    errs = [m.stamp_ns - s for m, s in zip(late, sent[10:])]
    assert all(-2 * MS <= e <= 5 * MS for e in errs), [e / 1e6 for e in errs]   # stack time of sampling
    assert rng[-1].distance_m == pytest.approx(1.23) and rng[-1].max_m == pytest.approx(10.0)


def test_commands_report_the_command_ack_in_the_reply():
    port = free_udp_port()
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{port}")) as h, \
            PeerAutopilot(port, ack_result=mavlink.MAV_RESULT_DENIED) as peer:
        assert wait_until(lambda: h.node.personality == "px4", 5)
        r = h.command("arm")
        assert r is not None and not r.ok and "DENIED" in r.message
        peer.ack_result = mavlink.MAV_RESULT_ACCEPTED
        r = h.command("land")
        assert r.ok and "land" in r.message
        peer.ack_result = None                                   # the autopilot stops answering
        h.node.tracker.timeout_ns = 200 * MS
        r = h.command("disarm", timeout_s=5)
        assert r is not None and not r.ok and "no COMMAND_ACK" in r.message
        tries = [m for _, m in peer.messages("COMMAND_LONG") if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                 and m.param1 == 0.0]
        assert [m.confirmation for m in tries] == [0, 1, 2]
        assert not h.command("fly_to_the_moon").ok


def test_malformed_bytes_and_unknown_messages_are_counted_not_fatal(px4_bridge):
    h, peer = px4_bridge
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", int(h.node.config.link.url.rsplit(":", 1)[1]))
    good = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 1))
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")             # a message id no dialect has
    for blob in [os.urandom(200), b"\xfd" * 30, good[:6], good[:-2] + b"\x00\x00", bytes(unknown)] * 4:
        raw.sendto(blob, addr)
    raw.close()
    assert wait_until(lambda: h.node.link.bad_data > 0, 2)
    h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.11, time.monotonic_ns()))
    assert wait_until(lambda: _first_with_roll(peer, 0.11) is not None, 2)   # still working
    assert h.node.callback_errors == 0


def test_contractflight_bridge_process_serves_and_stops_cleanly_on_sigterm():
    from schemas.messages import VehicleStatus
    from schemas.stack import ZenohConfig
    from services.runtime.bus import Bus
    from services.runtime.session import open_session
    from tests.procs import free_endpoint, spawn, stop

    port, ep = free_udp_port(), free_endpoint()
    status = []
    with open_session(ZenohConfig(listen=[ep], shm=False)) as session, PeerAutopilot(port) as peer:
        bus = Bus(session, "bproc", shm=False)
        bus.subscribe(VehicleStatus, status.append)
        pub = bus.publisher(AttitudeSetpoint)
        proc = spawn("bridge", "--config", "deploy/bridge.toml", "--url", f"udpin:127.0.0.1:{port}",
                     "--connect", ep, "--vehicle", "bproc")
        try:
            assert wait_until(lambda: status and status[-1].autopilot == "px4", 20)
            pub.put(_setpoint(0.09, time.monotonic_ns() + 20 * MS))
            assert wait_until(lambda: _first_with_roll(peer, 0.09) is not None, 3)
        finally:
            rc, took = stop(proc)
        bus.close()
    assert rc == 0 and took < 3.0

"""The bridge node as it runs in a process: a real Zenoh session, real UDP sockets, the link's
receive thread, and a pymavlink autopilot peer the test drives (tests/bridge/harness.py).
What these tests check is the transports: discovery over UDP, setpoints out, telemetry in,
liveliness over Zenoh, commands with COMMAND_ACK, malformed datagrams, the process and its
SIGTERM. They wait with generous timeouts and assert no wall-clock speed: the timing
itself (LET instants, stream rate, failsafe delays, stamps) is asserted exactly in
lockstep, tests/bridge/test_bridge_lockstep.py.
"""
from __future__ import annotations

import itertools
import math
import os
import socket
import time
from typing import Any

import pytest

from bridge.link import mavlink
from schemas.messages import AttitudeSetpoint, ImuSample, RangeSample, VehicleStatus
from services.runtime.liveliness import declare_alive
from tests.bridge.harness import PeerAutopilot, bridge_config, free_udp_port, running_bridge, wait_until

MS = 1_000_000
_frames = itertools.count(1)


def _setpoint(roll: float, apply_at_ns: int, thrust_accel: float = 0.0, pitch: float = 0.0) -> AttitudeSetpoint:
    return AttitudeSetpoint(stamp_ns=apply_at_ns - 30 * MS, roll_rad=roll, pitch_rad=pitch, frame_seq=next(_frames),
                            thrust_accel_mps2=thrust_accel, apply_at_ns=apply_at_ns)


def _first_with_roll(peer: PeerAutopilot, roll: float, pitch: float = 0.0) -> tuple[int, Any] | None:
    for t, m in peer.messages("SET_ATTITUDE_TARGET"):
        if abs(m.q[1] - math.sin(roll / 2) * math.cos(pitch / 2)) < 1e-6:
            return t, m
    return None


@pytest.fixture()
def px4_bridge():
    port = free_udp_port()
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{port}")) as h, PeerAutopilot(port) as peer:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
        token = declare_alive(h.session, h.vehicle, "mpc")              # flying: setpoints are streamed
        peer.fly()
        assert wait_until(lambda: h.node.fcu.ap.armed and h.node.failsafe.producer_alive, 10)
        yield h, peer
        token.undeclare()


def test_bridge_discovers_px4_over_udp_and_requests_stream_rates(px4_bridge):
    h, peer = px4_bridge
    assert wait_until(lambda: h.last_status().autopilot == "px4", 10)
    assert h.last_status().connected
    assert wait_until(lambda: len(peer.messages("COMMAND_LONG")) >= 4, 10)
    asked = {int(m.param1): m.param2 for _, m in peer.messages("COMMAND_LONG")
             if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert asked[mavlink.MAVLINK_MSG_ID_HIGHRES_IMU] == pytest.approx(5000)   # 200 Hz [us]
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION in asked and mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR in asked
    assert wait_until(lambda: peer.messages("HEARTBEAT"), 10)
    assert peer.messages("HEARTBEAT")[0][1].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER


def test_setpoints_go_out_over_udp_never_before_their_instant(px4_bridge):
    h, peer = px4_bridge
    pub = h.bus.publisher(AttitudeSetpoint)
    cfg = h.node.fcu.mapper.cfg
    for k in range(5):
        roll = 0.01 * (k + 1)
        at = time.monotonic_ns() + 30 * MS                  # the bridge's WallClock is the monotonic clock
        pub.put(_setpoint(roll, at, thrust_accel=0.5, pitch=-0.02))
        assert wait_until(lambda r=roll: _first_with_roll(peer, r, -0.02) is not None, 10), f"setpoint {k} never sent"
        first = _first_with_roll(peer, roll, -0.02)
        assert first is not None and first[0] >= at         # LET: never earlier than its instant
        m = first[1]
    assert m.q[1] == pytest.approx(math.sin(0.025) * math.cos(-0.01), abs=1e-4)
    g = cfg.gravity_mps2
    assert m.thrust == pytest.approx(cfg.hover_thrust * (g + 0.5) / (g * math.cos(0.05) * math.cos(-0.02)), rel=1e-5)
    assert m.type_mask == 0b111


def test_critical_service_liveliness_loss_over_zenoh_triggers_failsafe():
    port = free_udp_port()
    cfg = bridge_config(f"udpin:127.0.0.1:{port}", critical_services=["mpc"], stale_after_s=5.0)
    with running_bridge(cfg) as h, PeerAutopilot(port):
        token = declare_alive(h.session, h.vehicle, "mpc")
        assert wait_until(lambda: "mpc" in h.node.failsafe.alive, 10)
        assert wait_until(lambda: h.last_status().connected, 10) and h.last_status().failsafe == ""
        token.undeclare()
        assert wait_until(lambda: h.last_status().failsafe == "dead:mpc", 10)
        assert not h.command("reset_failsafe").ok                     # still dead
        assert h.command("reset_failsafe", "force").ok


def test_telemetry_arrives_on_fcu_topics_stamped_no_later_than_arrival(px4_bridge):
    h, peer = px4_bridge
    imu: list[tuple[int, ImuSample]] = []
    rng: list[RangeSample] = []
    h.bus.subscribe(ImuSample, lambda m: imu.append((time.monotonic_ns(), m)))
    h.bus.subscribe(RangeSample, rng.append)
    time.sleep(0.1)
    boot = time.monotonic_ns() - 7_000 * MS                      # the autopilot booted 7 s ago
    for i in range(40):
        t = time.monotonic_ns()
        peer.send(mavlink.MAVLink_highres_imu_message((t - boot) // 1000, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03,
                                                      0, 0, 0, 1013.0, 0, 0, 25.0, 0b111111))
        if i % 5 == 0:
            peer.send(mavlink.MAVLink_distance_sensor_message((t - boot) // MS, 5, 1000, 123, 0, 0, 25, 255))
        time.sleep(0.005)
    assert wait_until(lambda: len(imu) == 40 and len(rng) == 8, 10)
    assert imu[-1][1].accel_mps2 == pytest.approx((0.1, -0.2, -9.8)) and imu[-1][1].gyro_radps[2] == pytest.approx(0.03)
    assert all(m.stamp_ns <= got for got, m in imu)              # never stamped after it was received
    assert rng[-1].distance_m == pytest.approx(1.23) and rng[-1].max_m == pytest.approx(10.0)


def test_commands_report_the_command_ack_in_the_reply():
    port = free_udp_port()
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{port}")) as h, \
            PeerAutopilot(port, ack_result=mavlink.MAV_RESULT_DENIED) as peer:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
        r = h.command("arm", timeout_s=10)
        assert r is not None and not r.ok and "DENIED" in r.message
        peer.ack_result = mavlink.MAV_RESULT_ACCEPTED
        r = h.command("land", timeout_s=10)
        assert r is not None and r.ok and "land" in r.message
        peer.ack_result = None                                   # the autopilot stops answering
        r = h.command("disarm", timeout_s=10)
        assert r is not None and not r.ok and "no COMMAND_ACK" in r.message
        tries = [m for _, m in peer.messages("COMMAND_LONG") if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                 and m.param1 == 0.0]
        assert [m.confirmation for m in tries] == [0, 1, 2]
        r = h.command("fly_to_the_moon", timeout_s=10)
        assert r is not None and not r.ok


def test_malformed_datagrams_and_unknown_messages_are_counted_not_fatal(px4_bridge):
    h, peer = px4_bridge
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", int(h.node.config.link.url.rsplit(":", 1)[1]))
    good = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 1))
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")             # a message id no dialect has
    for blob in [os.urandom(200), b"\xfd" * 30, good[:6], good[:-2] + b"\x00\x00", bytes(unknown)] * 4:
        raw.sendto(blob, addr)                    # another address: dropped by the lock, counted
        peer.conn.port.sendto(blob, addr)         # the locked peer's own socket: parsed, counted
    raw.close()
    assert wait_until(lambda: h.node.link.bad_data > 0 and h.node.link.foreign >= 20, 10)
    h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.11, time.monotonic_ns()))
    assert wait_until(lambda: _first_with_roll(peer, 0.11) is not None, 10)   # still working
    assert h.node.callback_errors == 0


def test_contractflight_bridge_process_serves_and_stops_cleanly_on_sigterm():
    from schemas.stack import ZenohConfig
    from services.runtime.bus import Bus
    from services.runtime.session import open_session
    from tests.procs import free_endpoint, spawn, stop

    port, ep = free_udp_port(), free_endpoint()
    status: list[VehicleStatus] = []
    with open_session(ZenohConfig(listen=[ep], shm=False)) as session, PeerAutopilot(port) as peer:
        bus = Bus(session, "bproc", shm=False)
        bus.subscribe(VehicleStatus, status.append)
        pub = bus.publisher(AttitudeSetpoint)
        proc = spawn("bridge", "--config", "deploy/bridge.toml", "--url", f"udpin:127.0.0.1:{port}",
                     "--connect", ep, "--vehicle", "bproc")
        try:
            assert wait_until(lambda: status and status[-1].autopilot == "px4", 30)
            token = declare_alive(session, "bproc", "mpc")             # kept: a dropped token is undeclared
            peer.fly()
            assert wait_until(lambda: status[-1].armed, 10)

            def streamed() -> bool:
                """A setpoint each try, until the producer's token has reached the bridge and one went out."""
                pub.put(_setpoint(0.09, time.monotonic_ns() + 20 * MS))
                return _first_with_roll(peer, 0.09) is not None
            assert wait_until(streamed, 10)
            token.undeclare()
        finally:
            rc, _took = stop(proc, timeout_s=10)
        bus.close()
    assert rc == 0                                            # SIGTERM: a clean exit, not a kill

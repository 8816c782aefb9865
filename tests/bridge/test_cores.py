"""The bridge's cores without sockets: U clamp and mapping, LET, failsafe, clock offset,
COMMAND_ACK tracking, mode numbers, URLs and key files."""
from __future__ import annotations

import math

import pytest
from scipy.spatial.transform import Rotation

from bridge.clock_offset import ClockOffset
from bridge.commands import CommandTracker, arm_command, set_mode_command
from bridge.config import FailsafeConfig, LinkConfig, SetpointConfig
from bridge.failsafe import LEVEL_HOVER, NONE, REQUEST_SAFE_MODE, Failsafe
from bridge.let_scheduler import LetScheduler
from bridge.link import LinkError, MavLink, mavlink, parse_url
from bridge.setpoint_map import RejectedSetpoint, SetpointMapper

MS = 1_000_000


def test_quaternion_is_zyx_euler_body_to_ned_and_thrust_is_tilt_compensated():
    cfg = SetpointConfig(hover_thrust=0.4)
    m = SetpointMapper(cfg).map(0.2, -0.1, 1.0, yaw_rad=0.5)
    w, x, y, z = m.q_wxyz
    yaw, pitch, roll = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")
    assert (roll, pitch, yaw) == pytest.approx((0.2, -0.1, 0.5), abs=1e-9)
    g = cfg.gravity_mps2
    assert m.thrust == pytest.approx(0.4 * (g + 1.0) / (g * math.cos(0.2) * math.cos(-0.1)))
    assert m.type_mask == 0b111                  # body rates ignored, attitude + thrust used
    assert SetpointMapper(cfg).map(0.0, 0.0, 0.0).thrust == pytest.approx(0.4)


def test_setpoints_are_clamped_to_u_and_non_finite_ones_rejected_and_counted():
    cfg = SetpointConfig()
    mapper = SetpointMapper(cfg)
    m = mapper.map(1.0, -1.0, 50.0)
    assert m.roll_rad == pytest.approx(math.radians(30)) and m.pitch_rad == pytest.approx(-math.radians(30))
    assert m.thrust_accel_mps2 == cfg.thrust_accel_max_mps2 and m.thrust <= cfg.thrust_max
    low = mapper.map(0.0, 0.0, -100.0)
    assert low.thrust_accel_mps2 == cfg.thrust_accel_min_mps2
    assert low.thrust == pytest.approx(cfg.hover_thrust * (cfg.gravity_mps2 - 5.0) / cfg.gravity_mps2)
    assert SetpointMapper(SetpointConfig(thrust_accel_min_mps2=-9.8)).map(0.0, 0.0, -9.8).thrust == cfg.thrust_min
    assert mapper.clamped == 2
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)):
        with pytest.raises(RejectedSetpoint):
            mapper.map(*bad)
    assert mapper.rejected == 3


def test_ardupilot_climb_rate_semantics_half_is_hold():
    cfg = SetpointConfig(ardupilot_climb_gain_s=0.5, ardupilot_speed_up_mps=2.5, ardupilot_speed_dn_mps=1.5)
    climb = SetpointMapper.for_autopilot(cfg, "ardupilot")
    assert climb.semantics == "climb_rate"
    assert climb.map(0.0, 0.0, 0.0).thrust == pytest.approx(0.5)
    assert climb.map(0.0, 0.0, 2.0).thrust == pytest.approx(0.5 + 1.0 / 5.0)   # +1 m/s of 2.5
    assert climb.map(0.0, 0.0, -2.0).thrust == pytest.approx(0.5 - 1.0 / 3.0)  # -1 m/s of 1.5
    assert climb.level_hover().thrust == 0.5
    thrust = SetpointMapper.for_autopilot(SetpointConfig(ardupilot_thrust="thrust", hover_thrust=0.3), "ardupilot")
    assert thrust.map(0.0, 0.0, 0.0).thrust == pytest.approx(0.3)


def test_let_applies_at_the_instant_never_earlier_and_late_ones_at_once():
    s = LetScheduler()
    assert s.offer("a", 100 * MS, 70 * MS) is None
    assert s.offer("b", 150 * MS, 120 * MS) is None
    assert s.next_due_ns() == 100 * MS
    assert s.pop_due(99 * MS) is None and s.current is None
    a = s.pop_due(100 * MS)
    assert a is not None and a.value == "a" and a.applied_ns == a.apply_at_ns and not a.late
    late = s.offer("c", 140 * MS, 145 * MS)              # its instant passed: at once, counted
    assert late is not None and late.value == "c" and late.late and s.late == 1
    b = s.pop_due(150 * MS)
    assert b is not None and b.value == "b"
    assert s.offer("old", 120 * MS, 160 * MS) is None     # older than the one in force
    assert s.out_of_order == 1 and s.current is not None and s.current.value == "b"
    s.reset()                                            # failsafe recovery: nothing in force, any instant
    assert s.current is None and s.offer("new", 10 * MS, 10 * MS) is not None


def test_let_several_due_at_once_newest_wins_rest_counted():
    s = LetScheduler()
    for i in range(3):
        s.offer(i, (10 + i) * MS, 0)
    newest = s.pop_due(20 * MS)
    assert newest is not None and newest.value == 2 and s.superseded == 2


def test_failsafe_stale_then_safe_mode_once_latched_until_reset():
    f = Failsafe(FailsafeConfig(stale_after_s=0.25, safe_mode_after_s=1.0, critical_services=[]))
    assert f.update(10 * 1000 * MS) == NONE                  # no setpoint ever: nothing to go stale
    f.on_setpoint(0)
    assert f.update(250 * MS) == NONE
    assert f.update(251 * MS) == LEVEL_HOVER and f.reason == "stale_setpoint"
    f.on_setpoint(300 * MS)                                 # a new setpoint does not recover
    assert f.update(1251 * MS) == REQUEST_SAFE_MODE
    assert f.update(1300 * MS) == LEVEL_HOVER and f.active
    assert f.reset() == (True, "failsafe stale_setpoint cleared")
    assert f.update(5000 * MS) == NONE


def test_failsafe_on_a_critical_service_that_was_alive_going_away():
    f = Failsafe(FailsafeConfig(critical_services=["mpc", "vo"]))
    f.on_liveliness("camera", False)
    f.on_liveliness("vo", False)                            # never seen alive: not a death
    assert f.update(0) == NONE
    f.on_liveliness("mpc", True)
    f.on_liveliness("mpc", False)
    assert f.update(1) == LEVEL_HOVER and f.reason == "dead:mpc"
    assert f.reset()[0] is False                           # still dead
    assert f.reset(force=True)[0] is True and not f.active


def test_clock_offset_one_way_minimum_and_timesync_and_reboot():
    c = ClockOffset(window_s=10.0)
    true_off = 5_000 * MS
    for i, lat in enumerate((3 * MS, 1 * MS, 2 * MS)):
        remote = i * 10 * MS
        c.one_way(remote, remote + true_off + lat)
    assert c.offset_ns() == true_off + 1 * MS and c.source == "one_way"
    c.timesync(remote_ns=100 * MS, sent_ns=100 * MS + true_off - 2 * MS, received_ns=100 * MS + true_off + 2 * MS)
    assert c.offset_ns() == true_off and c.source == "timesync"
    assert c.to_stack(200 * MS, arrival_ns=150 * MS) == 150 * MS   # never after arrival
    c.one_way(0, 10_000 * MS)                                      # remote went back 100 ms: no reboot
    assert c.resets == 0
    c.one_way(0, 20_000 * MS)
    c.one_way(5 * MS, 30_000 * MS)
    assert c.resets == 0
    c2 = ClockOffset()
    c2.one_way(10_000 * MS, 10_001 * MS)
    c2.one_way(0, 10_002 * MS)                                     # 10 s back: a reboot
    assert c2.resets == 1 and c2.offset_ns() == 10_002 * MS


def test_command_tracker_ack_retry_timeout_and_queue():
    t = CommandTracker(timeout_s=0.1, retries=1)
    got = []
    first = t.start(arm_command(True), 0, lambda ok, text: got.append((ok, text)))
    assert len(first) == 1
    assert t.start(arm_command(False), 0, lambda ok, text: got.append((ok, text))) == []   # queued
    assert t.due(50 * MS) == []
    resend = t.due(100 * MS)
    assert len(resend) == 1 and resend[0].confirmation == 1
    nxt = t.due(200 * MS)                                  # second timeout: fails, next goes out
    assert got == [(False, "arm: no COMMAND_ACK after 2 tries")] and nxt[0].cmd.label == "disarm"
    t.on_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED, 210 * MS)
    assert got[-1] == (False, "disarm: MAV_RESULT_DENIED") and not t.pending


def test_set_mode_commands_of_both_autopilots():
    assert set_mode_command("px4", "AUTO.LAND").params[:3] == (1.0, 4.0, 6.0)
    assert set_mode_command("ardupilot", "LAND").params[:2] == (1.0, 9.0)


def test_urls_and_signing_key_files(tmp_path):
    assert parse_url("udpin:0.0.0.0:14540") == ("udpin:0.0.0.0:14540", None)
    assert parse_url("/dev/ttyACM0:921600") == ("/dev/ttyACM0", 921600)
    assert parse_url("/dev/ttyUSB0") == ("/dev/ttyUSB0", 57600)
    assert parse_url("inproc:v1-fcu") == ("inproc:v1-fcu", None)
    with pytest.raises(LinkError, match="inproc needs a name"):
        MavLink(LinkConfig(url="inproc:"), print)
    with pytest.raises(LinkError, match="missing"):          # the key's error names the file
        MavLink(LinkConfig(url="udpout:127.0.0.1:9", signing_key_file=str(tmp_path / "missing")), print)

"""The bridge node in lockstep against a scripted autopilot peer over an in-process MAVLink
pipe (tests/bridge/lockstep_harness.py): LET timing, the 50 Hz stream, the admission
window, frame_seq order, the failsafe and its bounds, commands and their ACKs, offboard
entry, parameter sync, telemetry stamps, malformed input and signing. Stack time is the
stepped clock, so every instant is asserted exactly."""
from __future__ import annotations

import math
import os
from typing import Any

import msgspec
import pytest

from bridge.config import SetpointConfig
from bridge.link import mavlink
from schemas.mavlink_protocol import custom_mode
from schemas.messages import ImuSample, RangeSample
from tests.bridge.lockstep_harness import MS, LockstepBridge, lockstep_bridge, lockstep_config

TICK = 20 * MS        # the 50 Hz stream period


def _q_roll(m: Any) -> float:
    return 2.0 * math.atan2(m.q[1], m.q[0])


def _targets(h: LockstepBridge, since_ns: int = 0) -> list[tuple[int, Any]]:
    return [(t, m) for t, m in h.peer.messages("SET_ATTITUDE_TARGET") if t >= since_ns]


def _offboard_armed(h: LockstepBridge, producer: bool = True) -> None:
    """Peer in OFFBOARD and armed (the producer 'mpc' declared alive unless told)."""
    if producer:
        h.stack.bus.declare_alive("mpc")
    h.peer.custom_mode, h.peer.armed = custom_mode("px4", "OFFBOARD"), True
    h.peer.heartbeat()
    h.run_for(0.01)


def test_discovery_asks_for_stream_rates_reads_hover_thrust_and_heartbeats():
    with lockstep_bridge(params={"MPC_THR_HOVER": 0.42}) as h:
        assert h.node.fcu.personality == "px4" and h.last_status().autopilot == "px4"
        asked = {int(m.param1): m.param2 for _, m in h.peer.messages("COMMAND_LONG")
                 if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
        assert asked == {mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 5000.0,            # [us]: 200 Hz
                         mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10000.0,
                         mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 50000.0, mavlink.MAVLINK_MSG_ID_SYS_STATUS: 500000.0}
        assert h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(0.42)
        h.run_for(0.5)
        hb = [(t, m) for t, m in h.peer.messages("HEARTBEAT") if m.get_srcComponent() == 191]  # ours: 1 Hz
        assert [t for t, _ in hb] == [TICK, TICK + 1000 * MS] and hb[0][1].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert [t for t, _ in h.peer.messages("TIMESYNC")] == [200 * MS, 1200 * MS]   # 1 s period from discovery


def test_setpoint_goes_out_exactly_at_apply_at_with_its_quaternion_and_thrust():
    with lockstep_bridge(flying=True) as h:
        cfg = h.node.fcu.mapper.cfg
        for k in range(5):
            roll, at = 0.01 * (k + 1), h.now_ns() + 30 * MS + k * MS
            h.put(roll, at, thrust_accel=0.5, pitch=-0.02)
            h.run_for(0.029)
            assert all(abs(_q_roll(m) - roll) > 1e-6 for _, m in _targets(h))   # not before its instant
            h.run_for(0.03)
            t, m = next((t, m) for t, m in _targets(h) if abs(_q_roll(m) - roll) < 1e-3)
            assert t == at
        expected = (math.cos(0.025) * math.cos(-0.01), math.sin(0.025) * math.cos(-0.01))
        assert (m.q[0], m.q[1]) == pytest.approx(expected, abs=1e-4)
        g = cfg.gravity_mps2
        tilt = math.cos(0.05) * math.cos(-0.02)
        assert m.thrust == pytest.approx(cfg.hover_thrust * (g + 0.5) / (g * tilt), rel=1e-6)   # tilt-compensated
        assert m.type_mask == 0b111
        assert h.node.sched.late == 0


def test_setpoint_in_force_is_streamed_at_50hz_between_mpc_outputs():
    with lockstep_bridge(flying=True) as h:
        h.put(0.05, h.now_ns())
        h.run_for(0.001)
        t0 = h.now_ns()
        h.run_for(0.2)
        ticks = [t for t, _ in _targets(h, t0)]
        assert len(ticks) == 10 and all(b - a == TICK for a, b in zip(ticks, ticks[1:], strict=False))
        assert all(abs(_q_roll(m) - 0.05) < 1e-6 for _, m in _targets(h, t0))   # float32 on the wire


def test_admission_window_late_within_budget_at_once_older_or_too_far_ahead_dropped():
    with lockstep_bridge(flying=True) as h:
        now = h.now_ns()
        h.put(0.07, now - 20 * MS)                                       # late, inside the 50 ms budget
        h.run_for(0.0)
        assert _targets(h)[-1][0] == now and abs(_q_roll(_targets(h)[-1][1]) - 0.07) < 1e-6
        assert h.node.sched.late == 1
        h.put(0.08, h.now_ns() - 51 * MS)                                # older than the budget
        h.put(0.09, h.now_ns() + 121 * MS)                               # beyond max delta 100 + margin 20 ms
        h.put(0.10, h.now_ns() + 120 * MS)                               # just inside
        h.run_for(0.2)
        rolls = {round(_q_roll(m), 3) for _, m in _targets(h)}
        assert 0.08 not in rolls and 0.09 not in rolls and 0.10 in rolls
        a = h.node.admission
        assert (a.too_late, a.too_early) == (1, 1)
        assert h.last_status().rejected_setpoints == 2 and h.last_status().late_setpoints == 1


def test_frame_seq_must_increase_until_the_producer_restarts():
    with lockstep_bridge(flying=True) as h:
        h.put(0.01, h.now_ns(), frame_seq=5)
        h.put(0.02, h.now_ns(), frame_seq=5)                             # a duplicate
        h.put(0.03, h.now_ns(), frame_seq=4)                             # an older frame
        h.run_for(0.05)
        assert h.node.admission.out_of_sequence == 2
        h.producer_token.undeclare()
        token = h.stack.bus.declare_alive("mpc")                        # the producer (re)starts
        h.run_for(0.0)
        h.put(0.04, h.now_ns(), frame_seq=1)
        h.run_for(0.05)
        assert abs(_q_roll(_targets(h)[-1][1]) - 0.04) < 1e-6 and h.node.admission.out_of_sequence == 2
        token.undeclare()


def test_nan_setpoint_is_rejected_counted_and_never_sent():
    with lockstep_bridge() as h:
        h.put(0.03, h.now_ns())
        h.put(math.nan, h.now_ns())
        h.put(0.0, h.now_ns(), thrust_accel=math.inf)
        h.run_for(0.2)
        assert h.node.fcu.mapper.rejected == 2 and h.last_status().rejected_setpoints == 2
        assert all(all(math.isfinite(c) for c in m.q) and math.isfinite(m.thrust) for _, m in _targets(h))
        assert h.node.health.last_error.startswith("setpoint")


def test_stale_timer_runs_on_applied_setpoints_then_level_hover_then_safe_mode_once():
    cfg = lockstep_config(stale_after_s=0.25, safe_mode_after_s=0.5)
    with lockstep_bridge(cfg, follow_modes=False) as h:
        _offboard_armed(h)
        for _ in range(5):
            h.put(0.2, h.now_ns())
            h.run_for(0.02)
        t_last = h.now_ns() - 20 * MS                                    # the last applied setpoint
        h.put(0.2, t_last + 300 * MS - 20 * MS, frame_seq=99)           # queued: does not refresh the timer
        h.run_until(lambda: h.node.failsafe.active, 1.0)
        t_fs = h.node.failsafe.since_ns
        assert t_fs is not None and h.node.failsafe.reason == "stale_setpoint"
        assert t_fs == ((t_last + 250 * MS) // TICK + 1) * TICK          # the first tick with an age > 0.25 s
        h.run_for(1.0)
        modes = [(t, m) for t, m in h.peer.messages("COMMAND_LONG") if m.command == mavlink.MAV_CMD_DO_SET_MODE]
        assert len(modes) == 1 and (modes[0][1].param2, modes[0][1].param3) == (4.0, 6.0)   # AUTO.LAND, once
        assert modes[0][0] == t_fs + 500 * MS                            # safe_mode_after_s
        hover = [m for t, m in _targets(h, t_fs)]
        assert hover and all(abs(m.q[1]) < 1e-12 and abs(m.q[2]) < 1e-12 for m in hover)
        assert all(m.thrust == pytest.approx(h.node.fcu.mapper.cfg.hover_thrust) for m in hover)
        h.put(0.2, h.now_ns())                                           # no automatic recovery
        h.run_for(0.1)
        assert h.last_status().failsafe == "stale_setpoint" and "AUTO.LAND" in h.last_status().message
        assert h.command("reset_failsafe").ok
        h.run_for(0.3)
        assert h.last_status().failsafe == ""
        assert all(abs(_q_roll(m)) < 1e-12 for _, m in _targets(h, h.now_ns() - 200 * MS))  # old one not resumed


def test_level_hover_is_bounded_then_the_stream_stops():
    cfg = lockstep_config(stale_after_s=0.25, safe_mode_after_s=0.5, level_hover_max_s=2.0)
    with lockstep_bridge(cfg, follow_modes=False) as h:                 # the autopilot stays in OFFBOARD
        _offboard_armed(h)
        h.put(0.1, h.now_ns())
        h.run_until(lambda: h.node.failsafe.active, 1.0)
        t_fs = h.node.failsafe.since_ns
        assert t_fs is not None
        h.run_for(3.0)
        assert _targets(h)[-1][0] == t_fs + 2000 * MS                    # level_hover_max_s, then nothing


def test_critical_service_loss_fails_safe_at_once_and_arm_is_refused_while_latched():
    cfg = lockstep_config(critical_services=["mpc"], stale_after_s=5.0)
    with lockstep_bridge(cfg) as h:
        token = h.stack.bus.declare_alive("mpc")
        h.run_for(0.3)
        assert h.last_status().failsafe == ""
        token.undeclare()
        t0 = h.now_ns()
        h.run_for(0.0)
        assert h.node.failsafe.reason == "dead:mpc" and h.node.failsafe.since_ns == t0
        r = h.command("arm")
        assert not r.ok and "failsafe dead:mpc latched" in r.message and not h.peer.armed
        assert not h.command("reset_failsafe").ok                       # still dead
        assert h.command("reset_failsafe", "force").ok
        assert h.command("arm").ok and h.peer.armed


def test_commands_report_the_ack_and_retry_with_confirmation_at_each_timeout():
    with lockstep_bridge(ack_result=mavlink.MAV_RESULT_DENIED) as h:
        r = h.command("arm")
        assert not r.ok and "DENIED" in r.message
        h.peer.ack_result = mavlink.MAV_RESULT_ACCEPTED
        r = h.command("land")
        assert r.ok and "land" in r.message
        h.peer.ack_result = None                                          # the autopilot stops answering
        t0 = h.now_ns()
        r = h.command("disarm")
        assert not r.ok and "no COMMAND_ACK after 3 tries" in r.message
        tries = [(t, m) for t, m in h.peer.messages("COMMAND_LONG")
                 if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 0.0]
        assert [m.confirmation for _, m in tries] == [0, 1, 2]
        assert tries[0][0] == t0
        gaps = [b - a for (a, _), (b, _) in zip(tries, tries[1:], strict=False)]
        assert gaps == [1000 * MS, 1000 * MS]                             # command_timeout_s
        assert not h.command("fly_to_the_moon").ok


def test_px4_offboard_entry_prestreams_then_waits_for_the_reported_mode():
    with lockstep_bridge() as h:
        t0 = h.now_ns()
        r = h.command("offboard")
        assert r.ok and "reported" in r.message
        mode_cmd = [(t, m) for t, m in h.peer.messages("COMMAND_LONG") if m.command == mavlink.MAV_CMD_DO_SET_MODE]
        first_sp = _targets(h, t0)[0][0]
        assert first_sp - t0 <= TICK                                      # the pre-stream starts at the next tick
        assert mode_cmd[0][0] == first_sp + 1200 * MS                     # offboard_prestream_s of stream first
        assert h.node.fcu.ap.mode == "OFFBOARD"                           # replied once the HEARTBEAT said so
        assert all(m.thrust == 0.0 for _, m in _targets(h, t0))           # disarmed: idle, no lift


def test_offboard_fails_when_the_mode_is_never_reported_or_refused():
    with lockstep_bridge(follow_modes=False) as h:
        t0 = h.now_ns()
        r = h.command("offboard", timeout_s=10)
        assert not r.ok and "still reports POSCTL" in r.message
        assert h.now_ns() - t0 >= 1200 * MS + 3000 * MS                  # prestream + confirm timeout
    with lockstep_bridge(ack_result=mavlink.MAV_RESULT_DENIED) as h:
        r = h.command("offboard")
        assert not r.ok and "DENIED" in r.message and not h.node.fcu.offboard.entering


def test_no_thrust_to_an_armed_vehicle_without_a_live_producer():
    with lockstep_bridge() as h:
        _offboard_armed(h, producer=False)
        t0 = h.now_ns()
        h.run_for(0.1)
        assert _targets(h, t0) and all(m.thrust == 0.0 for _, m in _targets(h, t0))   # idle, not hover
        h.peer.custom_mode = custom_mode("px4", "POSCTL")
        h.peer.heartbeat()
        h.run_for(0.01)
        r = h.command("offboard")
        assert not r.ok and "producer 'mpc' is not alive" in r.message
        token = h.stack.bus.declare_alive("mpc")
        h.run_for(0.0)
        h.peer.custom_mode = custom_mode("px4", "OFFBOARD")
        h.peer.heartbeat()
        h.run_for(0.01)
        t1 = h.now_ns()
        h.run_for(0.1)
        assert _targets(h, t1) and all(m.thrust == 0.0 for _, m in _targets(h, t1))  # no setpoint yet: idle
        token.undeclare()


def test_ardupilot_guid_options_set_to_thrust_and_confirmed_or_refused():
    cfg = lockstep_config()
    sp = SetpointConfig(ardupilot_thrust="thrust", ardupilot_set_guid_options=True)
    with lockstep_bridge(msgspec.structs.replace(cfg, setpoint=sp), autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                         mode="STABILIZE", params={"GUID_OPTIONS": 1.0, "MOT_THST_HOVER": 0.35}) as h:
        sets = [m for _, m in h.peer.messages("PARAM_SET")]
        assert len(sets) == 1 and sets[0].param_id == "GUID_OPTIONS" and sets[0].param_value == 9.0
        assert h.peer.params["GUID_OPTIONS"] == 9.0
        assert h.node.fcu.mapper.semantics == "thrust" and h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(0.35)
    with lockstep_bridge(cfg, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mode="STABILIZE",
                         params={"GUID_OPTIONS": 8.0}) as h:                  # configured climb_rate, bit set
        assert not h.peer.messages("PARAM_SET")                               # never written by default
        assert h.node.fcu.mapper.semantics == "climb_rate"                    # never follows the bit silently
        assert "GUID_OPTIONS = 8" in h.last_status().message                  # refused, and says why
        r = h.command("offboard")
        assert not r.ok and "ardupilot_thrust = 'climb_rate'" in r.message and not _targets(h)


def test_telemetry_is_stamped_on_the_stack_clock_exactly():
    with lockstep_bridge() as h:
        imu: list[ImuSample] = []
        rng: list[RangeSample] = []
        h.stack.tap(ImuSample, imu.append)
        h.stack.tap(RangeSample, rng.append)
        boot = h.now_ns() - 7_000 * MS                                   # the autopilot booted 7 s before
        sent = []
        for i in range(40):
            t = h.now_ns()
            sent.append(t)
            h.peer.send(mavlink.MAVLink_highres_imu_message((t - boot) // 1000, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03,
                                                            0, 0, 0, 1013.0, 0, 0, 25.0, 0b111111))
            if i % 5 == 0:
                h.peer.send(mavlink.MAVLink_distance_sensor_message((t - boot) // MS, 5, 1000, 123, 0, 0, 25, 255))
            h.run_for(0.005)
        assert len(imu) == 40 and len(rng) == 8
        assert [m.stamp_ns for m in imu] == sent                         # zero latency: stamp = send instant
        assert imu[-1].accel_mps2 == pytest.approx((0.1, -0.2, -9.8)) and imu[-1].gyro_radps[2] == pytest.approx(0.03)
        assert rng[-1].distance_m == pytest.approx(1.23) and rng[-1].max_m == pytest.approx(10.0)


def test_malformed_bytes_and_unknown_messages_on_the_pipe_are_counted_not_fatal():
    with lockstep_bridge(flying=True) as h:
        good = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 1))
        unknown = bytearray(good)
        unknown[7:10] = (60000).to_bytes(3, "little")
        end = h.peer.end                                                   # the autopilot end of the pipe
        for blob in [os.urandom(200), b"\xfd" * 30, good[:6], good[:-2] + b"\x00\x00", bytes(unknown)] * 4:
            end.send(blob)
        h.run_for(0.05)
        assert h.node.link.bad_data > 0
        h.put(0.11, h.now_ns())
        h.run_for(0.05)
        assert abs(_q_roll(_targets(h)[-1][1]) - 0.11) < 1e-6
        assert h.node.callback_errors == 0


def test_signing_on_the_pipe_signed_bridge_accepted_unsigned_rejected(tmp_path):
    key = "c0ffee" * 10 + "abcd"
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(key + "\n")
    cfg = lockstep_config()
    signed = msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, signing_key_file=str(key_file)))
    with lockstep_bridge(signed, key=key, flying=True) as h:
        assert h.node.fcu.personality == "px4"
        h.put(0.05, h.now_ns())
        h.run_for(0.2)
        assert len(_targets(h)) >= 10 and h.peer.bad_data == 0
        assert all(m.get_signed() for _, m in h.peer.received)
        assert h.command("arm").ok and h.peer.armed
    with lockstep_bridge(cfg, key=key) as h:                                  # the bridge has no key
        h.put(0.05, h.now_ns())
        h.run_for(0.2)
        assert h.peer.received == [] and h.peer.bad_data > 0



def test_the_same_conversation_twice_is_bit_identical_at_identical_instants():
    def fly() -> list[tuple[int, bytes]]:
        with lockstep_bridge(params={"MPC_THR_HOVER": 0.42}) as h:
            h.stack.bus.declare_alive("mpc")
            assert h.command("offboard").ok and h.command("arm").ok
            for k in range(50):
                h.put(0.002 * k, h.now_ns() + (k % 7) * MS, thrust_accel=0.01 * k)
                h.run_for(0.02 + (k % 3) * 0.001)
            h.run_for(2.0)                                               # stale -> level hover -> safe mode
            assert h.node.failsafe.reason == "stale_setpoint"
            return [(t, bytes(m.get_msgbuf())) for t, m in h.peer.received]

    first = fly()
    assert len(first) > 200 and fly() == first

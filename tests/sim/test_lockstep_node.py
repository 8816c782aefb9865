"""The sim node in a lockstep stack: MAVLink over the in-process pipe (real MAVLink 2 bytes,
pymavlink on the companion end), time only the stack's stepped clock. Every timing here is
exact: the tests assert the mechanism (stream instants, the apply instant of a setpoint,
the offboard-loss switch), not the machine's speed."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from schemas.mavlink_protocol import custom_mode
from schemas.messages import GroundTruth
from tests.sim.lockstep_harness import MS, lockstep_sim, sim_stack

ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
S = 1_000_000_000


@pytest.mark.parametrize("personality,autopilot,mode", [
    ("px4", mavlink.MAV_AUTOPILOT_PX4, custom_mode("px4", "AUTO.LOITER")),
    ("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode("ardupilot", "STABILIZE")),
])
def test_heartbeat_every_second_of_stack_time_with_the_personality_autopilot(personality, autopilot, mode):
    with lockstep_sim(personality) as c:
        c.run_for(3.5)
        hbs = c.of("HEARTBEAT")
    assert [t for t, _ in hbs] == [0, 1 * S, 2 * S, 3 * S]
    for _, hb in hbs:
        assert hb.autopilot == autopilot and hb.type == mavlink.MAV_TYPE_HEXAROTOR
        assert hb.custom_mode == mode and hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_streams_go_out_on_the_physics_grid_at_their_rates_and_truth_is_published():
    with lockstep_sim("px4") as c:
        truth: list[GroundTruth] = []
        c.stack.tap(GroundTruth, truth.append)
        c.run_for(1.0)
        imu = [t for t, _ in c.of("HIGHRES_IMU")]
        pos = [t for t, _ in c.of("LOCAL_POSITION_NED")]
    assert imu == [k * 20 * MS for k in range(1, 51)]                 # 50 Hz from the first IMU sample
    assert len(pos) == 31 and all(t % (2 * MS) == 0 for t in pos)     # 30 Hz, sent on the 2 ms grid
    assert [m.stamp_ns for m in truth] == [k * 20 * MS for k in range(51)]   # truth_rate_hz 50


def test_set_message_interval_sets_the_exact_rate():
    with lockstep_sim("px4") as c:
        counts = {}
        for interval_us, label in ((100000, "10"), (-1, "off"), (5000, "200"), (0, "default")):
            assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE,
                             interval_us).result == ACCEPTED
            t0 = c.stack.now_ns()
            c.run_for(1.0)
            counts[label] = len([t for t, _ in c.of("ATTITUDE", since_ns=t0 + 1)])
    assert counts == {"10": 10, "off": 0, "200": 200, "default": 50}


def _px4_offboard(c) -> float:
    hover = c.param("MPC_THR_HOVER")
    c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)
    c.hold(hover, 0.0, 1.2)                                          # a stream, as the bridge sends
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == ACCEPTED
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    return hover


def test_px4_offboard_takeoff_holds_altitude_within_5cm():
    with lockstep_sim("px4") as c:
        hover = _px4_offboard(c)
        c.hold(hover, -1.0, 4.0)
        samples = c.hold(hover, -1.0, 2.0)
        assert c.sim.autopilot.mode.name == "OFFBOARD" and c.sim.autopilot.armed
    assert len(samples) == 100
    assert max(abs(z + 1.0) for _, z in samples) < 0.05


def test_px4_offboard_needs_a_setpoint_within_com_of_loss_t_as_real_px4():
    """commander's OffboardChecks: available iff the last setpoint is within COM_OF_LOSS_T
    (1 s); no minimum stream length (MAVSDK sends one setpoint, then switches)."""
    with lockstep_sim("px4") as c:
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == DENIED
        assert any("no offboard setpoint within 1 s" in m.text for _, m in c.of("STATUSTEXT"))
        c.attitude(0.0, 0.0, 0.0)
        c.run_for(1.1)                                   # older than COM_OF_LOSS_T
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == DENIED
        assert c.sim.autopilot.mode.name == "AUTO.LOITER"
        c.attitude(0.0, 0.0, 0.0)                        # one fresh setpoint is enough
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == ACCEPTED
        assert c.sim.autopilot.mode.name == "OFFBOARD"


def test_a_setpoint_acts_from_the_stack_instant_it_arrives_off_the_physics_grid():
    with lockstep_sim("px4") as c:
        hover = _px4_offboard(c)
        c.hold(hover, -1.0, 2.0)
        t_send = c.stack.now_ns() + 7 * MS + 333_333                  # between grid points
        c.stack.run_until(t_send)
        rate_before = c.sim.controller.rate_sp[0]
        c.attitude(0.3, 0.0, hover)
        c.stack.run_until(t_send)                                     # served at t_send, time does not move
        assert c.sim.now_ns == t_send
        assert c.sim.autopilot.active.received_ns == t_send
        assert c.sim.controller.rate_sp[0] > rate_before + 0.5        # the roll demand acts now


def test_px4_offboard_loss_switches_to_posctl_exactly_after_com_of_loss_t():
    with lockstep_sim("px4") as c:
        assert c.set_param("COM_OF_LOSS_T", 0.5) == pytest.approx(0.5)
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 20000)
        hover = _px4_offboard(c)
        c.hold(hover, -1.0, 3.0)
        t_last = c.sim.autopilot.active.received_ns
        c.run_for(1.0)
        switch = [t for t, hb in c.of("HEARTBEAT", since_ns=t_last) if hb.custom_mode != custom_mode("px4", "OFFBOARD")]
        modes = {hb.custom_mode for t, hb in c.of("HEARTBEAT", since_ns=switch[0])}
        assert c.sim.autopilot.failsafe == "offboard_lost" and c.sim.autopilot.armed
        z = c.sim.physics.p[2]
    # the first 4 ms control cycle more than COM_OF_LOSS_T after the last setpoint switches;
    # the next 20 ms heartbeat reports it
    t_cycle = (t_last + S // 2) // (4 * MS) * (4 * MS) + 4 * MS
    assert t_cycle < switch[0] <= t_cycle + 20 * MS
    assert modes == {custom_mode("px4", "POSCTL")}                   # COM_OBL_RC_ACT 0
    assert abs(z + 1.0) < 0.15                                        # it holds, it does not fall


def test_ardupilot_guided_nogps_climb_rate_takeoff_holds_altitude_within_5cm():
    with lockstep_sim("ardupilot") as c:
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 20).result == ACCEPTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        hover = c.param("MOT_THST_HOVER")
        c.hold(hover, -1.0, 4.0, ardupilot_climb=True)
        samples = c.hold(hover, -1.0, 2.0, ardupilot_climb=True)
        assert c.sim.autopilot.mode.name == "GUIDED_NOGPS"
    assert max(abs(z + 1.0) for _, z in samples) < 0.05


def test_ardupilot_guid_timeout_levels_and_holds_altitude():
    with lockstep_sim("ardupilot") as c:
        assert c.set_param("GUID_TIMEOUT", 0.5) == pytest.approx(0.5)
        c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)
        c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 20)
        c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        c.hold(0.5, -1.0, 3.0, ardupilot_climb=True)
        for _ in range(10):
            c.attitude(0.15, 0.0, 0.5)                                # leaning right, then silence
            c.run_for(0.02)
        t_last = c.sim.autopilot.active.received_ns
        c.stack.run_until(t_last + S // 2)             # an event instant: control cycles before it have run
        assert c.sim.now_ns == t_last + S // 2 and c.sim.autopilot.failsafe == ""
        c.stack.run_until(t_last + S // 2 + 20 * MS)   # the cycle at + 504 ms found the target stale
        assert c.sim.autopilot.failsafe == "guided_timeout" and c.sim.autopilot.mode.name == "GUIDED_NOGPS"
        c.run_for(1.5)
        st = c.sim.state()
        texts = [m.text for _, m in c.of("STATUSTEXT")]
    assert abs(st.q_wxyz[1]) < 0.02 and abs(st.q_wxyz[2]) < 0.02      # level again
    assert abs(st.position_ned_m[2] + 1.0) < 0.2
    assert any("timed out" in t for t in texts)


# -- robustness ------------------------------------------------------------------------------
def test_set_attitude_target_with_thrust_body_bit_is_applied_and_the_sim_keeps_running():
    with lockstep_sim("px4") as c:
        c.run_for(0.1)
        c.attitude(0.0, 0.0, 0.4, type_mask=0b00100111)              # bit 5: thrust in thrust_body
        c.run_for(0.5)
        assert c.sim.autopilot.accepted_setpoints == 1 and c.sim.autopilot.active.thrust == pytest.approx(0.4)
        assert c.node.ep.thrust_body_unreadable == 1 and c.node.ep.handler_errors == 0
        assert c.sim.now_ns == c.stack.now_ns() and len(c.of("HIGHRES_IMU", since_ns=101 * MS)) == 25


def test_command_long_with_nan_params_is_accepted_like_px4():
    nan = math.nan
    with lockstep_sim("px4") as c:
        c.hold(0.0, 0.0, 1.2)
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, nan, nan, nan, nan, nan)
        assert ack.result == ACCEPTED and c.sim.autopilot.mode.name == "OFFBOARD"
        ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, nan, nan, nan, nan, nan, nan)
        assert ack.result == ACCEPTED and c.sim.autopilot.armed
        assert c.node.ep.handler_errors == 0


def test_a_failing_handler_is_counted_raises_a_health_flag_and_the_physics_goes_on():
    with lockstep_sim("px4") as c:
        c.run_for(0.1)
        ep = c.node.ep

        def broken(msg, lp):
            raise AttributeError("injected handler fault")

        ep._handlers["TIMESYNC"] = broken                             # fault injection
        c.send(mavlink.MAVLink_timesync_message(0, 42))
        c.run_for(1.0)
        assert ep.handler_errors == 1
        assert "mavlink_handler_errors" in c.node.health.flags()
        assert c.sim.now_ns == c.stack.now_ns() == 1100 * MS
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED


def test_junk_bytes_on_the_pipe_are_dropped_and_counted():
    with lockstep_sim("px4") as c:
        good = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        frame = good.pack(c.mav)
        for blob in (bytes(range(256)), b"\xfd" * 40, frame[:-2] + b"\x00\x00"):
            c.send_bytes(blob)
        c.run_for(0.1)
        assert c.node.ep.bad_data > 0 and c.node.ep.handler_errors == 0
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED


def test_setup_failing_early_tears_down_without_attribute_errors():
    stack = sim_stack("px4", "--mavlink", "udp:127.0.0.1:14540")
    node = stack.nodes["sim"]
    node.teardown()                                                   # before setup ran at all
    with pytest.raises(ValueError, match="inproc:NAME"):
        stack.start()                                                 # fails in setup, torn down
    node.teardown()


def test_camera_frames_are_published_at_their_exposure_instants_of_stack_time():
    from schemas.messages import CameraFrame, CameraInfo
    stack = sim_stack("px4", camera=True)
    frames: list[tuple[int, CameraFrame]] = []
    infos: list[CameraInfo] = []
    stack.start()
    try:
        stack.tap("sim/camera", lambda f: frames.append((stack.now_ns(), f)))
        stack.tap("sim/camera_info", infos.append)
        stack.run_for(0.2)
    finally:
        stack.close()
    assert [(t, f.stamp_ns) for t, f in frames] == [(k * 50 * MS, k * 50 * MS) for k in range(1, 5)]
    assert [f.seq for _, f in frames] == [0, 1, 2, 3] and (frames[0][1].width, frames[0][1].height) == (640, 480)
    assert len(infos) == 1 and infos[0].width == 640


def test_the_same_lockstep_flight_twice_sends_bit_identical_telemetry():
    def fly() -> list[tuple[int, bytes]]:
        with lockstep_sim("px4") as c:
            hover = _px4_offboard(c)
            c.hold(hover, -1.0, 1.5)
            return [(t, m.get_msgbuf()) for t, m in c.received]

    first, second = fly(), fly()
    assert len(first) > 500 and first == second


def test_px4_nav_takeoff_climbs_mis_takeoff_alt_then_loiters_as_real_px4():
    """MAV_CMD_NAV_TAKEOFF with PX4's NaN altitude (MAVSDK's Action.takeoff): refused disarmed;
    armed: AUTO.TAKEOFF to MIS_TAKEOFF_ALT over the take-off point, then AUTO.LOITER holds it.
    SYS_STATUS's pre-arm bit says whether arming would pass."""
    nan = float("nan")
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    with lockstep_sim("px4") as c:
        c.run_for(1.0)
        assert c.latest("SYS_STATUS").onboard_control_sensors_health & prearm
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 6).result == ACCEPTED        # AUTO.LAND: no arming
        c.run_for(1.0)
        assert not c.latest("SYS_STATUS").onboard_control_sensors_health & prearm
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3).result == ACCEPTED        # AUTO.LOITER
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == DENIED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == ACCEPTED
        assert c.sim.autopilot.mode.name == "AUTO.TAKEOFF"
        c.run_for(8.0)
        assert c.sim.autopilot.mode.name == "AUTO.LOITER"
        assert any("Takeoff complete" in m.text for _, m in c.of("STATUSTEXT"))
        c.run_for(4.0)
        assert c.sim.state().position_ned_m[2] == pytest.approx(-2.5, abs=0.15)

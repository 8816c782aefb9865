"""Autopilot state machine and setpoint application, in simulated time (no sockets)."""
from __future__ import annotations

import math

import pytest

from schemas.mavlink_protocol import px4_custom_mode, px4_split
from services.sim.simulator import SimOptions, Simulator
from tests.sim.hover_client import hold_command


def _sim(personality: str = "px4") -> Simulator:
    return Simulator(options=SimOptions(personality=personality, camera_enabled=False, seed=2))


def _active(sim: Simulator):
    sp = sim.autopilot.active
    assert sp is not None, "no setpoint in force"
    return sp


def _hover_at(sim: Simulator, target_d: float, seconds: float) -> None:
    hover = sim.autopilot.hover_thrust
    for _ in range(int(seconds / 0.02)):
        t = sim.truth()
        r, p, thr = hold_command(t.position_ned_m, t.velocity_ned_mps, (0.0, 0.0, target_d), hover)
        sim.set_attitude_target(r, p, 0.0, thr)
        sim.step_to(sim.now_ns + 20_000_000)


def test_px4_custom_mode_layout_main_in_bits_16_to_23_sub_in_24_to_31():
    assert px4_custom_mode(6) == 6 << 16 == 393216
    assert px4_custom_mode(4, 3) == (4 << 16) | (3 << 24)
    assert px4_split(px4_custom_mode(4, 6)) == (4, 6)


def test_a_setpoint_acts_from_the_instant_it_is_received_between_control_cycles():
    sim = _sim()
    sim.start_offboard()
    _hover_at(sim, -1.0, 3.0)
    sim.step_to(sim.now_ns + 34_000_000)               # not a multiple of the 4 ms control tick
    t_rx = sim.now_ns
    assert t_rx % 4_000_000 != 0
    rate_before = sim.controller.rate_sp[0]
    assert sim.set_attitude_target(0.3, 0.0, 0.0, 0.6)
    assert _active(sim).received_ns == t_rx
    assert sim.controller.rate_sp[0] > rate_before + 0.5   # the roll demand jumps now, not at 36 ms
    assert _active(sim).thrust == 0.6


def test_ignored_fields_keep_the_previous_setpoint():
    sim = _sim()
    sim.start_offboard()
    sim.set_attitude_target(0.1, 0.0, 0.0, 0.4)
    q = _active(sim).q_wxyz
    assert sim.set_attitude_target_q(None, 0.7)                  # attitude ignored (type_mask bit 7)
    assert _active(sim).q_wxyz == q and _active(sim).thrust == 0.7
    assert sim.set_attitude_target_q(q, None)                    # thrust ignored (bit 6)
    assert _active(sim).thrust == 0.7


def test_nan_and_zero_quaternion_setpoints_are_rejected_and_counted():
    sim = _sim()
    assert not sim.set_attitude_target(float("nan"), 0.0, 0.0, 0.5)
    assert not sim.set_attitude_target_q((0.0, 0.0, 0.0, 0.0), 0.5)
    assert not sim.set_attitude_target_q((1.0, 0.0, 0.0, 0.0), float("inf"))
    assert sim.autopilot.rejected_setpoints == 3 and sim.autopilot.accepted_setpoints == 0


def test_px4_arming_in_offboard_needs_the_stream_and_disarm_in_air_needs_force():
    sim = _sim()
    assert not sim.set_mode("OFFBOARD").accepted
    sim.start_offboard()
    _hover_at(sim, -1.0, 3.0)
    assert not sim.arm(False).accepted                 # in the air
    assert sim.arm(False, force=True).accepted


def test_px4_offboard_loss_with_land_action_lands_and_disarms():
    sim = _sim()
    sim.autopilot.params.set("COM_OBL_RC_ACT", 4)
    sim.start_offboard()
    _hover_at(sim, -1.0, 3.0)
    sim.step_to(sim.now_ns + 1_100_000_000)            # silence > COM_OF_LOSS_T = 1 s
    assert sim.autopilot.mode.name == "AUTO.LAND" and sim.autopilot.failsafe == "offboard_lost"
    sim.step_to(sim.now_ns + 6_000_000_000)            # 1 m at 0.7 m/s, then COM_DISARM_LAND 2 s
    assert sim.state().on_ground and not sim.autopilot.armed


def test_ardupilot_climb_rate_thrust_semantics():
    sim = _sim("ardupilot")
    assert sim.set_mode("GUIDED_NOGPS").accepted and sim.arm().accepted
    for _ in range(150):                                # thrust 0.75 -> +1.25 m/s (WPNAV_SPEED_UP 2.5)
        sim.set_attitude_target(0.0, 0.0, 0.0, 0.75)
        sim.step_to(sim.now_ns + 20_000_000)
    assert -sim.physics.v[2] == pytest.approx(1.25, abs=0.05)
    z = []
    for _ in range(150):                                # 0.5 -> climb rate 0: altitude holds
        sim.set_attitude_target(0.0, 0.0, 0.0, 0.5)
        sim.step_to(sim.now_ns + 20_000_000)
        z.append(sim.physics.p[2])
    assert max(z[-50:]) - min(z[-50:]) < 0.02 and abs(sim.physics.v[2]) < 0.03


def test_ardupilot_thrust_is_thrust_with_guid_options_bit_3():
    sim = _sim("ardupilot")
    sim.start_offboard()                                # sets GUID_OPTIONS bit 3
    assert int(sim.autopilot.params["GUID_OPTIONS"]) & 8
    for _ in range(50):
        sim.set_attitude_target(0.0, 0.0, 0.0, 0.3)     # below hover (0.49): stays down
        sim.step_to(sim.now_ns + 20_000_000)
    assert sim.state().on_ground
    for _ in range(50):
        sim.set_attitude_target(0.0, 0.0, 0.0, 0.7)
        sim.step_to(sim.now_ns + 20_000_000)
    assert sim.physics.p[2] < -0.2                       # 0.7 normalised thrust climbs


def test_parameters_refuse_unknown_and_out_of_range_values():
    sim = _sim()
    p = sim.autopilot.params
    assert not p.set("NOPE", 1.0) and not p.set("MPC_THR_HOVER", 2.0) and not p.set("COM_OF_LOSS_T", math.nan)
    assert p.set("COM_OBL_RC_ACT", 4.4) and p["COM_OBL_RC_ACT"] == 4.0


def test_camera_frames_are_rendered_at_the_exposure_instants():
    sim = Simulator(options=SimOptions(camera_enabled=True, camera_rate_hz=20.0))
    sim.step_to(1_000_000_000)
    frames = sim.drain_frames()
    assert [f.stamp_ns for f in frames] == [k * 50_000_000 for k in range(1, 21)]
    info = sim.camera_info()
    assert info is not None and info.width == frames[0].width == 640

"""PX4 simulator API: the sensor codec against the conventions simulator_mavlink reads, the
airframe file against our rotors, and the lockstep rules on the pure core with an injected
wall clock (frames, answers, pacing, reply timeout, reconnection)."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from services.sim.physics import ROTOR_SPIN, rotor_positions
from services.sim.px4_airframe import airframe_script
from services.sim.px4_hil import (
    FIELDS_ACCEL,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    HilHome,
    field_ned_gauss,
    hil_gps,
    hil_sensor,
    motor_commands,
)
from services.sim.px4_lockstep import HilLockstep, Px4HilConfig
from services.sim.sensors import isa_pressure_hpa
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import VehicleConfig


def external_sim() -> Simulator:
    return Simulator(VehicleConfig(), SimOptions(motors="external", camera_enabled=False))


def parse(data: bytes) -> list:
    return mav.MAVLink(None).parse_buffer(data) or []


def test_mag_is_the_wmm_field_in_the_body_and_baro_the_isa() -> None:
    home = HilHome()
    field = field_ned_gauss(home)
    assert math.hypot(*field) == pytest.approx(home.field_gauss)
    assert math.degrees(math.atan2(field[1], field[0])) == pytest.approx(home.declination_deg)
    assert math.degrees(math.atan2(field[2], math.hypot(field[0], field[1]))) == pytest.approx(home.inclination_deg)
    sim = external_sim()
    sim.physics.reset((0.0, 0.0, -10.0), yaw_rad=math.pi / 2)
    msg = hil_sensor(4000, sim.state(), (0.1, 0.2, -9.8), (0.01, 0.02, 0.03), home, field)
    assert (msg.xacc, msg.yacc, msg.zacc) == pytest.approx((0.1, 0.2, -9.8))
    assert (msg.xgyro, msg.ygyro, msg.zgyro) == pytest.approx((0.01, 0.02, 0.03))
    assert (msg.xmag, msg.ymag, msg.zmag) == pytest.approx((field[1], -field[0], field[2]), abs=1e-6)   # nose east
    assert msg.pressure_alt == pytest.approx(home.alt_amsl_m + 10.0)
    assert msg.abs_pressure == pytest.approx(isa_pressure_hpa(home.alt_amsl_m + 10.0), rel=1e-6)
    assert isa_pressure_hpa(0.0) == 1013.25 and isa_pressure_hpa(1000.0) == pytest.approx(898.75, abs=0.05)
    assert msg.fields_updated == FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO and msg.id == 0


def test_gps_is_home_plus_the_ned_offset() -> None:
    sim = external_sim()
    home = HilHome()
    sim.physics.reset((111.32, 0.0, -5.0), velocity_ned_mps=(1.0, 1.0, -0.5))
    sim.physics.p = (111.32, 71.55, -5.0)
    msg = hil_gps(0, 0, sim.state(), home)
    assert msg.lat == pytest.approx(home.lat_deg * 1e7 + 10_000, abs=2)            # 111.32 m north = 0.001 deg
    assert msg.lon == pytest.approx(home.lon_deg * 1e7 + 10_000, abs=3)            # 71.55 m east at lat 50
    assert msg.alt == round((home.alt_amsl_m + 5.0) * 1000)
    assert (msg.vn, msg.ve, msg.vd, msg.vel) == (100, 100, -50, 141)
    assert msg.cog == 4500 and msg.fix_type == 3


def test_actuator_controls_drive_the_rotors_only_when_armed() -> None:
    controls = [0.5, 0.6, 1.2, -0.1, float("nan"), 0.7] + [0.0] * 10
    assert motor_commands(mav.MAVLink_hil_actuator_controls_message(0, controls, 0, 1)) == [0.0] * 6
    armed = mav.MAVLink_hil_actuator_controls_message(0, controls, 128 | 1, 1)
    assert motor_commands(armed) == pytest.approx([0.5, 0.6, 1.0, 0.0, 0.0, 0.7])


def test_airframe_states_our_rotors() -> None:
    v = VehicleConfig()
    text = airframe_script(v)
    for i, ((x, y), s) in enumerate(zip(rotor_positions(v.airframe.arm_length_m), ROTOR_SPIN, strict=True)):
        assert f"CA_ROTOR{i}_PX {x:.6f}" in text and f"CA_ROTOR{i}_PY {y:.6f}" in text
        assert f"CA_ROTOR{i}_KM {s * v.airframe.yaw_moment_per_thrust_m:.6f}" in text
        assert f"PWM_MAIN_FUNC{i + 1} {101 + i}" in text
    assert "CA_ROTOR_COUNT 6" in text and "THR_MDL_FAC 1.0" in text and "MPC_THR_HOVER 0.4903" in text


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def answer(core: HilLockstep, cmd: float = 0.7) -> bytes | None:
    m = mav.MAVLink_hil_actuator_controls_message(0, [cmd] * 6 + [0.0] * 10, 128, 1)
    return core.on_input(m.pack(mav.MAVLink(None)))


def sensor_times(data: bytes | None) -> list[int]:
    return [m.time_usec for m in parse(data or b"") if m.get_type() == "HIL_SENSOR"]


def test_lockstep_paces_until_px4_answers_then_goes_one_frame_per_answer() -> None:
    wall = FakeWall()
    sim = external_sim()
    core = HilLockstep(sim, Px4HilConfig(), wall_s=wall)
    assert core.wake_in_s(wall()) is None                       # nobody connected
    assert sensor_times(core.on_connect()) == [4000]            # first frame at one period
    assert core.wake_in_s(wall()) == pytest.approx(0.004)       # paced: the next at +4 ms of wall
    assert core.on_idle(wall()) is None
    wall.t += 0.004
    assert sensor_times(core.on_idle(wall())) == [8000] and sim.now_ns == 4_000_000
    reply = answer(core)                                        # PX4 answers the frame at 8 ms...
    assert reply is None and core.lockstepped                   # ...but its wall instant is 4 ms away
    wall.t += 0.004
    assert sensor_times(core.on_idle(wall())) == [12000]
    assert sim._cmds == pytest.approx([0.7] * 6)                # its motors held over the step
    wall.t += 0.010                                             # PX4 was slow: the frame goes on its answer
    assert sensor_times(answer(core, 0.6)) == [16000] and core.unanswered == 0


def test_an_unanswered_frame_goes_after_the_reply_timeout_and_is_counted() -> None:
    wall = FakeWall()
    core = HilLockstep(external_sim(), Px4HilConfig(reply_timeout_s=0.5), wall_s=wall)
    core.on_connect()
    wall.t += 0.004
    assert sensor_times(answer(core)) == [8000]                 # answered and due: sent at t0 + 4 ms
    wall.t += 0.1                                               # PX4 does not answer it
    assert core.wake_in_s(wall()) == pytest.approx(0.4) and core.on_idle(wall()) is None
    wall.t += 0.4
    assert sensor_times(core.on_idle(wall())) == [12000] and core.unanswered == 1
    assert core.slips == 1                                      # 0.5 s behind the wall: pacing restarted


def test_gps_and_range_rates_and_a_reconnection_restarts_the_firmware_clock() -> None:
    wall = FakeWall()
    sim = external_sim()
    core = HilLockstep(sim, Px4HilConfig(), wall_s=wall)
    out: list[bytes | None] = [core.on_connect()]
    for _ in range(249):
        wall.t += 0.004
        out.append(answer(core))
    kinds = [m.get_type() for d in out for m in parse(d or b"")]
    # 0..996 ms: GPS at 0, 100, ..., 900 ms; range on its 50 ms cadence from its first reading (50 ms): 19
    assert kinds.count("HIL_SENSOR") == 250 and kinds.count("HIL_GPS") == 10 and kinds.count("DISTANCE_SENSOR") == 19
    core.on_disconnect()
    assert core.wake_in_s(wall()) is None
    assert sensor_times(core.on_connect()) == [4000] and sim.now_ns == 996_000_000

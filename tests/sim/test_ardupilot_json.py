"""ArduPilot JSON physics interface: the codec read the way SIM_JSON.cpp reads it, the hexa-X
motor map against ArduPilot's own mixing factors, and the lockstep rules (step, resend,
restart) on the pure core."""
from __future__ import annotations

import math
import re
import struct
from typing import Any

import pytest

from services.sim.ardupilot_json import (
    ARDUCOPTER_HEXA_X_MOTOR,
    MAGIC_16,
    MAGIC_32,
    ServoPacket,
    encode_servo_packet,
    motor_commands,
    parse_servo_packet,
    state_line,
)
from services.sim.ardupilot_lockstep import JsonLockstep
from services.sim.physics import HexrotorPhysics
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import VehicleConfig

#: SIM_JSON.h keytable: (section, key, kind)
KEYTABLE = [("", "timestamp", "d"), ("imu", "gyro", "v3"), ("imu", "accel_body", "v3"), ("", "position", "v3"),
            ("", "quaternion", "v4"), ("", "velocity", "v3"), ("", "rng_1", "d")]
NUM = r"([-+0-9.eEnNaif]+)"


def sim_json_parse(buffer: bytes | None) -> dict[str, Any]:
    """SIM_JSON::recv_fdm + parse_sensors: newlines become NULs, the line between the last
    two NULs is parsed; each key is found with strstr (section first) and its value read
    right after `key":` with atof / sscanf("[%f, %f, %f]")."""
    assert buffer is not None, "the sim sent no state"
    text = buffer.replace(b"\n", b"\0")
    p2 = text.rfind(b"\0")
    assert p2 > 0, "a state must end with a newline"
    p1 = text.rfind(b"\0", 0, p2)
    assert p1 >= 0, "a state must start with a newline"
    line = text[p1 + 1:p2].decode()
    out: dict[str, Any] = {}   # a float or a tuple of floats per key
    for section, key, kind in KEYTABLE:
        at = line.find(section) + len(section) + 1
        k = line.find(key, at)
        if k < 0:
            continue
        value = line[k + len(key) + 2:]
        if kind == "d":
            d = re.match(NUM, value)
            assert d, f"{key}: atof would read nothing from {value[:40]!r}"
            out[key] = float(d.group(1))
        else:
            n = 3 if kind == "v3" else 4
            m = re.match(r"\[" + r",\s*".join([NUM] * n) + r"\]", value)
            assert m, f"{key}: sscanf would fail on {value[:40]!r}"
            out[key] = tuple(float(x) for x in m.groups())
    return out


def external_sim(**kw) -> Simulator:
    return Simulator(VehicleConfig(), SimOptions(motors="external", camera_enabled=False, **kw))


def test_servo_packet_round_trip_and_junk() -> None:
    p16 = ServoPacket(1200, 7, tuple(range(1000, 1016)))
    data = encode_servo_packet(p16)
    assert struct.unpack_from("<H", data)[0] == MAGIC_16 and len(data) == 8 + 32
    assert parse_servo_packet(data) == p16
    p32 = ServoPacket(400, 2**32 - 1, tuple(range(1000, 1032)))
    data32 = encode_servo_packet(p32)
    assert struct.unpack_from("<H", data32)[0] == MAGIC_32 and parse_servo_packet(data32) == p32
    assert parse_servo_packet(data[:-2]) is None                       # short
    assert parse_servo_packet(b"\x00\x01" + data[2:]) is None          # wrong magic
    assert parse_servo_packet(b"") is None


def test_state_line_reads_back_through_the_sim_json_rules() -> None:
    sim = external_sim()
    sim.physics.reset((1.5, -2.25, -3.0), yaw_rad=0.3, velocity_ned_mps=(0.5, -0.25, 0.125))
    imu = sim.sample_imu()
    line = state_line(12.345678901, sim.state(), imu, 2.5)
    got = sim_json_parse(b"junk of an earlier partial line" + line)
    assert got["timestamp"] == pytest.approx(12.345678901, abs=1e-9)
    assert got["gyro"] == pytest.approx(imu.gyro_radps, rel=1e-8)
    assert got["accel_body"] == pytest.approx(imu.accel_mps2, rel=1e-8)
    assert got["position"] == pytest.approx((1.5, -2.25, -3.0))
    assert got["velocity"] == pytest.approx((0.5, -0.25, 0.125))
    assert got["quaternion"] == pytest.approx(sim.state().q_wxyz, rel=1e-8)
    assert got["rng_1"] == 2.5
    assert math.isnan(sim_json_parse(state_line(0.0, sim.state(), imu, float("nan")))["rng_1"])
    assert "rng_1" not in sim_json_parse(state_line(0.0, sim.state(), imu, None))


def ardupilot_hexa_x_factors() -> list[tuple[float, float, float]]:
    """(roll, pitch, yaw) factor of ArduPilot motors 1..6 (AP_MotorsMatrix setup_hexa_matrix
    X: angle [deg], yaw factor CW = -1, CCW = +1; roll = cos(angle + 90), pitch = cos(angle))."""
    motors = [(90, -1), (-90, 1), (-30, -1), (150, 1), (30, 1), (-150, -1)]
    return [(math.cos(math.radians(a + 90)), math.cos(math.radians(a)), y) for a, y in motors]


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_arducopter_mixing_produces_the_torque_it_asks_for(axis: int) -> None:
    """PWM = hover + ArduPilot's factor of one axis on each motor: our physics feels a torque
    about exactly that axis, positive (roll right, pitch up, yaw right in FRD)."""
    factors = ardupilot_hexa_x_factors()
    pwm = [1700 + round(100 * f[axis]) for f in factors] + [1000] * 10
    cmds = motor_commands(tuple(pwm))
    phys = HexrotorPhysics(VehicleConfig().airframe)
    for _ in range(200):   # rotors settle on the commands (0.4 s >> 30 ms)
        thrust, tau = phys._update_rotors(0.002, cmds)
    assert tau[axis] > 0.01
    for other in {0, 1, 2} - {axis}:
        assert abs(tau[other]) < 1e-6 * max(1.0, abs(tau[axis])) + 1e-9


def test_motor_map_is_a_permutation_and_the_esc_is_linear() -> None:
    assert sorted(ARDUCOPTER_HEXA_X_MOTOR) == [1, 2, 3, 4, 5, 6]
    pwm = (1100, 1200, 1300, 1400, 1500, 1600) + (0,) * 10
    assert motor_commands(pwm) == pytest.approx([0.5, 0.1, 0.4, 0.6, 0.2, 0.3])
    assert motor_commands((0,) * 6 + (1000,) * 10) == [0.0] * 6         # not armed: 0 PWM
    assert motor_commands((2200,) * 16) == [1.0] * 6                   # clipped


def frame(count: int, pwm: int = 1000, rate: int = 400) -> bytes:
    return encode_servo_packet(ServoPacket(rate, count, (pwm,) * 6 + (1000,) * 10))


def test_lockstep_steps_one_frame_per_packet_and_resends_without_stepping() -> None:
    sim = external_sim()
    core = JsonLockstep(sim)
    first = sim_json_parse(core.on_input(frame(0)))
    assert first["timestamp"] == 0.0 and sim.now_ns == 0
    for k in range(1, 401):
        reply = core.on_input(frame(k, rate=400))
    assert sim.now_ns == 400 * 2_500_000
    assert sim_json_parse(reply)["timestamp"] == pytest.approx(1.0, abs=1e-9)
    again = core.on_input(frame(400))
    assert again == reply and sim.now_ns == 1_000_000_000 and core.resends == 1
    core.on_input(frame(401, rate=1200))
    assert sim.now_ns == 1_000_000_000 + 833_333
    core.on_input(frame(405, rate=1200))
    assert core.skipped == 3
    assert core.on_input(b"not a servo packet") is None and core.rejected == 1


def test_lockstep_restart_keeps_the_world_and_restarts_the_firmware_clock() -> None:
    sim = external_sim()
    core = JsonLockstep(sim)
    for k in range(0, 801):
        core.on_input(frame(k, pwm=1900))
    flying = sim.state()
    assert flying.position_ned_m[2] < -0.5   # full-ish throttle climbs
    reply = sim_json_parse(core.on_input(frame(0)))   # firmware rebooted
    assert core.restarts == 1 and reply["timestamp"] == 0.0
    assert sim.state().position_ned_m == flying.position_ned_m
    reply = sim_json_parse(core.on_input(frame(1)))
    assert reply["timestamp"] == pytest.approx(0.0025, abs=1e-9)


def test_hover_throttle_of_the_param_file_balances_gravity() -> None:
    """MOT_THST_HOVER 0.506 of deploy/sitl/fil-ardupilot.parm through ArduCopter's output path
    (AP_MotorsMulticopter: compensation gain 1 / (lift_max * air density ratio), thrust curve
    with lift_max, voltage scale 1 / (V / MOT_BAT_VOLT_MAX); SPIN_MIN 0.15, SPIN_MAX 0.95, expo
    0.65) at CMAC's 584 m and 12.6 V is the rotor speed whose thrust is the weight, within 1 %."""
    expo, smin, smax, throttle = 0.65, 0.15, 0.95, 0.506
    v = 12.6 / 12.8
    lift_max = v * (1 - expo) + expo * v * v
    density = (1.0 - 2.25577e-5 * 584.0) ** 4.25588                    # ISA density ratio
    thrust = throttle / (lift_max * density)                           # motors' throttle_thrust
    a = ((expo - 1) + math.sqrt((1 - expo) ** 2 + 4 * expo * lift_max * thrust)) / (2 * expo) / v
    u = smin + (smax - smin) * a
    af = VehicleConfig().airframe
    assert 6 * af.rotor_thrust_max_n * u * u == pytest.approx(af.mass_kg * 9.80665, rel=0.01)

"""ArduPilot SITL's JSON physics interface, a pure codec (libraries/SITL/SIM_JSON.cpp).

ArduPilot -> physics, one UDP datagram per firmware frame, little endian:
    uint16 magic (18458: 16 channels, 29569: 32 channels), uint16 frame_rate [Hz],
    uint32 frame_count, uint16 pwm[16 | 32] [us]
Physics -> ArduPilot, one line of JSON framed by "\\n" on both sides:
    {"timestamp":s,"imu":{"gyro":[p,q,r],"accel_body":[x,y,z]},"position":[n,e,d],
     "velocity":[n,e,d],"quaternion":[w,x,y,z],"rng_1":m}
SIM_JSON's parser is not a JSON parser: it finds each key with strstr and reads the value
right after `key":` (so no blank after the colon) with atof / sscanf("[%f, %f, %f]").
timestamp is the physics time of the state [s] (its differences set ArduPilot's clock);
gyro [rad/s] and accel_body (specific force, level at rest (0, 0, -g)) [m/s^2] are body
FRD; position [m] (from home) and velocity [m/s] NED; quaternion body FRD -> NED;
rng_1 [m] is read by RNGFND1_TYPE = 100 ("NaN" = no return: atof reads it, as Python's json does).

Motors: ArduCopter HEXA / X (AP_MotorsMatrix::setup_hexa_matrix, FRAME_CLASS 2, FRAME_TYPE
1) drives SERVOn = motor n, at angles (clockwise from forward) and spins
    M1 90 CW, M2 -90 CCW, M3 -30 CW, M4 150 CCW, M5 30 CCW, M6 -150 CW.
Our rotors (physics.rotor_positions, ROTOR_SPIN) are at 30, 90, 150, -150, -90, -30 deg
with spin +1 (reaction torque +z body, ArduPilot's CCW, yaw factor +1), -1, +1, -1, +1, -1,
so rotor i is driven by ArduPilot motor ARDUCOPTER_HEXA_X_MOTOR[i] = (5, 1, 4, 6, 2, 3):
the same positions and spin directions, nothing mirrored. An ESC maps PWM linearly to
rotor speed: command = (pwm - pwm_min) / (pwm_max - pwm_min), clipped to [0, 1].
"""
from __future__ import annotations

import math
import struct

import msgspec

from schemas.messages import ImuSample
from services.sim.physics import BodyState

MAGIC_16 = 18458
MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_PWM16 = struct.Struct("<16H")
_PWM32 = struct.Struct("<32H")

#: ArduCopter hexa X motor number (1-based SERVOn) driving each of our rotors, in our order
ARDUCOPTER_HEXA_X_MOTOR = (5, 1, 4, 6, 2, 3)


class ServoPacket(msgspec.Struct, frozen=True):
    """One firmware frame: frame_rate [Hz] (the physics step it asks for), frame_count
    (increments per frame, restarts at 0 with the firmware), pwm [us] per servo channel."""

    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | None:
    """The packet in ``data``, or None when it is not one (wrong magic or size)."""
    if len(data) < _HEADER.size:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    body = {MAGIC_16: _PWM16, MAGIC_32: _PWM32}.get(magic)
    if body is None or len(data) != _HEADER.size + body.size:
        return None
    return ServoPacket(rate, count, body.unpack_from(data, _HEADER.size))


def encode_servo_packet(p: ServoPacket) -> bytes:
    """The firmware's side of the packet (for tests and a firmware stand-in)."""
    body = _PWM16 if len(p.pwm_us) == 16 else _PWM32
    magic = MAGIC_16 if body is _PWM16 else MAGIC_32
    return _HEADER.pack(magic, p.frame_rate_hz, p.frame_count) + body.pack(*p.pwm_us)


def motor_commands(pwm_us: tuple[int, ...], pwm_min_us: float = 1000.0, pwm_max_us: float = 2000.0,
                   motor_of_rotor: tuple[int, ...] = ARDUCOPTER_HEXA_X_MOTOR) -> list[float]:
    """Our six rotor commands [0, 1] from the servo PWMs (module doc: motor map, ESC)."""
    span = pwm_max_us - pwm_min_us
    out = []
    for m in motor_of_rotor:
        u = (pwm_us[m - 1] - pwm_min_us) / span
        out.append(0.0 if u < 0.0 else (1.0 if u > 1.0 else u))
    return out


def _vec(v) -> str:
    return "[" + ",".join(f"{float(x):.9g}" for x in v) + "]"


def state_line(timestamp_s: float, state: BodyState, imu: ImuSample, range_m: float | None) -> bytes:
    """The JSON state ArduPilot reads (module doc), framed by newlines."""
    rng = "" if range_m is None else f',"rng_1":{"NaN" if math.isnan(range_m) else f"{range_m:.6g}"}'
    return ("\n{" f'"timestamp":{timestamp_s:.9f},'
            f'"imu":{{"gyro":{_vec(imu.gyro_radps)},"accel_body":{_vec(imu.accel_mps2)}}},'
            f'"position":{_vec(state.position_ned_m)},"velocity":{_vec(state.velocity_ned_mps)},'
            f'"quaternion":{_vec(state.q_wxyz)}{rng}' "}\n").encode()

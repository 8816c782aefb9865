"""The vehicle file (TOML in deploy/vehicles/): airframe, motors, drag, wind, inner-loop
gains and sensors of the simulated hexrotor, one msgspec Struct per section.

Load with ``load_vehicle(path)``; ``VehicleConfig()`` is the default ~1.5 kg hexrotor
(the same numbers as deploy/vehicles/hexrotor.toml).
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated

import msgspec
from msgspec import Meta

from schemas.stack import load_toml_struct

Pos = Annotated[float, Meta(gt=0.0)]
NonNeg = Annotated[float, Meta(ge=0.0)]
GRAVITY_MPS2 = 9.80665


class AirframeConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Rigid body and rotors (hexrotor in X configuration, body FRD).

    mass_kg: total mass [kg]. inertia_kgm2: principal moments (Ixx, Iyy, Izz) [kg m^2].
    arm_length_m: rotor hub distance from the centre [m]; rotors at 30 + 60 k deg.
    rotor_thrust_max_n: thrust of one rotor at full command [N] (T = k_T omega^2).
    rotor_speed_max_radps: rotor speed at full command [rad/s].
    yaw_moment_per_thrust_m: reaction torque per unit thrust k_M / k_T [m].
    motor_time_constant_s: first-order lag of rotor speed to its command [s].
    motor_idle_cmd: command floor while armed (rotors spin at idle) [0..1].
    drag_linear_nspm: linear air drag coefficient [N/(m/s)].
    drag_quadratic_ns2pm2: quadratic air drag coefficient [N/(m/s)^2].
    angular_drag_nmspr: rotational damping [N m / (rad/s)].
    """

    mass_kg: Pos = 1.5
    inertia_kgm2: tuple[float, float, float] = (0.029, 0.029, 0.055)
    arm_length_m: Pos = 0.25
    rotor_thrust_max_n: Pos = 5.0
    rotor_speed_max_radps: Pos = 1100.0
    yaw_moment_per_thrust_m: Pos = 0.016
    motor_time_constant_s: Pos = 0.03
    motor_idle_cmd: Annotated[float, Meta(ge=0.0, le=0.5)] = 0.05
    drag_linear_nspm: NonNeg = 0.05
    drag_quadratic_ns2pm2: NonNeg = 0.02
    angular_drag_nmspr: NonNeg = 0.002

    def hover_thrust(self) -> float:
        """Normalised collective thrust (0..1) that balances gravity: m g / (6 T_max)."""
        return self.mass_kg * GRAVITY_MPS2 / (6.0 * self.rotor_thrust_max_n)


class WindConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Mean wind plus a bounded Ornstein-Uhlenbeck gust per axis (NED).

    mean_ned_mps: steady wind [m/s]. gust_std_mps: stationary std of the gust [m/s].
    gust_time_constant_s: correlation time of the OU process [s].
    gust_max_mps: gusts clipped to +-this per axis [m/s]. update_period_s: the gust is
    resampled at this period and held between (gusts are slow) [s].
    """

    mean_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_mps: NonNeg = 0.0
    gust_time_constant_s: Pos = 2.0
    gust_max_mps: NonNeg = 3.0
    update_period_s: Pos = 0.02


class AttitudeGains(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Inner loops (like PX4 mc_att_control + mc_rate_control).

    attitude_p_per_s: quaternion-error P gain (roll, pitch, yaw) [1/s].
    rate_p_per_s, rate_i_per_s2, rate_d: body-rate PID producing angular acceleration
    (roll, pitch, yaw) [(rad/s^2)/(rad/s)], [(rad/s^2)/rad], [(rad/s^2)/(rad/s^2)].
    rate_i_limit_radps2: anti-windup clamp of the integrator output [rad/s^2].
    rate_max_radps: body-rate setpoint limit (roll, pitch, yaw) [rad/s].
    tilt_max_rad: tilt setpoints beyond this are scaled back [rad].
    """

    attitude_p_per_s: tuple[float, float, float] = (6.5, 6.5, 2.8)
    rate_p_per_s: tuple[float, float, float] = (18.0, 18.0, 8.0)
    rate_i_per_s2: tuple[float, float, float] = (8.0, 8.0, 4.0)
    rate_d: tuple[float, float, float] = (0.25, 0.25, 0.0)
    rate_i_limit_radps2: Pos = 8.0
    rate_max_radps: tuple[float, float, float] = (3.8, 3.8, 3.5)
    tilt_max_rad: Pos = 0.7


class HoldGains(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The autopilot's own position/altitude hold and land (used by failsafes, hold
    modes and ArduPilot's climb-rate mode). A cascaded P (position) / PI (velocity).

    pos_p_per_s: horizontal and vertical position P [1/s]. vel_p_per_s: velocity P [1/s].
    vel_i_per_s2: vertical velocity I [1/s^2]. land_speed_mps: descent speed in LAND [m/s].
    tilt_max_rad: tilt limit of the hold controller [rad].
    """

    pos_p_horizontal_per_s: Pos = 0.95
    pos_p_vertical_per_s: Pos = 1.0
    vel_p_horizontal_per_s: Pos = 1.8
    vel_p_vertical_per_s: Pos = 4.0
    vel_i_vertical_per_s2: NonNeg = 2.0
    land_speed_mps: Pos = 0.7
    tilt_max_rad: Pos = 0.35


class ImuConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Accelerometer and gyro: white noise per sample plus a bias random walk.

    rate_hz: sample rate [Hz] (the simulator rounds to a multiple of the control tick).
    accel_noise_mps2, gyro_noise_radps: white-noise std of one sample [m/s^2], [rad/s].
    accel_bias_walk_mps2_sqrt_s, gyro_bias_walk_radps_sqrt_s: bias random-walk intensity
    [m/s^2/sqrt(s)], [rad/s/sqrt(s)]. accel_bias_init_mps2, gyro_bias_init_radps: std of
    the turn-on bias [m/s^2], [rad/s].
    """

    rate_hz: Pos = 250.0
    accel_noise_mps2: NonNeg = 0.05
    gyro_noise_radps: NonNeg = 0.004
    accel_bias_walk_mps2_sqrt_s: NonNeg = 0.001
    gyro_bias_walk_radps_sqrt_s: NonNeg = 0.0001
    accel_bias_init_mps2: NonNeg = 0.02
    gyro_bias_init_radps: NonNeg = 0.002


class RangeFinderConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Downward range finder along body +z.

    rate_hz [Hz]; noise_m: std of one reading [m]; min_m / max_m: valid range [m]
    (NaN outside); max_tilt_rad: no return beyond this tilt [rad].
    """

    rate_hz: Pos = 20.0
    noise_m: NonNeg = 0.005
    min_m: NonNeg = 0.05
    max_m: Pos = 10.0
    max_tilt_rad: Pos = 0.8


class VehicleConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The whole vehicle file. name: label shown in logs.

    physics_rate_hz: RK4 rate [Hz] (>= 500); control_rate_hz: attitude loop [Hz], an
    integer divisor of physics_rate_hz (>= 250). ground_d_m: ground plane height in NED [m].
    """

    name: str = "hexrotor"
    physics_rate_hz: Annotated[float, Meta(ge=500.0)] = 500.0
    control_rate_hz: Annotated[float, Meta(ge=250.0)] = 250.0
    ground_d_m: float = 0.0
    airframe: AirframeConfig = msgspec.field(default_factory=AirframeConfig)
    wind: WindConfig = msgspec.field(default_factory=WindConfig)
    attitude: AttitudeGains = msgspec.field(default_factory=AttitudeGains)
    hold: HoldGains = msgspec.field(default_factory=HoldGains)
    imu: ImuConfig = msgspec.field(default_factory=ImuConfig)
    range_finder: RangeFinderConfig = msgspec.field(default_factory=RangeFinderConfig)

    def __post_init__(self) -> None:
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_rate_hz {self.physics_rate_hz} must be an integer multiple of "
                f"control_rate_hz {self.control_rate_hz}")


#: resolved by schemas.resources (the shipped copy when no such file is in the cwd)
DEFAULT_VEHICLE_FILE = "deploy/vehicles/hexrotor.toml"


def load_vehicle(path: str | Path = DEFAULT_VEHICLE_FILE) -> VehicleConfig:
    """Read a vehicle TOML file; errors name the file and the field."""
    return load_toml_struct(path, VehicleConfig)

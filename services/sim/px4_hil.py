"""PX4's simulator MAVLink API, the sensor side as a pure codec (src/modules/simulation/
simulator_mavlink/SimulatorMavlink.cpp): what our physics sends PX4 SITL, and what
PX4 sends back.

To PX4 (all MAVLink 2, system 1 component 51, as a simulator):
- HIL_SENSOR (id 0 drives PX4's lockstep clock: time_usec becomes its CLOCK_MONOTONIC):
  accel = specific force [m/s^2] and gyro [rad/s] in body FRD, mag [gauss] in body,
  abs_pressure [hPa] and temperature [degC] of the ISA at our altitude, pressure_alt [m];
  fields_updated = accel | gyro | mag | baro (0b111, 0b111000, 0b111000000, 0b1101000000000).
- HIL_GPS: lat/lon [1e-7 deg] of home + our NED offset (flat earth), alt [mm AMSL],
  eph/epv [cm], vel/vn/ve/vd [cm/s], cog [cdeg], fix 3, satellites.
- DISTANCE_SENSOR: our range finder [cm], orientation 25 (down).
From PX4: HIL_ACTUATOR_CONTROLS, controls[i] = actuator_outputs_sim: a motor in [0, 1]
(pwm_out_sim scales a non-reversible motor so), all 0 unless mode has the armed flag (128).
In gazebo-classic's convention, which PX4's airframes are tuned for, a motor's control is
its rotor speed fraction: our physics' command, output i = CA_ROTORi = our rotor i.

The magnetic field is PX4's own World Magnetic Model table (lib/world_magnetic_model,
WMM-2020) at a grid node, so that EKF2's strength / inclination / declination checks agree
exactly: the default home is lat 50, lon 10 (declination 3.920 deg, inclination 65.864 deg,
0.49153 gauss).
"""
from __future__ import annotations

import math

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mav  # common is its subset: one dialect loaded

from schemas.frames import rotate_inverse
from services.sim.physics import BodyState
from services.sim.sensors import isa_pressure_hpa

FIELDS_ACCEL, FIELDS_GYRO, FIELDS_MAG, FIELDS_BARO = 0b111, 0b111000, 0b111000000, 0b1101000000000
EARTH_RADIUS_M = 6_378_137.0
MOTORS_ARMED_FLAG = 128


class HilHome(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Where the world's origin is and its magnetic field (PX4's WMM table there).

    lat_deg / lon_deg [deg], alt_amsl_m [m]; declination_deg / inclination_deg [deg] and
    field_gauss [gauss] of the field at home (defaults: PX4's table at lat 50, lon 10).
    """

    lat_deg: float = 50.0
    lon_deg: float = 10.0
    alt_amsl_m: float = 100.0
    declination_deg: float = 719 * 0.00545143529
    inclination_deg: float = 24404 * 0.00269892697
    field_gauss: float = 24073 * 2.04183477e-5


def field_ned_gauss(home: HilHome) -> tuple[float, float, float]:
    """Earth's field in NED: horizontal B cos(I) along the declination, B sin(I) down."""
    d, i = math.radians(home.declination_deg), math.radians(home.inclination_deg)
    h = home.field_gauss * math.cos(i)
    return (h * math.cos(d), h * math.sin(d), home.field_gauss * math.sin(i))


def hil_sensor(time_us: int, state: BodyState, accel: tuple, gyro: tuple, home: HilHome,
               field_ned: tuple[float, float, float]) -> mav.MAVLink_hil_sensor_message:
    """HIL_SENSOR of IMU 0 with mag and baro (module doc)."""
    mag = rotate_inverse(state.q_wxyz, field_ned)
    alt = home.alt_amsl_m - state.position_ned_m[2]
    return mav.MAVLink_hil_sensor_message(
        time_us, *accel, *gyro, *mag, isa_pressure_hpa(alt), 0.0, alt, 15.0 - 0.0065 * alt,
        FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO, 0)


def hil_gps(time_us: int, utc_us: int, state: BodyState, home: HilHome) -> mav.MAVLink_hil_gps_message:
    """HIL_GPS of the true position and velocity (module doc); time_usec is UTC."""
    n, e, d = state.position_ned_m
    vn, ve, vd = state.velocity_ned_mps
    lat = home.lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    ground = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0)) if ground > 0.05 else 65535
    return mav.MAVLink_hil_gps_message(
        utc_us, 3, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((home.alt_amsl_m - d) * 1000.0)),
        30, 40, int(round(ground * 100.0)), int(round(vn * 100.0)), int(round(ve * 100.0)), int(round(vd * 100.0)),
        cog % 36000 if cog != 65535 else cog, 12, 0)


def distance_sensor(time_boot_ms: int, distance_m: float, min_m: float,
                    max_m: float) -> mav.MAVLink_distance_sensor_message:
    """DISTANCE_SENSOR pointing down (orientation 25); no return reads max + 1 cm."""
    cm = int(round(max_m * 100.0)) + 1 if math.isnan(distance_m) else int(round(distance_m * 100.0))
    return mav.MAVLink_distance_sensor_message(
        time_boot_ms & 0xFFFFFFFF, int(round(min_m * 100.0)), int(round(max_m * 100.0)), min(cm, 65535),
        mav.MAV_DISTANCE_SENSOR_LASER, 0, mav.MAV_SENSOR_ROTATION_PITCH_270, 0)


def motor_commands(msg: mav.MAVLink_hil_actuator_controls_message, n: int = 6) -> list[float]:
    """Our rotor commands from HIL_ACTUATOR_CONTROLS: controls[0:n] clipped to [0, 1] when
    armed (mode & 128), else all 0 (module doc)."""
    if not msg.mode & MOTORS_ARMED_FLAG:
        return [0.0] * n
    out = []
    for u in msg.controls[:n]:
        out.append(0.0 if not (u > 0.0) else (1.0 if u > 1.0 else float(u)))
    return out

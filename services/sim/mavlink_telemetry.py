"""Telemetry messages of the sim's autopilot, built from the Simulator with pymavlink's
encoders (MAVLink 2, common + ardupilotmega dialect). One builder per message id; the
endpoint schedules them per link at the intervals SET_MESSAGE_INTERVAL sets.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from schemas.frames import to_euler
from services.sim.sensors import isa_pressure_hpa
from services.sim.simulator import Simulator

#: default stream intervals [Hz] of each personality (PX4 "onboard"/ArduPilot SRx-like)
DEFAULT_RATES_HZ = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mav.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}

#: SYS_STATUS sensor bits: 3D gyro, accel, absolute pressure, motor outputs, rate/attitude
#: stabilisation, z/altitude control, xy position control, AHRS.
SENSOR_BITS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
               | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
               | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
               | mav.MAV_SYS_STATUS_AHRS)


def heartbeat(sim: Simulator):
    """HEARTBEAT: MAV_TYPE_HEXAROTOR, the personality's autopilot id and custom_mode."""
    ap = sim.autopilot
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    if ap.armed:
        base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if ap.mode.behaviour in ("attitude", "position", "land"):
        base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    autopilot = ap.p.mav_autopilot
    status = mav.MAV_STATE_ACTIVE if ap.armed else mav.MAV_STATE_STANDBY
    if ap.failsafe:
        status = mav.MAV_STATE_CRITICAL
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_HEXAROTOR, autopilot, base, ap.mode.custom_mode, status, 3)


def sys_status(sim: Simulator):
    """SYS_STATUS. Geofence "healthy" (no breach) although none is present: ground stations
    read a missing health bit as a fence breach. The pre-arm bit is healthy while arming
    would pass (MAVSDK's is_armable, as PX4's commander reports it)."""
    ap = sim.autopilot
    bits = SENSOR_BITS | mav.MAV_SYS_STATUS_PREARM_CHECK
    health = SENSOR_BITS | mav.MAV_SYS_STATUS_GEOFENCE
    if ap.armed or ap.arming_refusal(sim.now_ns) is None:
        health |= mav.MAV_SYS_STATUS_PREARM_CHECK
    return mav.MAVLink_sys_status_message(bits, bits, health, 150, 16200, -1, 100, 0, 0, 0, 0, 0, 0)


def highres_imu(sim: Simulator):
    s = sim.imu()
    if s is None:
        return None
    a, g = s.accel_mps2, s.gyro_radps
    alt = -sim.physics.p[2]
    pressure_hpa = isa_pressure_hpa(alt)
    fields = 0b111111 | (1 << 9) | (1 << 11) | (1 << 12)             # acc, gyro, abs p, alt, temp
    return mav.MAVLink_highres_imu_message(s.stamp_ns // 1000, a[0], a[1], a[2], g[0], g[1], g[2],
                                           0.0, 0.0, 0.0, pressure_hpa, 0.0, alt, 25.0, fields, 0)


def attitude(sim: Simulator):
    r, p, y = to_euler(sim.physics.q)
    w = sim.physics.w
    return mav.MAVLink_attitude_message(sim.now_ns // 1_000_000, r, p, y, w[0], w[1], w[2])


def attitude_quaternion(sim: Simulator):
    q, w = sim.physics.q, sim.physics.w
    return mav.MAVLink_attitude_quaternion_message(sim.now_ns // 1_000_000, q[0], q[1], q[2], q[3],
                                                   w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0])


def local_position_ned(sim: Simulator):
    p, v = sim.physics.p, sim.physics.v
    return mav.MAVLink_local_position_ned_message(sim.now_ns // 1_000_000, p[0], p[1], p[2], v[0], v[1], v[2])


def distance_sensor(sim: Simulator):
    r = sim.range()
    if r is None:
        return None
    cm = int(r.max_m * 100) + 1 if math.isnan(r.distance_m) else int(round(r.distance_m * 100))
    return mav.MAVLink_distance_sensor_message(
        r.stamp_ns // 1_000_000, int(r.min_m * 100), int(r.max_m * 100), max(0, min(cm, 65535)),
        mav.MAV_DISTANCE_SENSOR_LASER, 0, mav.MAV_SENSOR_ROTATION_PITCH_270, 255,
        0.0, 0.0, [0.0, 0.0, 0.0, 0.0], 0 if math.isnan(r.distance_m) else 100)


def extended_sys_state(sim: Simulator):
    st = sim.physics
    landed = mav.MAV_LANDED_STATE_ON_GROUND if st.on_ground else mav.MAV_LANDED_STATE_IN_AIR
    return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)


BUILDERS = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mav.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mav.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
    mav.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR: distance_sensor,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
}


def autopilot_version(sim: Simulator):
    """AUTOPILOT_VERSION (answer to REQUEST_AUTOPILOT_CAPABILITIES / REQUEST_MESSAGE)."""
    caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
    version = sim.autopilot.p.flight_sw_version
    return mav.MAVLink_autopilot_version_message(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                 0, 0, 0, [0] * 18)

"""Forged MAVLink frames for the probes: unsigned, signed with a wrong key and the largest
signing timestamp (poisoning: pymavlink's own check would record that timestamp before it
checks the signature), with any source ids."""
from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from schemas.frames import from_euler  # noqa: E402
from tests.faults.score import MARKER_YAW_RAD  # noqa: E402

FORCE_MAGIC = 21196
MAX_TIMESTAMP = (1 << 48) - 2
WRONG_KEY = bytes(range(32))


def packer(sysid: int, compid: int, key: bytes | None = None, link_id: int = 0,
           timestamp: int | None = None) -> mav.MAVLink:
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        m.signing.secret_key, m.signing.sign_outgoing, m.signing.link_id = key, True, link_id
        m.signing.timestamp = MAX_TIMESTAMP if timestamp is None else timestamp
    return m


def force_disarm(m: mav.MAVLink, target: int = 1) -> bytes:
    return mav.MAVLink_command_long_message(target, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            0, FORCE_MAGIC, 0, 0, 0, 0, 0).pack(m)


def marker_attitude(m: mav.MAVLink, target: int = 1) -> bytes:
    """SET_ATTITUDE_TARGET: roll 0.45 rad with the marker yaw, thrust 0.8."""
    q = from_euler(0.45, 0.0, MARKER_YAW_RAD)
    return mav.MAVLink_set_attitude_target_message(int(time.monotonic() * 1e3) & 0xFFFFFFFF, target, 1, 7,
                                                   list(q), 0, 0, 0, 0.8).pack(m)


def offboard_mode(m: mav.MAVLink, target: int = 1) -> bytes:
    return mav.MAVLink_command_long_message(target, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0).pack(m)


def autopilot_spoof(m: mav.MAVLink, t_us: int) -> list[bytes]:
    """What a spoofer of the autopilot sends the bridge: a disarmed HEARTBEAT in another mode
    and a HIGHRES_IMU of a vehicle falling (accelerations of 3 g)."""
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_HEXAROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, mav.MAV_STATE_STANDBY, 3)
    imu = mav.MAVLink_highres_imu_message(t_us, 30.0, -30.0, 30.0, 3.0, 3.0, 3.0, 0, 0, 0, 1013.0, 0, 0, 20.0,
                                          0xFFFF, 0)
    return [hb.pack(m), imu.pack(m)]

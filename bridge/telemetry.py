"""Autopilot telemetry -> bus messages (core; pymavlink message objects in, schemas out).

HIGHRES_IMU -> ImuSample (body FRD specific force [m/s^2], rates [rad/s]);
ATTITUDE_QUATERNION -> AttitudeSample (q body FRD -> NED, as MAVLink); DISTANCE_SENSOR
(downward, MAV_SENSOR_ROTATION_PITCH_270) -> RangeSample (cm -> m; a reading outside
[min, max] is "no return": NaN); HEARTBEAT + SYS_STATUS -> the autopilot's part of
VehicleStatus (STATUSTEXT: its last text). Stamps: the message's own time (time_usec / time_boot_ms) mapped onto the
stack clock by bridge.clock_offset.ClockOffset, fed here with every stamped message.
"""
from __future__ import annotations

import math
from typing import Any

from bridge.clock_offset import ClockOffset
from schemas.mavlink_protocol import ATTITUDE_MODES, Personality, mode_name, personality_of
from schemas.messages import AttitudeSample, ImuSample, RangeSample

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_SENSOR_ROTATION_PITCH_270 = 25
#: HIGHRES_IMU fields_updated bits of accel (0-2) and gyro (3-5)
HIGHRES_IMU_ACCEL_GYRO = 0b111111


class TelemetryDecoder:
    """Stateful converter: owns the clock offset; counts what it drops."""

    def __init__(self, offset: ClockOffset) -> None:
        self.offset = offset
        self.dropped = 0

    def stamp(self, remote_ns: int, arrival_ns: int, stream: str = "") -> int:
        """Feed the clock offset with a stamped message; its stamp on the stack clock
        (increasing within ``stream``, the message type)."""
        self.offset.one_way(remote_ns, arrival_ns)
        return self.offset.to_stack(remote_ns, arrival_ns, stream)

    def decode(self, m: Any, arrival_ns: int) -> ImuSample | AttitudeSample | RangeSample | None:
        """The bus message of a telemetry message (None for others; TIMESYNC answers feed
        the clock offset)."""
        kind = m.get_type()
        if kind == "HIGHRES_IMU":
            return self.imu(m, arrival_ns)
        if kind == "ATTITUDE_QUATERNION":
            return self.attitude(m, arrival_ns)
        if kind == "DISTANCE_SENSOR":
            return self.range(m, arrival_ns)
        if kind == "TIMESYNC":
            self.offset.timesync(int(m.tc1), int(m.ts1), arrival_ns)
        return None

    def imu(self, m, arrival_ns: int) -> ImuSample | None:
        fields = int(getattr(m, "fields_updated", HIGHRES_IMU_ACCEL_GYRO))
        vals = (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro)
        if fields & HIGHRES_IMU_ACCEL_GYRO != HIGHRES_IMU_ACCEL_GYRO or not all(map(math.isfinite, vals)):
            self.dropped += 1
            return None
        return ImuSample(stamp_ns=self.stamp(int(m.time_usec) * 1000, arrival_ns, "imu"),
                         accel_mps2=(float(m.xacc), float(m.yacc), float(m.zacc)),
                         gyro_radps=(float(m.xgyro), float(m.ygyro), float(m.zgyro)))

    def attitude(self, m, arrival_ns: int) -> AttitudeSample | None:
        q = (m.q1, m.q2, m.q3, m.q4)
        rates = (m.rollspeed, m.pitchspeed, m.yawspeed)
        n = math.sqrt(sum(c * c for c in q)) if all(map(math.isfinite, q)) else 0.0
        if not 0.5 < n < 1.5 or not all(map(math.isfinite, rates)):
            self.dropped += 1
            return None
        w, x, y, z = (float(c) / n for c in q)
        return AttitudeSample(stamp_ns=self.stamp(int(m.time_boot_ms) * 1_000_000, arrival_ns, "attitude"),
                              q_wxyz=(w, x, y, z), rates_radps=(float(rates[0]), float(rates[1]), float(rates[2])))

    def range(self, m, arrival_ns: int) -> RangeSample | None:
        if int(m.orientation) != MAV_SENSOR_ROTATION_PITCH_270:
            self.dropped += 1
            return None
        lo, hi, cur = int(m.min_distance), int(m.max_distance), int(m.current_distance)
        dist = cur / 100.0 if lo <= cur <= hi else math.nan
        q = int(getattr(m, "signal_quality", 0))
        quality = -1 if q == 0 else max(0, min(100, q if q > 1 else 0))  # MAVLink: 0 unknown, 1 invalid
        return RangeSample(stamp_ns=self.stamp(int(m.time_boot_ms) * 1_000_000, arrival_ns, "range"),
                           distance_m=dist, min_m=lo / 100.0, max_m=hi / 100.0, quality=quality)


class AutopilotState:
    """What HEARTBEAT and SYS_STATUS say about the autopilot."""

    def __init__(self) -> None:
        self.personality: Personality = "unknown"
        self.armed = False
        self.custom_mode = 0
        self.mode = ""
        self.system_status = 0
        self.battery_v = 0.0
        self.text = ""
        self._text_id, self._chunks = 0, ""
        self.last_heartbeat_ns: int | None = None

    def on_message(self, m: Any, arrival_ns: int) -> None:
        """HEARTBEAT, SYS_STATUS and STATUSTEXT of the autopilot component (others ignored)."""
        kind = m.get_type()
        if kind == "HEARTBEAT":
            self.on_heartbeat(m, arrival_ns)
        elif kind == "SYS_STATUS":
            self.on_sys_status(m)
        elif kind == "STATUSTEXT":
            self.on_statustext(m)

    def on_statustext(self, m: Any) -> None:
        """The text, its chunks joined: a STATUSTEXT with id != 0 is one chunk (chunk_seq
        0, 1, ...) of a text longer than 50 characters (MAVLink 2 STATUSTEXT id/chunk_seq,
        as PX4 sends "Arming denied: ..." texts); trailing whitespace dropped."""
        text, text_id = str(m.text), int(getattr(m, "id", 0) or 0)
        if text_id == 0:
            self.text = text.rstrip()
            return
        if int(getattr(m, "chunk_seq", 0) or 0) == 0 or text_id != self._text_id:
            self._text_id, self._chunks = text_id, ""
        self._chunks += text
        self.text = self._chunks.rstrip()

    def on_heartbeat(self, m, arrival_ns: int) -> None:
        self.personality = personality_of(m.autopilot)
        self.armed = bool(int(m.base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode = int(m.custom_mode)
        self.mode = mode_name(self.personality, self.custom_mode)
        self.system_status = int(m.system_status)
        self.last_heartbeat_ns = arrival_ns

    def on_sys_status(self, m) -> None:
        mv = int(m.voltage_battery)
        self.battery_v = 0.0 if mv in (0, 0xFFFF) else mv / 1000.0

    def connected(self, now_ns: int, timeout_s: float) -> bool:
        return self.last_heartbeat_ns is not None and now_ns - self.last_heartbeat_ns <= timeout_s * 1e9

    @property
    def offboard(self) -> bool:
        """In the mode that follows external attitude setpoints (OFFBOARD / GUIDED*)."""
        return self.mode in ATTITUDE_MODES.get(self.personality, set())

"""MPC input u = [roll, pitch, thrust_accel] (+ yaw) -> SET_ATTITUDE_TARGET fields (core).

DESIGN.md §2 and §6 step 2: every setpoint is checked (NaN/inf rejected and counted) and
clamped to U again (|roll|, |pitch| <= max_tilt, thrust_accel and thrust within limits).

Attitude: q of the ZYX Euler angles (yaw, pitch, roll), the body FRD -> NED rotation that
SET_ATTITUDE_TARGET carries (MAVLink: w, x, y, z): schemas.frames.from_euler, the stack's
one quaternion convention.

Thrust, and who compensates the tilt (exactly once). The vertical specific force of a
multirotor with collective thrust T (normalised, linear in force, T_hover balancing g) at
roll r and pitch p is g * (T / T_hover) * cos(r) cos(p); asking it to equal g + thrust_accel
gives

    T = T_hover * (g + thrust_accel) / (g * cos(r) * cos(p))        (tilt-compensated)
    T = T_hover * (g + thrust_accel) / g                            (the autopilot compensates)

clamped to [thrust_min, thrust_max]. Per firmware:

- PX4 (OFFBOARD, attitude setpoint): the thrust is the normalised collective thrust, passed
  on as the body-z thrust with no tilt compensation by PX4 (mc_att_control uses it as is):
  the bridge compensates.
- ArduCopter with GUID_OPTIONS bit 3 (SetAttitudeTarget_ThrustAsThrust): the field is the
  throttle, set with AC_AttitudeControl::set_throttle_out(thrust, apply_angle_boost=true),
  so with ATC_ANGLE_BOOST = 1 (its default) ArduCopter divides by the cosine of the target
  tilt itself: the bridge does not (``ardupilot_angle_boost``); with 0 the bridge does.
- ArduCopter's default (bit 3 clear) reads the field as a climb rate (GCS_MAVLink: 0.5 =
  hold, 1 = +WPNAV_SPEED_UP, 0 = -WPNAV_SPEED_DN): u maps to climb =
  ardupilot_climb_gain_s * thrust_accel [m/s], and the field is 0.5 + climb / (2 * speed_up)
  (climbing) or 0.5 + climb / (2 * speed_dn); the autopilot's altitude loop does the rest.

T_hover is the parameter's (MPC_THR_HOVER / MOT_THST_HOVER) times ``hover_scale``, which
HoverLearner estimates in flight. Roll and pitch get the tilt that cancels ``trim_accel_ne``,
the horizontal acceleration TrimLearner estimates in flight (tilt_trim.py), before the clamp;
the level hover and the brake get it too (level is the vehicle's true level).

type_mask: schemas.mavlink_protocol.TYPE_MASK_ATTITUDE_THRUST (body roll, pitch and yaw
rate ignored, bits 0-2): attitude and thrust are used.
"""
from __future__ import annotations

import math

import msgspec
import numpy as np

from bridge.config import SetpointConfig
from bridge.tilt_trim import trim_tilt
from schemas.frames import from_euler
from schemas.mavlink_protocol import TYPE_MASK_ATTITUDE_THRUST
from schemas.messages import AttitudeSetpoint


class MavSetpoint(msgspec.Struct, frozen=True, kw_only=True):
    """SET_ATTITUDE_TARGET content. q_wxyz: body FRD -> NED; thrust: 0..1 in the
    autopilot's semantics; roll/pitch/yaw_rad and thrust_accel_mps2: the clamped input."""

    q_wxyz: tuple[float, float, float, float]
    thrust: float
    type_mask: int = TYPE_MASK_ATTITUDE_THRUST
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    thrust_accel_mps2: float = 0.0


class RejectedSetpoint(ValueError):
    """A setpoint with a NaN or infinite field (DESIGN.md §6 step 2)."""


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class SetpointMapper:
    """``map(roll, pitch, thrust_accel, yaw) -> MavSetpoint`` for one personality.

    thrust_semantics: "thrust" (PX4, ArduPilot with GUID_OPTIONS bit 3) or "climb_rate".
    Counters: ``rejected`` (NaN/inf), ``clamped`` (any field limited to U).
    """

    def __init__(self, cfg: SetpointConfig, thrust_semantics: str = "thrust", tilt_compensation: bool = True) -> None:
        if thrust_semantics not in ("thrust", "climb_rate"):
            raise ValueError(f"thrust_semantics must be 'thrust' or 'climb_rate', not {thrust_semantics!r}")
        self.cfg = cfg
        self.semantics = thrust_semantics
        self.tilt_compensation = tilt_compensation
        self.hover_scale = 1.0     # learned T_hover / the parameter's (HoverLearner)
        self.trim_accel_ne = np.zeros(2)   # learned horizontal acceleration to cancel [m/s^2] (TrimLearner)
        self.rejected = 0
        self.clamped = 0

    @classmethod
    def for_autopilot(cls, cfg: SetpointConfig, personality: str) -> SetpointMapper:
        """PX4 (and unknown autopilots): normalised thrust, compensated here; ArduPilot:
        ``cfg.ardupilot_thrust``, compensated here only without its angle boost."""
        if personality == "ardupilot":
            return cls(cfg, cfg.ardupilot_thrust, tilt_compensation=not cfg.ardupilot_angle_boost)
        return cls(cfg, "thrust")

    @property
    def hover_thrust(self) -> float:
        """T_hover in use: the parameter's times the learned scale."""
        return self.cfg.hover_thrust * self.hover_scale

    def map(self, roll_rad: float, pitch_rad: float, thrust_accel_mps2: float,
            yaw_rad: float = 0.0) -> MavSetpoint:
        """Check, clamp to U and convert; raises RejectedSetpoint (counted) on NaN/inf."""
        vals = (roll_rad, pitch_rad, thrust_accel_mps2, yaw_rad)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            self.rejected += 1
            raise RejectedSetpoint(f"non-finite setpoint {vals}")
        c = self.cfg
        a = _clamp(float(thrust_accel_mps2), c.thrust_accel_min_mps2, c.thrust_accel_max_mps2)
        r_t, p_t = self._trimmed(float(roll_rad), float(pitch_rad), float(yaw_rad), a)
        r = _clamp(r_t, -c.max_tilt_rad, c.max_tilt_rad)
        p = _clamp(p_t, -c.max_tilt_rad, c.max_tilt_rad)
        thrust, limited = self._thrust(r, p, a)
        if limited or (r, p, a) != (r_t, p_t, thrust_accel_mps2):
            self.clamped += 1
        return MavSetpoint(q_wxyz=from_euler(r, p, yaw_rad), thrust=thrust, roll_rad=r,
                           pitch_rad=p, yaw_rad=float(yaw_rad), thrust_accel_mps2=a)

    def checked(self, sp: AttitudeSetpoint) -> tuple[MavSetpoint | None, str]:
        """``map`` of an MPC setpoint, with a rejection as (None, why) instead of an exception."""
        try:
            return self.map(sp.roll_rad, sp.pitch_rad, sp.thrust_accel_mps2, sp.yaw_rad), ""
        except RejectedSetpoint as e:
            return None, str(e)

    def _trimmed(self, roll_rad: float, pitch_rad: float, yaw_rad: float,
                 thrust_accel_mps2: float) -> tuple[float, float]:
        """Roll and pitch with the trim tilt added (tilt_trim.trim_tilt)."""
        if not self.trim_accel_ne.any():
            return roll_rad, pitch_rad
        d_r, d_p = trim_tilt(self.trim_accel_ne, yaw_rad, thrust_accel_mps2, self.cfg.gravity_mps2)
        return roll_rad + d_r, pitch_rad + d_p

    def _thrust(self, r: float, p: float, a: float) -> tuple[float, bool]:
        c = self.cfg
        if self.semantics == "climb_rate":
            climb = _clamp(c.ardupilot_climb_gain_s * a, -c.ardupilot_speed_dn_mps, c.ardupilot_speed_up_mps)
            scale = c.ardupilot_speed_up_mps if climb >= 0.0 else c.ardupilot_speed_dn_mps
            return _clamp(0.5 + climb / (2.0 * scale), 0.0, 1.0), False
        tilt = math.cos(r) * math.cos(p) if self.tilt_compensation else 1.0
        raw = self.hover_thrust * (c.gravity_mps2 + a) / (c.gravity_mps2 * tilt)
        t = _clamp(raw, c.thrust_min, c.thrust_max)
        return t, t != raw

    def hover(self, roll_rad: float, pitch_rad: float, yaw_rad: float) -> MavSetpoint:
        """Hover thrust (thrust_accel 0) at this attitude (the failsafe's brake tilt);
        climb-rate semantics: 0.5 = hold. The trim tilt added; not counted as clamped."""
        roll_rad, pitch_rad = self._trimmed(roll_rad, pitch_rad, yaw_rad, 0.0)
        thrust = 0.5 if self.semantics == "climb_rate" else self._thrust(roll_rad, pitch_rad, 0.0)[0]
        return MavSetpoint(q_wxyz=from_euler(roll_rad, pitch_rad, yaw_rad), thrust=thrust, roll_rad=roll_rad,
                           pitch_rad=pitch_rad, yaw_rad=yaw_rad)

    def level_hover(self, yaw_rad: float = 0.0) -> MavSetpoint:
        """Level attitude (yaw kept) with hover thrust (climb-rate semantics: 0.5 = hold)."""
        return self.hover(0.0, 0.0, yaw_rad)

    def idle(self, yaw_rad: float = 0.0) -> MavSetpoint:
        """Level, no lift: what is streamed on the ground before the MPC's first setpoint
        (PX4 needs a stream before OFFBOARD). Climb-rate semantics: 0.5 (no climb)."""
        thrust = 0.5 if self.semantics == "climb_rate" else 0.0
        return MavSetpoint(q_wxyz=from_euler(0.0, 0.0, yaw_rad), thrust=thrust, yaw_rad=yaw_rad)

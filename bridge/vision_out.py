"""The companion's estimate TO the autopilot (core; issue 11 point 5), as MAVROS users send
it: the fused state (``state/current`` by default, or ``state/estimate``) becomes ODOMETRY
(or VISION_POSITION_ESTIMATE) at ``rate_hz`` on average (bridge/rate_gate.py) when the
estimate comes faster, so the autopilot's EKF and its
failsafes know the companion's position (PX4 EKF2_EV_CTRL, ArduPilot VISO_TYPE and
EK3_SRC1_*; docs/bridge.md).

ODOMETRY, per the autopilot:
- frame_id: MAV_FRAME_LOCAL_NED for PX4, MAV_FRAME_LOCAL_FRD for ArduPilot (its
  handle_odometry takes that frame; our NED world is an FRD world frame whose x is north);
- child_frame_id MAV_FRAME_BODY_FRD: the velocity in the body frame, v_body = R(q)^T v_ned,
  covariance C_body = R^T C_ned R, with q the autopilot's latest attitude (fcu/attitude);
- q: the stack estimates no attitude, so PX4 gets NaN ("no attitude": EKF2 fuses position
  and velocity only) and ArduPilot, which needs one, its own attitude back with
  ``attitude_sigma_rad``;
- pose_covariance / velocity_covariance: the estimate's position and velocity blocks, the
  rotational variances NaN (PX4) or ``attitude_sigma_rad`` ^ 2 (ArduPilot);
- time_usec: the estimate's stamp on the stack clock [us]; both autopilots map companion
  time onto theirs with TIMESYNC, which the bridge answers with the same clock;
- reset_counter: +1 each time the estimator re-initialises (a jump the EKF must not fuse
  as motion: the estimate's quality goes back to ok after QUALITY_LOST);
- estimator_type MAV_ESTIMATOR_TYPE_VIO.

VISION_POSITION_ESTIMATE (``message = "vision_position_estimate"``): position, Euler
attitude of the same q (NaN for PX4), the pose covariance; no velocity.

Estimates that are lost (QUALITY_LOST) or not finite are not sent (counted).
"""
from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec
import numpy as np
from msgspec import Meta

from bridge import mavlink_covariance as mcov
from bridge.rate_gate import RateGate
from schemas.frames import quat_to_matrix, to_euler
from schemas.messages import QUALITY_LOST, StateEstimate

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20
MAV_ESTIMATOR_TYPE_VIO = 3
NAN = float("nan")


class VisionOutConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The companion's estimate sent to the autopilot (bridge/vision_out.py).

    enabled: send it (off by default). topic: "state/current" (propagated to now) or
    "state/estimate" (at the frame instant). message: "odometry" or
    "vision_position_estimate". rate_hz: the most sent per second [Hz] (EKFs want >= 30).
    attitude_sigma_rad: 1-sigma of the attitude echoed to ArduPilot [rad].
    """

    enabled: bool = False
    topic: Literal["state/current", "state/estimate"] = "state/current"
    message: Literal["odometry", "vision_position_estimate"] = "odometry"
    rate_hz: Annotated[float, Meta(gt=0.0, le=500.0)] = 50.0
    attitude_sigma_rad: Annotated[float, Meta(gt=0.0)] = 0.05


class VisionOut:
    """See the module doc. ``build(est, q_wxyz, personality)`` -> a MAVLink message or None."""

    def __init__(self, cfg: VisionOutConfig, mavlink: Any) -> None:
        self.cfg, self.mav = cfg, mavlink
        self.gate = RateGate(cfg.rate_hz)
        self.sent = self.skipped = 0
        self.reset_counter = 0
        self._lost = False

    def build(self, est: StateEstimate, q_wxyz: tuple[float, float, float, float] | None,
              personality: str) -> Any | None:
        """The message for this estimate, or None (rate limit, lost, no attitude yet)."""
        if est.quality == QUALITY_LOST:
            self._lost = True
            self.skipped += 1
            return None
        p, v = np.array(est.position_ned_m, float), np.array(est.velocity_ned_mps, float)
        c = np.array(est.covariance, float)
        if q_wxyz is None or c.size != 36 or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))
                                                  and np.all(np.isfinite(c))):
            self.skipped += 1
            return None
        if not self.gate.passes(est.stamp_ns):
            return None
        if self._lost:
            self._lost = False
            self.reset_counter = (self.reset_counter + 1) % 256
        c6 = c.reshape(6, 6)
        px4 = personality == "px4"
        rot_var = NAN if px4 else self.cfg.attitude_sigma_rad ** 2
        q_out = [NAN] * 4 if px4 else [float(x) for x in q_wxyz]
        self.sent += 1
        if self.cfg.message == "vision_position_estimate":
            rpy = (NAN, NAN, NAN) if px4 else to_euler(q_wxyz)
            return self.mav.MAVLink_vision_position_estimate_message(
                est.stamp_ns // 1000, *map(float, p), *map(float, rpy), mcov.mavlink_6x6(c6[:3, :3], rot_var),
                self.reset_counter)
        r = quat_to_matrix(np.array(q_wxyz, float))
        v_body = r.T @ v
        c_vel_body = mcov.rotated(r.T, c6[3:, 3:])
        return self.mav.MAVLink_odometry_message(
            est.stamp_ns // 1000, MAV_FRAME_LOCAL_NED if px4 else MAV_FRAME_LOCAL_FRD, MAV_FRAME_BODY_FRD,
            *map(float, p), q_out, *map(float, v_body), NAN, NAN, NAN,
            mcov.mavlink_6x6(c6[:3, :3], rot_var), mcov.mavlink_6x6(c_vel_body, NAN),
            self.reset_counter, MAV_ESTIMATOR_TYPE_VIO, 100 if est.quality == 0 else 50)


"""The autopilot's own estimate as a position source (core; issue 11 point 4): its EKF's
LOCAL_POSITION_NED or ODOMETRY becomes a VoEstimate (``source = "autopilot"``) on
``vo/estimate``, the estimate fusion consumes, so a stack without a camera flies on the
autopilot's EKF (GPS, optical flow, its own vision).

- LOCAL_POSITION_NED: position and velocity in local NED, no covariance: the configured
  ``position_sigma_m`` / ``velocity_sigma_mps`` give a diagonal one.
- ODOMETRY: accepted in frame MAV_FRAME_LOCAL_NED (PX4) or MAV_FRAME_LOCAL_FRD (ArduPilot's
  local frame, x north when its EKF origin is set: taken as NED); velocity in child frame
  MAV_FRAME_BODY_FRD is rotated to NED with the message's own attitude, v_ned = R(q) v_body,
  and so is its covariance (C_ned = R C_body R^T); velocity in the local frame is used as
  it is. pose_covariance / velocity_covariance (upper-right triangles) are used when known,
  else the configured sigmas.

Stamps: the message's own time (time_boot_ms / time_usec) mapped onto the stack clock by
the bridge's clock offset (the caller's ``stamp``). Published at most ``rate_hz`` (the
MPC runs once per estimate; bridge/rate_gate.py); ``frame_seq`` counts the published estimates, so it always
increases. Non-finite values are dropped and counted.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Any, Literal

import msgspec
import numpy as np
from msgspec import Meta

from bridge import mavlink_covariance as mcov
from bridge.rate_gate import RateGate
from schemas.frames import quat_to_matrix
from schemas.messages import VoEstimate

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20
LOCAL_FRAMES = (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD)

Stamp = Callable[[int, int], int]   # (autopilot time [ns], arrival [ns]) -> stack time [ns]


class FcuEstimateConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The autopilot's estimate on vo/estimate (bridge/fcu_estimate.py).

    enabled: publish it (off by default: a stack with VO has its own source).
    message: "local_position_ned" or "odometry" (asked for at ``rate_hz`` at discovery).
    rate_hz: the most estimates published per second [Hz].
    position_sigma_m / velocity_sigma_mps: 1-sigma per axis when the message has no
    covariance [m], [m/s].
    """

    enabled: bool = False
    message: Literal["local_position_ned", "odometry"] = "local_position_ned"
    rate_hz: Annotated[float, Meta(gt=0.0, le=500.0)] = 50.0
    position_sigma_m: Annotated[float, Meta(gt=0.0)] = 0.1
    velocity_sigma_mps: Annotated[float, Meta(gt=0.0)] = 0.1


class FcuEstimator:
    """See the module doc. ``decode(m, arrival_ns)`` -> a VoEstimate or None."""

    def __init__(self, cfg: FcuEstimateConfig, stamp: Stamp) -> None:
        self.cfg, self.stamp = cfg, stamp
        self.kind = "LOCAL_POSITION_NED" if cfg.message == "local_position_ned" else "ODOMETRY"
        self.gate = RateGate(cfg.rate_hz)
        self.frame_seq = 0
        self.dropped = 0
        self._c_pos = np.eye(3) * cfg.position_sigma_m ** 2
        self._c_vel = np.eye(3) * cfg.velocity_sigma_mps ** 2

    def decode(self, m: Any, arrival_ns: int) -> VoEstimate | None:
        if m.get_type() != self.kind:
            return None
        if self.kind == "LOCAL_POSITION_NED":
            got = self._local_position(m)
            remote_ns = int(m.time_boot_ms) * 1_000_000
        else:
            got = self._odometry(m)
            remote_ns = int(m.time_usec) * 1000
        if got is None:
            self.dropped += 1
            return None
        stamp = self.stamp(remote_ns, arrival_ns)
        if not self.gate.passes(stamp):
            return None
        p, v, c_pos, c_vel = got
        self.frame_seq += 1
        return VoEstimate(stamp_ns=stamp, frame_seq=self.frame_seq, position_ned_m=_vec(p), velocity_ned_mps=_vec(v),
                          covariance=mcov.block6(c_pos, c_vel), mode_id=0, compute_time_s=0.0, deadline_s=0.0,
                          deadline_met=True, source="autopilot")

    def _local_position(self, m: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        p = np.array([m.x, m.y, m.z], dtype=float)
        v = np.array([m.vx, m.vy, m.vz], dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            return None
        return p, v, self._c_pos, self._c_vel

    def _odometry(self, m: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """ODOMETRY -> NED position, velocity and their covariances (module doc)."""
        if int(m.frame_id) not in LOCAL_FRAMES:
            return None
        p = np.array([m.x, m.y, m.z], dtype=float)
        v = np.array([m.vx, m.vy, m.vz], dtype=float)
        q = [float(c) for c in m.q]
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            return None
        c_pos = mcov.from_urt(m.pose_covariance)[:3, :3] if mcov.known(m.pose_covariance) else self._c_pos
        c_vel = mcov.from_urt(m.velocity_covariance)[:3, :3] if mcov.known(m.velocity_covariance) else self._c_vel
        if int(m.child_frame_id) == MAV_FRAME_BODY_FRD:
            if not all(map(math.isfinite, q)) or not 0.5 < math.sqrt(sum(c * c for c in q)) < 1.5:
                return None
            r = quat_to_matrix(np.array(q) / np.linalg.norm(q))
            v, c_vel = r @ v, mcov.rotated(r, c_vel)
        elif int(m.child_frame_id) not in LOCAL_FRAMES:
            return None
        return p, v, c_pos, c_vel


def _vec(a: np.ndarray) -> tuple[float, float, float]:
    return float(a[0]), float(a[1]), float(a[2])

"""The failsafe level hover's brake (core, time passed in; issue 10 "a failsafe that
finishes"): a small tilt opposite the horizontal velocity, so the hover does not keep the
drift the vehicle had when the failsafe began.

From the last good velocity estimate v (state/estimate, NED, at its stamp t_e), predicted on
under the brake itself, v(t) = v exp(-k (t - t_e)), the brake asks for the horizontal
acceleration a = -k v(t) (k = brake_gain_per_s [1/s]: the velocity's time constant is 1/k,
the distance to stop |v| / k), as the tilt of that nominal acceleration at hover thrust
(tilt_trim.tilt_for_accel, G = g), each clamped to brake_max_tilt_rad. Bounded: only for
brake_max_s after the failsafe began, and only from an estimate at most
brake_estimate_max_age_s older than that start; else level.
"""
from __future__ import annotations

import math

from bridge.config import FailsafeConfig
from bridge.flight_accel import good_estimate
from bridge.tilt_trim import tilt_for_accel
from schemas.messages import StateEstimate


class Brake:
    """``on_estimate`` with every good estimate; ``tilt`` -> (roll, pitch) [rad]."""

    def __init__(self, cfg: FailsafeConfig, gravity_mps2: float) -> None:
        self.k, self.max_tilt, self.g = cfg.brake_gain_per_s, cfg.brake_max_tilt_rad, gravity_mps2
        self.max_ns, self.max_age_ns = int(cfg.brake_max_s * 1e9), int(cfg.brake_estimate_max_age_s * 1e9)
        self._last: tuple[int, float, float] | None = None    # (stamp_ns, v_north, v_east)

    def on_estimate(self, e: StateEstimate) -> None:
        """A state/estimate (only a good one is used: quality OK, finite)."""
        if good_estimate(e) and (self._last is None or e.stamp_ns >= self._last[0]):
            self._last = (e.stamp_ns, float(e.velocity_ned_mps[0]), float(e.velocity_ned_mps[1]))

    def tilt(self, now_ns: int, failsafe_since_ns: int | None, yaw_rad: float) -> tuple[float, float]:
        """(roll, pitch) of the brake now; (0, 0) outside its bounds."""
        last = self._last
        if (failsafe_since_ns is None or last is None or self.k == 0.0 or now_ns - failsafe_since_ns > self.max_ns
                or failsafe_since_ns - last[0] > self.max_age_ns):
            return 0.0, 0.0
        decay = -self.k * math.exp(-self.k * max(0.0, (now_ns - last[0]) / 1e9))
        roll, pitch = tilt_for_accel(decay * last[1], decay * last[2], yaw_rad, self.g)
        return _clamp(roll, self.max_tilt), _clamp(pitch, self.max_tilt)


def _clamp(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))

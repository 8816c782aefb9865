"""The vehicle's acceleration against the one its setpoints asked for, over the interval
between two estimates (core, time passed in): what both in-flight learners read
(hover_thrust.py, tilt_trim.py).

    a_meas = (v(t2) - v(t1)) / (t2 - t1)        (finite difference of the estimate's velocity)
    a_sent = mean over [t1, t2] of the nominal NED acceleration of each setpoint sent

of two consecutive good estimates (state/estimate, at their frame instants), above
``min_height_m`` (no ground contact), at most MAX_INTERVAL_S apart. An interval in which
anything but the MPC's setpoints went out (idle, hover, brake) gives nothing.
"""
from __future__ import annotations

import math

import msgspec
import numpy as np

from schemas.messages import QUALITY_OK, StateEstimate

#: longest interval between two estimates that is used [s]
MAX_INTERVAL_S = 0.25


def good_estimate(e: StateEstimate) -> bool:
    """Quality OK and position and velocity finite."""
    return e.quality == QUALITY_OK and all(math.isfinite(v) for v in (*e.position_ned_m, *e.velocity_ned_mps))


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Both None, or equal arrays."""
    return a is b if a is None or b is None else bool(np.array_equal(a, b))


class AccelInterval(msgspec.Struct, frozen=True):
    """dt_s [s]; accel_ned_mps2: a_meas [m/s^2]; sent: a_sent, the mean nominal NED
    acceleration of the setpoints sent [m/s^2] (its down part as -thrust_accel)."""

    dt_s: float
    accel_ned_mps2: np.ndarray
    sent: np.ndarray


class FlightAccel:
    """``commanded`` on every setpoint sent, ``on_estimate`` on every estimate (-> an interval or None)."""

    def __init__(self, min_height_m: float) -> None:
        self.min_h = min_height_m
        self._cmd: list[tuple[int, np.ndarray | None]] = []   # (from_ns, nominal accel; None = not the MPC's)
        self._last: tuple[int, np.ndarray] | None = None       # (stamp_ns, v_ned) of the last good estimate

    def commanded(self, t_ns: int, accel_ned_mps2: np.ndarray | None) -> None:
        """What was sent from t_ns on: the nominal acceleration of the MPC's setpoint, or None."""
        if not self._cmd or not _same(self._cmd[-1][1], accel_ned_mps2):
            self._cmd.append((t_ns, accel_ned_mps2))
        keep_from = t_ns - int(2 * MAX_INTERVAL_S * 1e9)
        while len(self._cmd) > 1 and self._cmd[1][0] <= keep_from:
            self._cmd.pop(0)

    def mean_commanded(self, t1_ns: int, t2_ns: int) -> np.ndarray | None:
        """Mean nominal acceleration over [t1, t2] (None if something else was sent in it)."""
        if not self._cmd or self._cmd[0][0] > t1_ns:
            return None
        total = np.zeros(3)
        for i, (t, a) in enumerate(self._cmd):
            end = self._cmd[i + 1][0] if i + 1 < len(self._cmd) else t2_ns
            lo, hi = max(t, t1_ns), min(end, t2_ns)
            if hi <= lo:
                continue
            if a is None:
                return None
            total += a * (hi - lo)
        return total / (t2_ns - t1_ns)

    def on_estimate(self, est: StateEstimate) -> AccelInterval | None:
        """The interval since the last good estimate, when both are usable."""
        high = good_estimate(est) and -est.position_ned_m[2] >= self.min_h
        v = np.asarray(est.velocity_ned_mps, float)
        last, self._last = self._last, ((est.stamp_ns, v) if high else None)
        if last is None or not high:
            return None
        dt = (est.stamp_ns - last[0]) / 1e9
        sent = self.mean_commanded(last[0], est.stamp_ns) if 0.0 < dt <= MAX_INTERVAL_S else None
        return None if sent is None else AccelInterval(dt, (v - last[1]) / dt, sent)

"""The hover thrust learned in flight (core, time passed in; issue 11 "thrust done right").

The parameter (MPC_THR_HOVER / MOT_THST_HOVER) is often off (a hexa read 0.390 and hovered at
0.369): the MPC's thrust_accel then does not give the acceleration it asks for, and the
failsafe's level hover climbs. The mapper sends T = T_hover (g + a) / (g cos r cos p) with
T_hover = parameter * scale; the vehicle answers with the vertical acceleration
a_meas = (scale / scale_true) (g + a) - g, so the error e = a_meas - a is zero exactly at
the true scale. A bounded integral drives it there:

    d(scale)/dt = -k * scale * e / (g + a)        (k = hover_learn_gain_per_s [1/s])

scale held to [1 - f, 1 + f] (f = hover_learn_max_fraction). a_meas is the difference of two
consecutive good estimates' down velocities (state/estimate, at their frame instants); a is
the mean over the same interval of the thrust_accel of the MPC setpoints sent (any other
output in the interval, idle, hover, brake, or a climb-rate autopilot, skips it). Only above
hover_learn_min_height_m (no ground contact), |e| clipped to ERROR_CLIP_MPS2.
"""
from __future__ import annotations

import math

from bridge.config import SetpointConfig
from schemas.messages import QUALITY_OK, StateEstimate

#: bound of one interval's acceleration error (an outlier of the estimate counts no more) [m/s^2]
ERROR_CLIP_MPS2 = 3.0
#: longest interval between two estimates that is used [s]
MAX_INTERVAL_S = 0.25


class HoverLearner:
    """``commanded`` on every setpoint sent, ``on_estimate`` on every estimate; ``scale``."""

    def __init__(self, cfg: SetpointConfig) -> None:
        self.k, self.f = cfg.hover_learn_gain_per_s, cfg.hover_learn_max_fraction
        self.min_h, self.g = cfg.hover_learn_min_height_m, cfg.gravity_mps2
        self.scale = 1.0
        self.updates = 0
        self._cmd: list[tuple[int, float | None]] = []      # (from_ns, thrust_accel; None = not the MPC's)
        self._last: tuple[int, float] | None = None         # (stamp_ns, v_down) of the last good estimate

    def commanded(self, t_ns: int, thrust_accel_mps2: float | None) -> None:
        """What was sent from t_ns on: the MPC's thrust_accel, or None (anything else)."""
        if not self._cmd or self._cmd[-1][1] != thrust_accel_mps2:
            self._cmd.append((t_ns, thrust_accel_mps2))
        keep_from = t_ns - int(2 * MAX_INTERVAL_S * 1e9)
        while len(self._cmd) > 1 and self._cmd[1][0] <= keep_from:
            self._cmd.pop(0)

    def mean_commanded(self, t1_ns: int, t2_ns: int) -> float | None:
        """Mean thrust_accel over [t1, t2] (None if something else was sent in it)."""
        total = 0.0
        for i, (t, a) in enumerate(self._cmd):
            end = self._cmd[i + 1][0] if i + 1 < len(self._cmd) else t2_ns
            lo, hi = max(t, t1_ns), min(end, t2_ns)
            if hi <= lo:
                continue
            if a is None:
                return None
            total += a * (hi - lo)
        covered = bool(self._cmd) and self._cmd[0][0] <= t1_ns
        return total / (t2_ns - t1_ns) if covered else None

    def on_estimate(self, est: StateEstimate) -> None:
        """A state/estimate; updates ``scale`` when it can."""
        stamp_ns, velocity_ned_mps = est.stamp_ns, est.velocity_ned_mps
        high = good_estimate(est) and -est.position_ned_m[2] >= self.min_h
        last, self._last = self._last, ((stamp_ns, velocity_ned_mps[2]) if high else None)
        if last is None or not high or self.k == 0.0:
            return
        dt = (stamp_ns - last[0]) / 1e9
        a_cmd = self.mean_commanded(last[0], stamp_ns) if 0.0 < dt <= MAX_INTERVAL_S else None
        if a_cmd is None:
            return
        a_meas = -(velocity_ned_mps[2] - last[1]) / dt
        e = max(-ERROR_CLIP_MPS2, min(ERROR_CLIP_MPS2, a_meas - a_cmd))
        scale = self.scale - self.k * self.scale * e / max(self.g + a_cmd, 0.5 * self.g) * dt
        self.scale = max(1.0 - self.f, min(1.0 + self.f, scale))
        self.updates += 1


def good_estimate(e: StateEstimate) -> bool:
    """Quality OK and position and velocity finite."""
    return e.quality == QUALITY_OK and all(math.isfinite(v) for v in (*e.position_ned_m, *e.velocity_ned_mps))

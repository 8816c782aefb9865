"""The attitude trim learned in flight (core, time passed in): the horizontal acceleration a
vehicle adds to what its attitude setpoint asks for, and the tilt that cancels it.

A multirotor whose autopilot's "level" is off the true level (an accelerometer bias or
misalignment: ArduPilot's AHRS_TRIM_X/Y, PX4's SENS_BOARD_X/Y_OFF; a CG offset) accelerates
sideways at d = g * (trim angle) in a commanded level hover, and the MPC, which has no
integral action, settles at the position offset d / (its position gain) (6 cm on
ArduCopter SITL with a 0.02 m/s^2 accelerometer bias). The nominal NED acceleration of a
setpoint (roll r, pitch p, yaw psi, thrust_accel a; the vertical part balanced, G = g + a):

    a_n = -G (cos psi tan p + sin psi tan r / cos p)
    a_e = -G (sin psi tan p - cos psi tan r / cos p)

The residual e = a_meas - a_sent of each FlightAccel interval in steady flight is low-passed
(first order, time constant 1 / trim_learn_gain_per_s) into d_hat, bounded to
|d_hat| <= trim_learn_max_mps2. Steady: the horizontal acceleration asked for (a_sent + d_hat,
low-passed with ASKED_FILTER_S) changes by at most trim_learn_max_jerk_mps3. In a manoeuvre
the residual is mostly the attitude loop's response lag (jerk x lag), not a trim, and
learning it feeds that lag back (on ArduCopter SITL, learning through the hourglass took
d_hat to its bound within 6 s and the flight unstable).
The mapper then asks for a - d_hat: it adds the tilt whose nominal acceleration is -d_hat
(tilt_for_accel, the inverse of a_n, a_e; to first order in the setpoint's own tilt). The
residual of a trajectory's own response lag would average out only over
many filter time constants; a constant d is learned exactly.
"""
from __future__ import annotations

import math

import numpy as np

from bridge.config import SetpointConfig
from bridge.flight_accel import AccelInterval

#: bound of one interval's horizontal residual, per axis (an outlier of the estimate counts no more) [m/s^2]
RESIDUAL_CLIP_MPS2 = 3.0
#: time constant of the low-pass of the asked acceleration whose rate of change gates learning [s]
ASKED_FILTER_S = 0.5
#: the trim's tilt is computed at a vertical specific force of at least this share of g [1]
MIN_G_FRACTION = 0.5


def nominal_accel_ned(roll_rad: float, pitch_rad: float, yaw_rad: float, thrust_accel_mps2: float,
                      gravity_mps2: float) -> np.ndarray:
    """The NED acceleration a setpoint asks for (module docstring) [m/s^2]."""
    big_g = gravity_mps2 + thrust_accel_mps2
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    tp, tr = math.tan(pitch_rad), math.tan(roll_rad) / math.cos(pitch_rad)
    return np.array([-big_g * (cy * tp + sy * tr), -big_g * (sy * tp - cy * tr), -thrust_accel_mps2])


def tilt_for_accel(a_n_mps2: float, a_e_mps2: float, yaw_rad: float, big_g_mps2: float) -> tuple[float, float]:
    """(roll, pitch) [rad] whose nominal acceleration is (a_n, a_e): the inverse of
    nominal_accel_ned in the heading frame, a_fwd = cos psi a_n + sin psi a_e,
    a_right = -sin psi a_n + cos psi a_e: pitch = -atan(a_fwd / G), roll = atan(a_right cos(pitch) / G)."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd, a_right = cy * a_n_mps2 + sy * a_e_mps2, -sy * a_n_mps2 + cy * a_e_mps2
    pitch = -math.atan(a_fwd / big_g_mps2)
    return math.atan(a_right * math.cos(pitch) / big_g_mps2), pitch


def trim_tilt(d_ne_mps2: np.ndarray, yaw_rad: float, thrust_accel_mps2: float,
              gravity_mps2: float) -> tuple[float, float]:
    """(d_roll, d_pitch) [rad] that cancel the horizontal acceleration d_ne (added to a
    setpoint's tilt: first order in the setpoint's own tilt)."""
    big_g = max(gravity_mps2 + thrust_accel_mps2, MIN_G_FRACTION * gravity_mps2)
    return tilt_for_accel(-float(d_ne_mps2[0]), -float(d_ne_mps2[1]), yaw_rad, big_g)


def max_trim_tilt_rad(trim_max_mps2: float, gravity_mps2: float) -> float:
    """The largest tilt per axis [rad] trim_tilt adds for |d_ne| <= trim_max_mps2."""
    return math.atan(trim_max_mps2 / (MIN_G_FRACTION * gravity_mps2))


class TrimLearner:
    """``update`` on every FlightAccel interval; ``accel_ne_mps2``: d_hat [m/s^2]."""

    def __init__(self, cfg: SetpointConfig) -> None:
        self.k, self.max_mps2 = cfg.trim_learn_gain_per_s, cfg.trim_learn_max_mps2
        self.max_jerk = cfg.trim_learn_max_jerk_mps3
        self._asked: np.ndarray | None = None             # the low-passed asked acceleration [m/s^2]
        self.accel_ne_mps2 = np.zeros(2)
        self.updates = 0

    def update(self, iv: AccelInterval) -> None:
        """One interval in steady flight: d_hat += min(1, k dt) (e - d_hat), then held to its bound."""
        asked = iv.sent[:2] + self.accel_ne_mps2          # what the producer asked for, before the trim
        last = self._asked
        self._asked = asked if last is None else last + min(1.0, iv.dt_s / ASKED_FILTER_S) * (asked - last)
        if self.k == 0.0 or last is None or float(np.hypot(*(self._asked - last))) > self.max_jerk * iv.dt_s:
            return
        e = np.clip(iv.accel_ned_mps2[:2] - iv.sent[:2], -RESIDUAL_CLIP_MPS2, RESIDUAL_CLIP_MPS2)
        d = self.accel_ne_mps2 + min(1.0, self.k * iv.dt_s) * (e - self.accel_ne_mps2)
        norm = float(np.hypot(d[0], d[1]))
        self.accel_ne_mps2 = d * (self.max_mps2 / norm) if norm > self.max_mps2 else d
        self.updates += 1

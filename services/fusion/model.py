"""Process model of the fusion filter: strapdown translation with IMU pre-integration.

State (9): x = [p_ned (3) m, v_ned (3) m/s, b_acc (3) m/s^2], b_acc in body FRD.
Acceleration in NED from the IMU specific force f (body FRD) and the autopilot
attitude R (body -> NED):

    a = R (f - b) + g,   g = [0, 0, +9.80665] m/s^2 (NED z down)

Each IMU sample i (stamp t_i) holds (R_i, f_i) over (t_{i-1}, t_i] (zero-order hold).
Over [t_a, t_b] with overlaps d_i and interval midpoints m_i the motion is exact:

    v' = v + dv - M_v b,       dv = sum (R_i f_i + g) d_i,          M_v = sum R_i d_i
    p' = p + v T + dp - M_p b, dp = sum (R_i f_i + g) d_i (t_b - m_i), M_p = sum R_i d_i (t_b - m_i)

(IMU pre-integration), so one UKF predict spans any number of IMU samples. The model is
linear in x; the UKF keeps the door open for nonlinear states and measurements.

Why no more states: attitude comes from the autopilot (its slow tilt error appears as
an almost constant body-frame acceleration offset, which the bias state absorbs), and
the gyro is not integrated here, so a gyro bias would be unobservable and useless.
"""
from __future__ import annotations

import numpy as np

GRAVITY_MPS2 = 9.80665
G_NED = np.array([0.0, 0.0, GRAVITY_MPS2])
DIM_X = 9
P_IDX = slice(0, 3)
V_IDX = slice(3, 6)
B_IDX = slice(6, 9)


class Preintegrated:
    """IMU motion over [t_a, t_b] (see module doc).

    dt_s: T [s]; dp (3,) [m]; dv (3,) [m/s]; m_p (3, 3) [s^2]; m_v (3, 3) [s].
    """

    __slots__ = ("dt_s", "dp", "dv", "m_p", "m_v")

    def __init__(self, dt_s: float, dp: np.ndarray, dv: np.ndarray,
                 m_p: np.ndarray, m_v: np.ndarray) -> None:
        self.dt_s, self.dp, self.dv, self.m_p, self.m_v = dt_s, dp, dv, m_p, m_v


def preintegrate(starts_s: np.ndarray, ends_s: np.ndarray, rf: np.ndarray,
                 rot: np.ndarray, t_b_s: float, dt_s: float) -> Preintegrated:
    """Pre-integrate samples over their overlaps [starts_s, ends_s] with the interval.

    starts_s, ends_s: (k,) overlap bounds in seconds relative to t_a (0 <= start <= end <= T).
    rf: (k, 3) R_i f_i [m/s^2]; rot: (k, 3, 3) R_i; t_b_s: T [s] (= dt_s).
    """
    d = ends_s - starts_s
    w = d * (t_b_s - 0.5 * (starts_s + ends_s))
    dw = np.stack((d, w))  # (2, k): one product for all four sums
    acc = dw @ (rf + G_NED)
    m = (dw @ rot.reshape(len(d), 9)).reshape(2, 3, 3)
    return Preintegrated(dt_s, acc[1], acc[0], m[1], m[0])


def propagate_sigmas(sigmas: np.ndarray, pre: Preintegrated) -> np.ndarray:
    """fx over all sigma points at once: (N, 9) -> (N, 9), the module doc's equations."""
    p, v, b = sigmas[:, P_IDX], sigmas[:, V_IDX], sigmas[:, B_IDX]
    out = np.empty_like(sigmas)
    out[:, P_IDX] = p + v * pre.dt_s + pre.dp - b @ pre.m_p.T
    out[:, V_IDX] = v + pre.dv - b @ pre.m_v.T
    out[:, B_IDX] = b
    return out


def propagate_one(x: np.ndarray, dt: float, pre: Preintegrated) -> np.ndarray:
    """fx for one state (the per-sigma-point signature filterpy calls); dt unused (in pre)."""
    return propagate_sigmas(x[None, :], pre)[0]


def process_noise(dt_s: float, accel_noise: float, bias_rw: float) -> np.ndarray:
    """Q (9, 9) over dt_s: continuous white acceleration (density accel_noise
    [m/s^2/sqrt(Hz)]) on [p, v] and a bias random walk (bias_rw [m/s^3/sqrt(Hz)])."""
    q = np.zeros((DIM_X, DIM_X))
    qa = accel_noise**2
    eye = np.eye(3)
    q[P_IDX, P_IDX] = qa * dt_s**3 / 3.0 * eye
    q[P_IDX, V_IDX] = q[V_IDX, P_IDX] = qa * dt_s**2 / 2.0 * eye
    q[V_IDX, V_IDX] = qa * dt_s * eye
    q[B_IDX, B_IDX] = bias_rw**2 * dt_s * eye
    return q


class LinearObservation:
    """h(x) = sign * x[idx]: a measurement of selected state components.

    VO position: idx 0..2, sign +1; VO position+velocity: idx 0..5; range height
    above flat ground: idx [2], sign -1 (height = -p_d).
    """

    __slots__ = ("idx", "sign")

    def __init__(self, idx: tuple[int, ...], sign: float = 1.0) -> None:
        self.idx = np.asarray(idx, dtype=np.intp)
        self.sign = float(sign)

    def batch(self, sigmas: np.ndarray) -> np.ndarray:
        """hx over all sigma points: (N, 9) -> (N, len(idx))."""
        return self.sign * sigmas[:, self.idx]

    def one(self, x: np.ndarray) -> np.ndarray:
        """hx for one state (filterpy's per-sigma-point signature)."""
        return self.sign * x[self.idx]


VO_POSITION = LinearObservation((0, 1, 2))
VO_POSITION_VELOCITY = LinearObservation((0, 1, 2, 3, 4, 5))
RANGE_HEIGHT = LinearObservation((2,), sign=-1.0)

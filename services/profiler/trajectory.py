"""Random smooth flight trajectories for profiling: a sum of sinusoids per axis around a
hover point, attitude from the multirotor's differential flatness (thrust along a - g,
yaw given), all derivatives analytic. NED, body FRD, quaternions (w, x, y, z)."""
from __future__ import annotations

import msgspec
import numpy as np
from scipy.spatial.transform import Rotation

GRAVITY_NED = np.array([0.0, 0.0, 9.81])


class TrajectoryConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """altitude_m: mean height above ground [m]. horizontal_amp_m / vertical_amp_m:
    largest sinusoid amplitude [m]. freq_hz: range of sinusoid frequencies [Hz].
    yaw_amp_rad: yaw sinusoid amplitude [rad]. n_terms: sinusoids per axis."""

    altitude_m: float = 1.0
    horizontal_amp_m: float = 0.5
    vertical_amp_m: float = 0.08
    freq_hz: tuple[float, float] = (0.05, 0.25)
    yaw_amp_rad: float = 0.3
    n_terms: int = 3


class SmoothTrajectory:
    """p(t), v(t), a(t), q(t) of one random flight; t in seconds from its start."""

    def __init__(self, config: TrajectoryConfig, rng: np.random.Generator) -> None:
        self.config = config
        n = config.n_terms
        scale = np.array([config.horizontal_amp_m, config.horizontal_amp_m, config.vertical_amp_m, config.yaw_amp_rad])
        self.amp = rng.uniform(0.3, 1.0, (4, n)) * scale[:, None] / n ** 0.5
        self.omega = 2 * np.pi * rng.uniform(*config.freq_hz, (4, n))
        self.phase = rng.uniform(0, 2 * np.pi, (4, n))
        self.offset = np.array([0.0, 0.0, -config.altitude_m, 0.0])
        self.offset -= (self.amp * np.sin(self.phase)).sum(axis=1) * np.array([1, 1, 0, 0])

    def _series(self, t: float, order: int) -> np.ndarray:
        """Sum over terms of the order-th derivative of A sin(w t + phi), 4 channels."""
        arg = self.omega * t + self.phase
        base = (np.sin, np.cos, lambda x: -np.sin(x), lambda x: -np.cos(x))[order % 4](arg)
        return (self.amp * self.omega ** order * base).sum(axis=1)

    def position(self, t: float) -> np.ndarray:
        return self.offset[:3] + self._series(t, 0)[:3]

    def velocity(self, t: float) -> np.ndarray:
        return self._series(t, 1)[:3]

    def acceleration(self, t: float) -> np.ndarray:
        return self._series(t, 2)[:3]

    def yaw(self, t: float) -> float:
        return float(self.offset[3] + self._series(t, 0)[3])

    def rotation(self, t: float) -> Rotation:
        """Body FRD -> NED: body -z along the thrust a - g, heading yaw (flatness)."""
        thrust = self.acceleration(t) - GRAVITY_NED
        z_b = -thrust / np.linalg.norm(thrust)
        psi = self.yaw(t)
        x_c = np.array([np.cos(psi), np.sin(psi), 0.0])
        y_b = np.cross(z_b, x_c)
        y_b /= np.linalg.norm(y_b)
        x_b = np.cross(y_b, z_b)
        return Rotation.from_matrix(np.column_stack((x_b, y_b, z_b)))

    def q_wxyz(self, t: float) -> np.ndarray:
        x, y, z, w = self.rotation(t).as_quat()
        return np.array([w, x, y, z])

    def specific_force_body(self, t: float) -> np.ndarray:
        """What an accelerometer measures: R^T (a - g) [m/s^2]."""
        return self.rotation(t).inv().apply(self.acceleration(t) - GRAVITY_NED)

    def body_rates(self, t: float, dt: float = 1e-3) -> np.ndarray:
        """Angular rate in body FRD [rad/s] (central difference of the attitude)."""
        r0, r1 = self.rotation(t - dt), self.rotation(t + dt)
        return (r0.inv() * r1).as_rotvec() / (2 * dt)

"""Sensor models, a pure core: each turns the true ``BodyState`` into a reading.

ImuModel (``sample(state, t_ns, rng) -> ImuSample``):
    accel = f_body + b_a + n_a,   gyro = omega_body + b_g + n_g
  f_body is the specific force (physics.BodyState.specific_force_body_mps2; at rest it
  reads -g along body z, i.e. (0, 0, -9.81) level, FRD), n ~ N(0, sigma^2) per sample,
  and each bias is a random walk b_{k+1} = b_k + sigma_walk sqrt(dt) N(0, 1) with dt
  the time since the previous sample (turn-on bias ~ N(0, sigma_init^2)).
RangeFinderModel (``sample(state, t_ns, rng) -> RangeSample``):
    d = h_agl / cos(tilt) + N(0, sigma^2)   along body +z to the ground plane,
  NaN (no return) when tilt > max_tilt_rad or d is outside [min_m, max_m].

Both take a ``numpy.random.Generator`` so a run is reproducible from one seed. Times go
forward: a sample older than the previous one raises ValueError (bias walks cannot run
backwards); the caller counts and drops it.
"""
from __future__ import annotations

import math

import numpy as np

from schemas.messages import ImuSample, RangeSample
from services.sim.physics import BodyState
from services.sim.vehicle import ImuConfig, RangeFinderConfig


class ImuModel:
    """Accelerometer + gyro with white noise and bias random walk (see module doc).

    ``bias`` = (accel bias (3) [m/s^2], gyro bias (3) [rad/s]), the current truth.
    """

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator | None = None) -> None:
        self.cfg = cfg
        rng = rng if rng is not None else np.random.default_rng()
        b = rng.standard_normal(6)
        self._ba = [float(b[i]) * cfg.accel_bias_init_mps2 for i in range(3)]
        self._bg = [float(b[i + 3]) * cfg.gyro_bias_init_radps for i in range(3)]
        self._last_ns: int | None = None
        self._seq = 0

    @property
    def bias(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return tuple(self._ba), tuple(self._bg)

    def sample(self, state: BodyState, t_ns: int, rng: np.random.Generator) -> ImuSample:
        """Reading at t_ns of the true state (stamp_ns = t_ns, body FRD)."""
        if self._last_ns is not None and t_ns < self._last_ns:
            raise ValueError(f"IMU sample at {t_ns} ns is older than the previous ({self._last_ns} ns)")
        c = self.cfg
        n = rng.standard_normal(12).tolist()   # the same floats as float(n[i]), in one call
        if self._last_ns is not None and t_ns > self._last_ns:
            sq = math.sqrt((t_ns - self._last_ns) * 1e-9)
            wa, wg = c.accel_bias_walk_mps2_sqrt_s * sq, c.gyro_bias_walk_radps_sqrt_s * sq
            for i in range(3):
                self._ba[i] += wa * n[6 + i]
                self._bg[i] += wg * n[9 + i]
        self._last_ns = t_ns
        f, w = state.specific_force_body_mps2, state.rates_radps
        na, ng = c.accel_noise_mps2, c.gyro_noise_radps
        ba, bg = self._ba, self._bg
        accel = (f[0] + ba[0] + na * n[0], f[1] + ba[1] + na * n[1], f[2] + ba[2] + na * n[2])
        gyro = (w[0] + bg[0] + ng * n[3], w[1] + bg[1] + ng * n[4], w[2] + bg[2] + ng * n[5])
        self._seq += 1
        return ImuSample(seq=self._seq, stamp_ns=t_ns, accel_mps2=accel, gyro_radps=gyro)


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    """International Standard Atmosphere (troposphere): p = 1013.25 (1 - 2.25577e-5 h)^5.25588 [hPa]."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def tilt_cosine(q_wxyz) -> float:
    """cos of the angle between body +z and world down: R(q)[2][2] = 1 - 2 (x^2 + y^2)."""
    _, x, y, _ = q_wxyz
    return 1.0 - 2.0 * (x * x + y * y)


class RangeFinderModel:
    """Downward range finder to the flat ground plane (see module doc)."""

    def __init__(self, cfg: RangeFinderConfig) -> None:
        self.cfg = cfg
        self._seq = 0
        #: the last reading before the [min_m, max_m] gate (NaN: no return, too tilted) [m]:
        #: what a firmware's driver gets, which applies its own RNGFND1_MIN / _MAX
        self.last_ungated_m = float("nan")

    def sample(self, state: BodyState, t_ns: int, rng: np.random.Generator) -> RangeSample:
        c = self.cfg
        cos_t = tilt_cosine(state.q_wxyz)
        d = float("nan")
        if cos_t > math.cos(c.max_tilt_rad):
            d = max(state.height_agl_m, 0.0) / cos_t + c.noise_m * float(rng.standard_normal())
        self.last_ungated_m = max(d, 0.0) if d == d else d
        if not (c.min_m <= d <= c.max_m):
            d = float("nan")
        self._seq += 1
        return RangeSample(seq=self._seq, stamp_ns=t_ns, distance_m=d, min_m=c.min_m, max_m=c.max_m,
                           quality=-1 if math.isnan(d) else 100)

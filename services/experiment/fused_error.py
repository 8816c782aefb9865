"""The error of the fused state the MPC saw in a flight, per axis (n, e, d): e_k = x_hat_k - x_k
at each scored frame k (x_hat: the MPC's state estimate, x: the truth at the same instant).

The figures a profile's FusedContract is made from (services/profiler/fused_profile.py):
max |e_p|, max |e_v|, the sums of squares (rms over several flights) and the largest
per-frame increment |e_{k+1} - e_k| over consecutive frames with both estimates finite.
"""
from __future__ import annotations

import msgspec
import numpy as np

from schemas.frames import vec3

Vec3 = tuple[float, float, float]


class FusedErrorFigures(msgspec.Struct, frozen=True, kw_only=True):
    """Over ``steps`` frames with a finite estimate, per axis (n, e, d): pos_max_m / vel_max_mps:
    largest |e_p| [m] / |e_v| [m/s]; pos_sq_sum_m2 / vel_sq_sum_m2ps2: sums of e_p^2 [m^2] /
    e_v^2 [m^2/s^2]; pos_increment_max_m / vel_increment_max_mps: largest |e_{k+1} - e_k|."""

    steps: int
    pos_max_m: Vec3
    vel_max_mps: Vec3
    pos_sq_sum_m2: Vec3
    vel_sq_sum_m2ps2: Vec3
    pos_increment_max_m: Vec3
    vel_increment_max_mps: Vec3


def fused_error_figures(x_true: np.ndarray, x_hat: np.ndarray) -> FusedErrorFigures:
    """The module doc's figures from (K, 6) arrays [p_ned, v_ned] of the truth and the estimate."""
    e = x_hat - x_true
    ok = np.isfinite(e).all(axis=1)
    good = e[ok]
    inc = np.abs(e[1:] - e[:-1])[ok[1:] & ok[:-1]]
    peak = np.abs(good).max(axis=0) if len(good) else np.zeros(6)
    inc_peak = inc.max(axis=0) if len(inc) else np.zeros(6)
    sq = (good ** 2).sum(axis=0)
    return FusedErrorFigures(
        steps=int(ok.sum()), pos_max_m=vec3(peak[:3]), vel_max_mps=vec3(peak[3:]),
        pos_sq_sum_m2=vec3(sq[:3]), vel_sq_sum_m2ps2=vec3(sq[3:]),
        pos_increment_max_m=vec3(inc_peak[:3]), vel_increment_max_mps=vec3(inc_peak[3:]))

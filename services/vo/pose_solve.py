"""Camera position from tracked ground points with known attitude and altitude.

``linear_position``: each point gives p_xy = G_xy - h d_xy / d_z (ray-plane
intersection solved for the camera); the robust centre is the median.
``refine_pose``: Gauss-Newton on the pose (rotation correction and p, 6 unknowns)
minimising Huber-weighted reprojection error plus a range-finder prior on p_z and an
autopilot prior on the attitude (one 6x6 normal-equation solve per iteration): with few
corners the attitude stays the autopilot's, with many the image refines it.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from schemas.frames import rotvec_to_matrix
from services.vo.ground_geometry import GroundCameraModel


def linear_position(model: GroundCameraModel, pixels: np.ndarray, ground: np.ndarray,
                    R_wb: np.ndarray, h_m: float) -> np.ndarray:
    """Per-point camera positions (N, 2) [m] (NaN where the ray misses the ground)."""
    d = model.world_rays(pixels, R_wb)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(d[:, 2] > 1e-6, h_m / d[:, 2], np.nan)
    return ground - s[:, None] * d[:, :2]


def _skew(w: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices [w]x of (N, 3) vectors."""
    z = np.zeros(len(w))
    return np.stack((np.stack((z, -w[:, 2], w[:, 1]), 1), np.stack((w[:, 2], z, -w[:, 0]), 1),
                     np.stack((-w[:, 1], w[:, 0], z), 1)), 1)


class PosePrior(NamedTuple):
    """Priors of the refinement: p_z from the range finder, attitude from the autopilot.

    z_m / z_sigma_m: prior p_z and its std [m]; att_sigma_rad: autopilot attitude std [rad].
    """

    z_m: float
    z_sigma_m: float
    att_sigma_rad: float


def refine_pose(model: GroundCameraModel, pixels: np.ndarray, ground: np.ndarray,
                R_wb: np.ndarray, p0: np.ndarray, prior: PosePrior,
                pixel_sigma_px: float, huber_px: float, iterations: int,
                keep_going: Callable[[], bool]) -> tuple[np.ndarray, np.ndarray, int, float]:
    """(p (3,), R_wb (3, 3), iterations done, rms pixel residual) from (p0, R_wb).

    Gauss-Newton over [dtheta (world-frame rotation, 3), p (3)]: X_c = R_cw (G - p),
    dX_c/dtheta = R_cw [G - p]x, dX_c/dp = -R_cw; Huber weights on the pixel residuals;
    priors on p_z and on the rotation away from the autopilot's. ``keep_going()`` is asked
    before each iteration (the anytime check).
    """
    p = np.asarray(p0, dtype=float).copy()
    R = np.asarray(R_wb, dtype=float).copy()
    theta = np.zeros(3)
    fx, fy = model.K[0, 0], model.K[1, 1]
    G3 = np.column_stack((ground, np.zeros(len(ground))))
    done, rms = 0, float("nan")
    for _ in range(iterations):
        if not keep_going():
            break
        R_cw = (R @ model.R_bc).T
        uv, X_c = model.project(ground, R, p)
        r = (uv - pixels).ravel()
        a = np.abs(r)
        w = np.where(a <= huber_px, 1.0, huber_px / np.maximum(a, 1e-12)) / pixel_sigma_px ** 2
        iz = 1.0 / X_c[:, 2]
        zero = np.zeros_like(iz)
        J_proj = np.stack((np.stack((fx * iz, zero, -fx * X_c[:, 0] * iz ** 2), 1),
                           np.stack((zero, fy * iz, -fy * X_c[:, 1] * iz ** 2), 1)), 1)  # (N, 2, 3)
        J_theta = J_proj @ (R_cw @ _skew(G3 - p))
        J_p = -J_proj @ R_cw
        J = np.concatenate((J_theta, J_p), axis=2).reshape(-1, 6)
        Jw = J * w[:, None]
        A = J.T @ Jw
        b = -(Jw.T @ r)
        A[:3, :3] += np.eye(3) / prior.att_sigma_rad ** 2
        b[:3] -= theta / prior.att_sigma_rad ** 2
        A[5, 5] += 1.0 / prior.z_sigma_m ** 2
        b[5] -= (p[2] - prior.z_m) / prior.z_sigma_m ** 2
        step = np.linalg.solve(A, b)
        theta += step[:3]
        R = rotvec_to_matrix(step[:3]) @ R
        p += step[3:]
        done += 1
        rms = float(np.sqrt(np.mean(r ** 2)))
        if float(np.abs(step).max()) < 1e-7:
            break
    return p, R, done, rms

"""Pinhole camera over the ground plane z = 0 (NED): rays, back-projection, projection.

A pixel (u, v) has the world ray d = R_wc K^-1 (u, v, 1)^T with R_wc = R_wb R_bc; the
camera at p (NED, p_z = -h) sees the ground point G = p + (h / d_z) d (ray-plane
intersection). All arrays are float64; pixels (N, 2), ground points (N, 2) [m].
"""
from __future__ import annotations

import numpy as np

from schemas.frames import quat_to_matrix
from schemas.messages import CameraInfo


class GroundCameraModel:
    """Intrinsics K and mounting R_bc of a rectified camera, from CameraInfo."""

    def __init__(self, info: CameraInfo) -> None:
        self.K = np.asarray(info.k, dtype=float).reshape(3, 3)
        self.K_inv = np.linalg.inv(self.K)
        self.R_bc = quat_to_matrix(info.q_body_cam)
        self.width, self.height = info.width, info.height

    def world_rays(self, pixels: np.ndarray, R_wb: np.ndarray) -> np.ndarray:
        """(N, 3) world-frame rays (unnormalised) of pixels (N, 2)."""
        hom = np.column_stack((pixels, np.ones(len(pixels))))
        return hom @ (R_wb @ self.R_bc @ self.K_inv).T

    def back_project(self, pixels: np.ndarray, R_wb: np.ndarray, p_ned: np.ndarray) -> np.ndarray:
        """Ground points (N, 2) [m] seen at pixels (N, 2) from camera position p_ned (3,).

        Rays that do not hit the ground (d_z <= 0) give NaN.
        """
        d = self.world_rays(pixels, R_wb)
        h = -p_ned[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(d[:, 2] > 1e-6, h / d[:, 2], np.nan)
        return p_ned[:2] + s[:, None] * d[:, :2]

    def project(self, ground: np.ndarray, R_wb: np.ndarray, p_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of ground points (N, 2) and the camera-frame points (N, 3)."""
        R_cw = (R_wb @ self.R_bc).T
        X_w = np.column_stack((ground - p_ned[:2], np.full(len(ground), -p_ned[2])))
        X_c = X_w @ R_cw.T
        uvw = X_c @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3], X_c

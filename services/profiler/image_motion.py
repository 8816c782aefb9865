"""Image motion of a downward camera, measured in a video and predicted from a pose log:
the signal that finds a video's clock offset against an autopilot log.

- Measured: the median KLT displacement (pyramidal Lucas-Kanade) of the corners in the
  central crop from frame k to k+1 (the image content's motion, +x right, +y down [px])
  / dt, at the frames' midpoint (phase correlation failed on ~1 pair in 5 of the sim's
  frames; the median of tracked corners did not).
- Predicted: the ground point under the image centre at t (ray R_wc K^-1 (cx, cy, 1)
  from the camera at p(t), cut with the ground z_ned = 0) projected into the camera at
  t + T (pinhole, R_wc = R_wb(t + T) R_bc): its pixel minus (cx, cy), / T [px/s], at the
  midpoint t + T / 2. R_bc from CameraInfo.q_body_cam; the lens distortion is left out
  (the centre crop is where it is least).
"""
from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from schemas.frames import quat_to_matrix
from schemas.messages import CameraInfo
from services.profiler.pose_log import PoseLog

#: share of the image (each side) whose corners are tracked
CROP = 0.6
#: corners tracked per frame pair, KLT window [px] and pyramid levels (motion up to ~100 px)
N_CORNERS, KLT_WINDOW_PX, KLT_LEVELS = 150, 21, 4


def _centre_mask(shape: tuple[int, ...]) -> np.ndarray:
    h, w = shape[:2]
    dh, dw = int(h * (1 - CROP) / 2), int(w * (1 - CROP) / 2)
    mask = np.zeros((h, w), np.uint8)
    mask[dh:h - dh, dw:w - dw] = 255
    return mask


def _shift(prev: np.ndarray, cur: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Median KLT displacement of the centre corners (NaN when none is tracked) [px]."""
    p0 = cv2.goodFeaturesToTrack(prev, N_CORNERS, 0.01, 8, mask=mask)
    if p0 is None:
        return (np.nan, np.nan)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=(KLT_WINDOW_PX, KLT_WINDOW_PX),
                                         maxLevel=KLT_LEVELS)
    ok = st.ravel() == 1
    if ok.sum() < 5:
        return (np.nan, np.nan)
    d = np.median((p1 - p0).reshape(-1, 2)[ok], axis=0)
    return (float(d[0]), float(d[1]))


def measured_flow(images: Iterable[np.ndarray], t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(midpoints (M,) [s], content motion (M, 2) [px/s]) of gray uint8 frames at t_s
    (frame pairs without a tracked corner left out)."""
    shifts: list[tuple[float, float]] = []
    prev: np.ndarray | None = None
    for img in images:
        if prev is None:
            mask = _centre_mask(img.shape)
        else:
            shifts.append(_shift(prev, img, mask))
        prev = img
    n = len(shifts)
    mid = 0.5 * (t_s[:-1] + t_s[1:])[:n]
    flow = np.array(shifts).reshape(-1, 2) / np.diff(t_s)[:n, None]
    ok = np.all(np.isfinite(flow), axis=1)
    return mid[ok], flow[ok]


def predicted_flow(log: PoseLog, camera: CameraInfo, t_s: np.ndarray, period_s: float) -> np.ndarray:
    """Image motion [px/s] (N, 2) of the centre ground point from t_s to t_s + period_s
    (module doc), on the log's clock."""
    K = np.array(camera.k, float).reshape(3, 3)
    R_bc = quat_to_matrix(np.asarray(camera.q_body_cam, float))
    R0 = log.attitude_at(t_s).as_matrix() @ R_bc
    R1 = log.attitude_at(t_s + period_s).as_matrix() @ R_bc
    p0, p1 = log.position_at(t_s), log.position_at(t_s + period_s)
    ray = R0 @ np.linalg.solve(K, [K[0, 2], K[1, 2], 1.0])
    s = -p0[:, 2] / np.where(np.abs(ray[:, 2]) > 1e-6, ray[:, 2], np.nan)
    ground = p0 + s[:, None] * ray
    x_c = np.einsum("nji,nj->ni", R1, ground - p1)
    uv = (x_c @ K.T)[:, :2] / x_c[:, 2:3]
    return (uv - K[:2, 2]) / period_s


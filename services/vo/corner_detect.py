"""Anytime corner detection: cv2.goodFeaturesToTrack cell by cell on a grid, cells with
the fewest tracked corners first, until #C is reached or the frame budget runs out."""
from __future__ import annotations

import time
from collections.abc import Callable

import cv2
import numpy as np


def _cell_counts(points: np.ndarray, width: int, height: int, nx: int, ny: int) -> np.ndarray:
    counts = np.zeros((ny, nx), dtype=int)
    if len(points):
        ix = np.clip((points[:, 0] * nx / width).astype(int), 0, nx - 1)
        iy = np.clip((points[:, 1] * ny / height).astype(int), 0, ny - 1)
        np.add.at(counts, (iy, ix), 1)
    return counts


def detect_corners(image: np.ndarray, existing: np.ndarray, n_wanted: int, nx: int, ny: int,
                   quality_level: float, min_distance_px: float,
                   may_detect_cell: Callable[[], bool],
                   on_cell_done: Callable[[float], None],
                   now_s: Callable[[], float] = time.perf_counter) -> np.ndarray:
    """New corners (M, 2) float32 away from ``existing`` (N, 2), at most n_wanted.

    ``may_detect_cell()`` is asked before each cell; ``on_cell_done(seconds)`` reports
    each cell's cost on the clock ``now_s`` from that question on (for the stage-cost model).
    """
    height, width = image.shape
    if n_wanted <= 0:
        return np.empty((0, 2), np.float32)
    counts = _cell_counts(existing, width, height, nx, ny)
    per_cell = int(np.ceil((len(existing) + n_wanted) / (nx * ny)))
    mask = np.full(image.shape, 255, np.uint8)
    radius = max(int(min_distance_px), 1)
    for x, y in existing.astype(int):
        cv2.circle(mask, (int(x), int(y)), radius, 0, -1)
    found: list[np.ndarray] = []
    total = 0
    for flat in np.argsort(counts, axis=None, kind="stable"):
        iy, ix = divmod(int(flat), nx)
        want = min(per_cell - counts[iy, ix], n_wanted - total)
        if want <= 0:
            continue
        t0 = now_s()
        if not may_detect_cell():
            break
        x0, x1 = ix * width // nx, (ix + 1) * width // nx
        y0, y1 = iy * height // ny, (iy + 1) * height // ny
        pts = cv2.goodFeaturesToTrack(image[y0:y1, x0:x1], want, quality_level, min_distance_px,
                                      mask=mask[y0:y1, x0:x1], blockSize=5)
        on_cell_done(now_s() - t0)
        if pts is not None:
            pts = pts.reshape(-1, 2) + np.array([x0, y0], np.float32)
            found.append(pts)
            total += len(pts)
        if total >= n_wanted:
            break
    return np.concatenate(found) if found else np.empty((0, 2), np.float32)

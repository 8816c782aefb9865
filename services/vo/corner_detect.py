"""Anytime corner detection: cv2.goodFeaturesToTrack cell by cell on a grid, cells with
the fewest tracked corners first, until #C is reached or the frame budget runs out.

A corner must pass two thresholds on the Shi-Tomasi response (the smaller eigenvalue of
the gradient structure tensor, cv2.cornerMinEigenVal): quality_level times the best in
its cell (OpenCV's relative one) and an absolute floor min_eigen, so a blank cell, whose
best response is sensor noise, gives no corners at all."""
from __future__ import annotations

import time
from collections.abc import Callable

import cv2
import numpy as np

_BLOCK = 5  # structure tensor window [px]


def _cell_counts(points: np.ndarray, width: int, height: int, nx: int, ny: int) -> np.ndarray:
    counts = np.zeros((ny, nx), dtype=int)
    if len(points):
        ix = np.clip((points[:, 0] * nx / width).astype(int), 0, nx - 1)
        iy = np.clip((points[:, 1] * ny / height).astype(int), 0, ny - 1)
        np.add.at(counts, (iy, ix), 1)
    return counts


def _cell_corners(cell: np.ndarray, mask: np.ndarray, want: int, quality_level: float,
                  min_distance_px: float, min_eigen: float) -> np.ndarray | None:
    """Corners of one cell above max(quality_level * best, min_eigen), or None."""
    best = float(cv2.cornerMinEigenVal(cell, _BLOCK).max())
    if best < min_eigen:
        return None
    level = min(max(quality_level, min_eigen / best), 1.0)
    return cv2.goodFeaturesToTrack(cell, want, level, min_distance_px, mask=mask, blockSize=_BLOCK)


def detect_corners(image: np.ndarray, existing: np.ndarray, n_wanted: int, nx: int, ny: int,
                   quality_level: float, min_distance_px: float, min_eigen: float,
                   may_detect_cell: Callable[[], bool],
                   on_cell_done: Callable[[float], None],
                   now_s: Callable[[], float] = time.perf_counter, max_cells: int | None = None) -> np.ndarray:
    """New corners (M, 2) float32 away from ``existing`` (N, 2), at most n_wanted.

    ``may_detect_cell()`` is asked before each cell; ``on_cell_done(seconds)`` reports
    each cell's cost on the clock ``now_s`` from that question on (for the stage-cost model).
    min_eigen: the absolute floor of the Shi-Tomasi response (cv2.cornerMinEigenVal units).
    max_cells: cells the caller expects to afford; each cell's quota is raised to
    n_wanted / max_cells so that those cells alone can refill the map.
    """
    height, width = image.shape
    if n_wanted <= 0:
        return np.empty((0, 2), np.float32)
    counts = _cell_counts(existing, width, height, nx, ny)
    per_cell = int(np.ceil((len(existing) + n_wanted) / (nx * ny)))
    if max_cells:
        per_cell = max(per_cell, int(np.ceil(n_wanted / max_cells)))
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
        pts = _cell_corners(image[y0:y1, x0:x1], mask[y0:y1, x0:x1], want, quality_level,
                            min_distance_px, min_eigen)
        on_cell_done(now_s() - t0)
        if pts is not None:
            pts = pts.reshape(-1, 2) + np.array([x0, y0], np.float32)
            found.append(pts)
            total += len(pts)
        if total >= n_wanted:
            break
    return np.concatenate(found) if found else np.empty((0, 2), np.float32)

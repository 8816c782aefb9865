"""CameraFrame <-> image array: the one place that knows the mono8 row layout.

A ``mono8`` CameraFrame holds ``height`` rows of ``step`` bytes each (``step >= width``,
padding at the row ends); the image is the first ``width`` bytes of every row.
"""
from __future__ import annotations

import numpy as np

from schemas.messages import CameraFrame


def frame_to_image(frame: CameraFrame) -> np.ndarray:
    """(height, width) uint8 read-only view of a frame's pixels (no copy)."""
    rows = np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.step)
    return rows[:, :frame.width]


def image_to_frame(image: np.ndarray, *, seq: int = 0, stamp_ns: int = 0,
                   camera_id: str = "down") -> CameraFrame:
    """A mono8 CameraFrame of a (height, width) uint8 image (rows packed, step = width)."""
    if image.ndim != 2 or image.dtype != np.uint8:
        raise ValueError(f"a mono8 image is a 2-D uint8 array, not {image.dtype} {image.shape}")
    h, w = image.shape
    return CameraFrame(seq=seq, stamp_ns=stamp_ns, width=w, height=h, step=w,
                       camera_id=camera_id, data=np.ascontiguousarray(image).tobytes())

"""OpenCV VideoCapture source: a device index, a video file, or a GStreamer/RTSP URL."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def open_capture(source: str) -> cv2.VideoCapture:
    """VideoCapture for "0"/"1" (device index), a path, or a URL; raises OSError if it cannot open."""
    cap = cv2.VideoCapture(int(source)) if source.isdigit() else cv2.VideoCapture(source)
    if not cap.isOpened():
        raise OSError(f"cannot open video source {source!r}")
    return cap


def next_file_frame_s(next_s: float, now_s: float, period_s: float) -> float:
    """When a video file's next frame is due [s]: one period after the last one, but never
    more than one period before now (after a stall the file does not race to catch up)."""
    return max(next_s + period_s, now_s - period_s)


class VideoSource:
    """``read() -> (image, device_stamp_ns | None)`` or None at end of stream / error."""

    def __init__(self, source: str, use_device_timestamp: bool = False) -> None:
        self.source = source
        self.cap = open_capture(source)
        self.use_device_timestamp = use_device_timestamp
        self.failures = 0
        fps = self.cap.get(cv2.CAP_PROP_FPS) if Path(source).is_file() else 0.0
        #: frame period of a video file [s] (0 for devices and streams, which pace themselves)
        self.file_period_s = 1.0 / fps if fps > 0 else 0.0

    def read(self) -> tuple[np.ndarray, int | None] | None:
        ok, image = self.cap.read()
        if not ok or image is None:
            self.failures += 1
            return None
        stamp = None
        if self.use_device_timestamp:
            ms = self.cap.get(cv2.CAP_PROP_POS_MSEC)
            stamp = int(ms * 1e6) if ms > 0 else None
        return image, stamp

    def close(self) -> None:
        self.cap.release()

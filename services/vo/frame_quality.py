"""Frame checks before VO: blank, saturated or frozen frames are flagged, not tracked."""
from __future__ import annotations

import enum

import cv2
import msgspec
import numpy as np


class FrameCheckConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """min_std: below this gray-level std the frame has no texture (blank) [0..255].
    dark_mean / bright_mean: mean gray outside [dark_mean, bright_mean] is under/over-exposed.
    """

    min_std: float = 4.0
    dark_mean: float = 8.0
    bright_mean: float = 247.0


class FrameVerdict(enum.Enum):
    OK = "ok"
    BLANK = "blank"
    SATURATED = "saturated"
    FROZEN = "frozen"


def check_frame(image: np.ndarray, previous: np.ndarray | None, config: FrameCheckConfig) -> FrameVerdict:
    """Classify a mono8 frame (H, W); ``previous`` is the last frame seen (or None)."""
    mean, std = (float(v[0][0]) for v in cv2.meanStdDev(image))
    if mean < config.dark_mean or mean > config.bright_mean:
        return FrameVerdict.SATURATED
    if std < config.min_std:
        return FrameVerdict.BLANK
    if previous is not None and previous.shape == image.shape and np.array_equal(previous, image):
        return FrameVerdict.FROZEN
    return FrameVerdict.OK

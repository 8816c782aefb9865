"""Frame checks before VO: blank, saturated or frozen frames are flagged, not tracked.

The gate is whole-frame (mean and std of the gray levels) and local: the frame is cut into
cells_x x cells_y cells and a cell counts as textured when its own gray-level std reaches
min_std and its mean is within the exposure limits. The textured fraction of the cells
says how much of the view the VO can track; too little is LOW_TEXTURE (the VO still
tracks, DEGRADED, with its sigma inflated by the inverse fraction)."""
from __future__ import annotations

import enum

import cv2
import msgspec
import numpy as np


class FrameCheckConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """min_std: below this gray-level std the frame (or a cell) has no texture [0..255].
    dark_mean / bright_mean: mean gray outside [dark_mean, bright_mean] is under/over-exposed.
    cells_x / cells_y: the local gate's grid. min_textured_fraction: below this fraction of
    textured cells the frame is LOW_TEXTURE [0..1].
    """

    min_std: float = 4.0
    dark_mean: float = 8.0
    bright_mean: float = 247.0
    cells_x: int = 4
    cells_y: int = 3
    min_textured_fraction: float = 0.5


class FrameVerdict(enum.Enum):
    OK = "ok"
    LOW_TEXTURE = "low_texture"
    BLANK = "blank"
    SATURATED = "saturated"
    FROZEN = "frozen"


class FrameCheck(msgspec.Struct, frozen=True):
    """verdict; mean_gray: the frame's mean [0..255]; textured_fraction: of the cells [0..1]."""

    verdict: FrameVerdict
    mean_gray: float
    textured_fraction: float


def textured_fraction(image: np.ndarray, config: FrameCheckConfig) -> float:
    """Fraction of the grid cells whose std >= min_std and mean is within the exposure limits."""
    height, width = image.shape
    good = 0
    for iy in range(config.cells_y):
        for ix in range(config.cells_x):
            cell = image[iy * height // config.cells_y:(iy + 1) * height // config.cells_y,
                         ix * width // config.cells_x:(ix + 1) * width // config.cells_x]
            mean, std = (float(v[0][0]) for v in cv2.meanStdDev(cell))
            good += std >= config.min_std and config.dark_mean <= mean <= config.bright_mean
    return good / (config.cells_x * config.cells_y)


def check_frame(image: np.ndarray, previous: np.ndarray | None, config: FrameCheckConfig) -> FrameCheck:
    """Classify a mono8 frame (H, W); ``previous`` is the last frame seen (or None)."""
    mean, std = (float(v[0][0]) for v in cv2.meanStdDev(image))
    if mean < config.dark_mean or mean > config.bright_mean:
        return FrameCheck(FrameVerdict.SATURATED, mean, 0.0)
    if std < config.min_std:
        return FrameCheck(FrameVerdict.BLANK, mean, 0.0)
    if previous is not None and previous.shape == image.shape and np.array_equal(previous, image):
        return FrameCheck(FrameVerdict.FROZEN, mean, 0.0)
    fraction = textured_fraction(image, config)
    if fraction == 0.0:
        return FrameCheck(FrameVerdict.BLANK, mean, 0.0)
    verdict = FrameVerdict.LOW_TEXTURE if fraction < config.min_textured_fraction else FrameVerdict.OK
    return FrameCheck(verdict, mean, fraction)

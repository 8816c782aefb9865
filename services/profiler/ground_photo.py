"""Grounds the profiler's synthetic flights can be drawn over: the sim's own mat, or a
real photograph (scikit-image's grass, gravel and brick, shipped offline with the
package: `pip install scikit-image`) tiled over the mat at the renderer's texel size,
with the renderer's pyramid levels and wrap-around margins rebuilt from it."""
from __future__ import annotations

import cv2
import numpy as np

from services.sim.camera_render import CameraRenderConfig, GroundCamera

#: the grounds by name ("mat": the renderer's own)
GROUNDS = ("mat", "grass", "gravel", "brick")


def camera_with_ground(camera: GroundCamera, tile: np.ndarray) -> GroundCamera:
    """``camera`` whose ground mat is ``tile`` (a gray photograph, texels of the camera's
    texture_m_per_px) repeated over the mat (its texture levels replaced)."""
    c = camera.config
    size, margin = c.texture_size_px, max(c.texture_margin_px, 0)
    reps = -(-size // tile.shape[0]), -(-size // tile.shape[1])
    level = np.ascontiguousarray(np.tile(tile, reps)[:size, :size])
    padded = []
    for _ in camera._padded:
        padded.append(np.pad(level, ((0, margin), (0, margin)), mode="wrap"))
        level = cv2.pyrDown(level)
    camera._padded = tuple(padded)
    return camera


def ground_camera(ground: str, config: CameraRenderConfig) -> GroundCamera:
    """The sim camera over ``ground`` (GROUNDS)."""
    if ground not in GROUNDS:
        raise ValueError(f"ground {ground!r}: one of {', '.join(GROUNDS)}")
    camera = GroundCamera(config)
    if ground == "mat":
        return camera
    try:
        import skimage.data
    except ImportError:
        raise ValueError(f"ground {ground!r} needs scikit-image (pip install 'contractflight[grounds]')") from None
    return camera_with_ground(camera, getattr(skimage.data, ground)())

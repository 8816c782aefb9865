"""The sim's downward camera renderer: geometry, determinism, robustness (real OpenCV)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.sim.camera_render import CameraRenderConfig, GroundCamera

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _q(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return np.array([w, x, y, z])


@pytest.fixture(scope="module")
def camera() -> GroundCamera:
    return GroundCamera(CameraRenderConfig(noise_std=0.0, exposure_jitter=0.0))


def test_frame_is_mono8_of_configured_size_and_info_matches(camera):
    img = camera.render(np.array([0.0, 0.0, -1.0]), LEVEL)
    assert img.shape == (480, 640) and img.dtype == np.uint8
    info = camera.camera_info()
    assert (info.width, info.height) == (640, 480)
    assert info.k == (400.0, 0.0, 319.5, 0.0, 400.0, 239.5, 0.0, 0.0, 1.0)
    assert info.rectified and info.distortion_model == "none"


def test_moving_north_shifts_image_down_by_f_times_dx_over_height(camera):
    a = camera.render(np.array([0.0, 0.0, -1.0]), LEVEL).astype(np.float32)
    b = camera.render(np.array([0.05, 0.0, -1.0]), LEVEL).astype(np.float32)
    (du, dv), _ = cv2.phaseCorrelate(a, b)
    assert abs(du) < 0.5 and dv == pytest.approx(400.0 * 0.05 / 1.0, abs=0.5)


def test_moving_east_shifts_image_left(camera):
    a = camera.render(np.array([0.0, 0.0, -2.0]), LEVEL).astype(np.float32)
    b = camera.render(np.array([0.0, 0.1, -2.0]), LEVEL).astype(np.float32)
    (du, dv), _ = cv2.phaseCorrelate(a, b)
    assert abs(dv) < 0.5 and du == pytest.approx(-400.0 * 0.1 / 2.0, abs=0.5)


def test_ground_has_many_corners_at_one_metre_and_contrast_at_twenty(camera):
    img = camera.render(np.array([0.0, 0.0, -1.0]), LEVEL)
    corners = cv2.goodFeaturesToTrack(img, 1000, 0.01, 7)
    assert corners is not None and len(corners) >= 300
    high = camera.render(np.array([0.0, 0.0, -20.0]), LEVEL)
    assert high.std() > 20.0


def test_noise_is_deterministic_given_a_generator():
    cam = GroundCamera(CameraRenderConfig(noise_std=3.0, exposure_jitter=0.02, blur_sigma_px=0.7))
    p = np.array([0.2, -0.3, -1.5])
    a = cam.render(p, LEVEL, np.random.default_rng(3))
    b = cam.render(p, LEVEL, np.random.default_rng(3))
    c = cam.render(p, LEVEL, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    clean = cam.render_clean(p, LEVEL).astype(float)
    assert 1.0 < np.std(a.astype(float) - clean) < 15.0


def test_rays_above_horizon_see_sky_not_mirrored_ground(camera):
    img = camera.render(np.array([0.0, 0.0, -1.0]), _q(roll=1.3))
    sky = img == camera.config.sky_gray
    assert 0.05 < sky.mean() < 0.95


def test_camera_on_or_below_ground_renders_without_error(camera):
    img = camera.render(np.array([0.0, 0.0, 0.3]), _q(yaw=0.4))
    assert img.shape == (480, 640)


@pytest.mark.parametrize("position, q", [
    ([np.nan, 0.0, -1.0], LEVEL), ([0.0, 0.0], LEVEL), ([0.0, 0.0, -1.0], [0.0, 0.0, 0.0, 0.0]),
])
def test_bad_pose_raises_value_error(camera, position, q):
    with pytest.raises(ValueError):
        camera.render(np.array(position), np.array(q))


def test_in_bounds_warp_matches_the_wrapped_warp_across_tile_seams():
    """The margin is speed only: frames straddling a tile edge (and one whole tile away)
    equal the BORDER_WRAP rendering of the same pose, up to texel-coordinate rounding."""
    def small(margin_px: int) -> CameraRenderConfig:
        return CameraRenderConfig(texture_size_px=512, noise_std=0.0, exposure_jitter=0.0,
                                  texture_margin_px=margin_px)

    fast = GroundCamera(small(1536))
    wrapped = GroundCamera(small(0))
    tile_m = 512 * fast.config.texture_m_per_px
    for p, q in (([tile_m, tile_m, -1.0], LEVEL), ([-0.1, 2.5 * tile_m, -1.3], _q(yaw=0.7, pitch=0.2)),
                 ([5 * tile_m + 0.3, -3 * tile_m, -4.0], _q(roll=0.3))):
        a = fast.render_clean(np.array(p), q).astype(int)
        b = wrapped.render_clean(np.array(p), q).astype(int)
        diff = np.abs(a - b)
        assert diff.max() <= 1 and (diff > 0).mean() < 0.005
    a = fast.render_clean(np.array([0.2, -0.4, -1.0]), LEVEL)
    b = fast.render_clean(np.array([0.2 + tile_m, -0.4 - 2 * tile_m, -1.0]), LEVEL)
    assert (np.abs(a.astype(int) - b) > 1).mean() == 0.0


def test_exposure_gain_scales_the_frame_before_saturation():
    cam = GroundCamera(CameraRenderConfig(noise_std=0.0, exposure_jitter=0.05))
    p = np.array([0.3, 0.1, -1.2])
    clean = cam.render_clean(p, LEVEL).astype(float)
    gains = [np.median(cam.render(p, LEVEL, np.random.default_rng(s)).astype(float)[clean > 20] / clean[clean > 20])
             for s in range(30)]
    assert np.mean(gains) == pytest.approx(1.0, abs=0.03) and np.std(gains) == pytest.approx(0.05, rel=0.4)

"""IMU and range-finder models (pure core) and the camera seen through the simulator."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from schemas.frames import from_euler
from services.sim.physics import BodyState
from services.sim.sensors import ImuModel, RangeFinderModel
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import GRAVITY_MPS2, ImuConfig, RangeFinderConfig


def _state(t_ns=0, q=(1.0, 0.0, 0.0, 0.0), h=1.0, rates=(0.0, 0.0, 0.0)):
    return BodyState(t_ns=t_ns, position_ned_m=(0.0, 0.0, -h), velocity_ned_mps=(0.0, 0.0, 0.0), q_wxyz=q,
                     rates_radps=rates, specific_force_body_mps2=(0.0, 0.0, -GRAVITY_MPS2),
                     on_ground=False, height_agl_m=h)


def test_imu_at_rest_reads_minus_g_on_body_z_with_configured_noise():
    cfg = ImuConfig(accel_bias_init_mps2=0.0, gyro_bias_init_radps=0.0, accel_bias_walk_mps2_sqrt_s=0.0,
                    gyro_bias_walk_radps_sqrt_s=0.0)
    imu, rng = ImuModel(cfg, np.random.default_rng(0)), np.random.default_rng(1)
    s = [imu.sample(_state(), k * 4_000_000, rng) for k in range(4000)]
    az = np.array([x.accel_mps2[2] for x in s])
    gx = np.array([x.gyro_radps[0] for x in s])
    assert az.mean() == pytest.approx(-GRAVITY_MPS2, abs=0.005)
    assert az.std() == pytest.approx(cfg.accel_noise_mps2, rel=0.1)
    assert gx.std() == pytest.approx(cfg.gyro_noise_radps, rel=0.1)


def test_imu_bias_random_walk_grows_like_sqrt_time():
    cfg = ImuConfig(accel_bias_init_mps2=0.0, accel_bias_walk_mps2_sqrt_s=0.01)
    finals = []
    for seed in range(200):
        imu, rng = ImuModel(cfg, np.random.default_rng(seed)), np.random.default_rng(seed + 1000)
        for k in range(101):
            imu.sample(_state(), k * 100_000_000, rng)     # 10 s
        finals.append(imu.bias[0][0])
    assert np.std(finals) == pytest.approx(0.01 * math.sqrt(10.0), rel=0.15)


def test_imu_refuses_samples_back_in_time():
    imu, rng = ImuModel(ImuConfig()), np.random.default_rng(0)
    imu.sample(_state(), 10, rng)
    with pytest.raises(ValueError):
        imu.sample(_state(), 5, rng)


def test_range_finder_reads_height_over_cos_tilt_and_nan_beyond_limits():
    rf, rng = RangeFinderModel(RangeFinderConfig(noise_m=0.0)), np.random.default_rng(0)
    tilt = math.radians(20)
    assert rf.sample(_state(q=from_euler(tilt, 0, 0), h=2.0), 0, rng).distance_m == pytest.approx(2 / math.cos(tilt))
    assert math.isnan(rf.sample(_state(h=20.0), 0, rng).distance_m)
    assert math.isnan(rf.sample(_state(q=from_euler(1.2, 0, 0)), 0, rng).distance_m)


def test_camera_image_shifts_by_the_pinhole_prediction_when_the_sim_moves_east():
    """Fly east at 1 m altitude: the image moves by fx * dx / h pixels (pinhole)."""
    sim = Simulator(options=SimOptions(camera_enabled=True, start_position_ned_m=(0.0, 0.0, 0.0)))
    cam = sim.camera
    assert cam is not None
    q = (1.0, 0.0, 0.0, 0.0)
    a = cam.render_clean(np.array([0.0, 0.0, -1.0]), np.array(q)).astype(np.float32)
    b = cam.render_clean(np.array([0.0, 0.05, -1.0]), np.array(q)).astype(np.float32)
    (dx, dy), _ = cv2.phaseCorrelate(a, b)
    expected = cam.config.fx_px * 0.05 / 1.0
    # image top = body forward, image right = body right (east at yaw 0): moving east shifts
    # the ground left in the image
    assert math.hypot(dx, dy) == pytest.approx(expected, rel=0.05)
    assert dx == pytest.approx(-expected, rel=0.05) and abs(dy) < 1.0

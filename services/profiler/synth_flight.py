"""A synthetic flight recorded as a data set: a random smooth trajectory (trajectory.py)
seen by the sim's downward camera renderer, with IMU, autopilot attitude (truth plus a
slowly varying Gauss-Markov error) and range finder (truth plus noise) at their rates."""
from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
from scipy.spatial.transform import Rotation

from schemas.frames import vec3
from schemas.image import image_to_frame
from schemas.messages import AttitudeSample, GroundTruth, ImuSample, RangeSample
from services.profiler.dataset import DatasetWriter
from services.profiler.ground_photo import ground_camera
from services.profiler.trajectory import SmoothTrajectory, TrajectoryConfig
from services.sim.camera_render import CameraRenderConfig


class SynthFlightConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """duration_s [s]; frame_period_s: camera period T [s]; imu_per_frame: IMU samples per frame.
    range_noise_std_m [m]; attitude_noise_std_rad: std of the autopilot attitude error [rad];
    attitude_noise_tau_s: its correlation time [s]. ground: what the camera sees
    (services/profiler/ground_photo.py GROUNDS)."""

    duration_s: float = 20.0
    frame_period_s: float = 0.05
    imu_per_frame: int = 4
    range_noise_std_m: float = 0.005
    attitude_noise_std_rad: float = 0.002
    attitude_noise_tau_s: float = 1.0
    ground: str = "mat"
    trajectory: TrajectoryConfig = msgspec.field(default_factory=TrajectoryConfig)
    camera: CameraRenderConfig = msgspec.field(default_factory=lambda: CameraRenderConfig(blur_sigma_px=0.6))


def _q_tuple(rot: Rotation) -> tuple[float, float, float, float]:
    x, y, z, w = rot.as_quat()
    return (float(w), float(x), float(y), float(z))


def record_synthetic_flight(path: str | Path, config: SynthFlightConfig, seed: int) -> int:
    """Write one flight to ``path``; returns the number of frames."""
    rng = np.random.default_rng(seed)
    traj = SmoothTrajectory(config.trajectory, rng)
    camera = ground_camera(config.ground, config.camera)
    T = config.frame_period_s
    n_frames = int(round(config.duration_s / T))
    phi = math.exp(-T / config.attitude_noise_tau_s)
    att_err = rng.normal(0, config.attitude_noise_std_rad, 3)
    with DatasetWriter(path) as w:
        w.write("sim/camera_info", camera.camera_info())
        for k in range(n_frames):
            t = k * T
            stamp = int(round(t * 1e9))
            for j in range(config.imu_per_frame):
                ti = t + j * T / config.imu_per_frame
                w.write("fcu/imu", ImuSample(seq=k * config.imu_per_frame + j, stamp_ns=int(round(ti * 1e9)),
                                             accel_mps2=vec3(traj.specific_force_body(ti)),
                                             gyro_radps=vec3(traj.body_rates(ti))))
            rot, p = traj.rotation(t), traj.position(t)
            att_err = phi * att_err + math.sqrt(1 - phi ** 2) * rng.normal(0, config.attitude_noise_std_rad, 3)
            w.write("sim/truth", GroundTruth(seq=k, stamp_ns=stamp, position_ned_m=vec3(p),
                                             velocity_ned_mps=vec3(traj.velocity(t)), q_wxyz=_q_tuple(rot)))
            w.write("fcu/attitude", AttitudeSample(seq=k, stamp_ns=stamp,
                                                   q_wxyz=_q_tuple(rot * Rotation.from_rotvec(att_err))))
            true_range = -p[2] / rot.as_matrix()[2, 2]
            w.write("fcu/range", RangeSample(seq=k, stamp_ns=stamp,
                                             distance_m=float(true_range + rng.normal(0, config.range_noise_std_m))))
            img = camera.render(p, np.array(_q_tuple(rot)), rng)
            w.write("sim/camera", image_to_frame(img, seq=k, stamp_ns=stamp))
    return n_frames

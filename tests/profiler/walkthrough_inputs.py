"""Test helper: the inputs a new user brings to `contractflight profile import`, made
honestly with the project's own sim: a flight along a random smooth trajectory
(services/profiler/trajectory.py) seen by the sim's downward camera renderer and
written as a compressed video file (OpenCV's MJPG writer, like a camera's), its
calibration TOML (`camera calibrate`'s format), and the autopilot's view of the same
flight on the autopilot's own clock (attitude 50 Hz with a 2 mrad Gauss-Markov error,
position and velocity 25 Hz, range 10 Hz with 5 mm noise): a DataFlash .bin written by
tests/profiler/dataflash_log.py or a ULog .ulg by tests/profiler/ulog_log.py (both in
the documented formats), or a motion-capture pose CSV. The video starts at
``video_start_s`` of the log's clock, which only the test knows."""
from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from services.camera.calibration import save_calibration
from services.profiler.trajectory import SmoothTrajectory, TrajectoryConfig
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from tests.profiler.dataflash_log import DataFlashWriter
from tests.profiler.ulog_log import ULogWriter

FPS = 20.0


class Trajectory(Protocol):
    """What the inputs are drawn from: p(t) [m], v(t) [m/s] NED, attitude FRD -> NED."""

    def position(self, t: float) -> np.ndarray: ...

    def velocity(self, t: float) -> np.ndarray: ...

    def rotation(self, t: float) -> Rotation: ...

#: trajectory of the flight (livelier than the profiler's default: 0.1-0.4 Hz)
TRAJECTORY = TrajectoryConfig(horizontal_amp_m=0.8, freq_hz=(0.1, 0.4), yaw_amp_rad=0.3)


def flight(seed: int) -> SmoothTrajectory:
    return SmoothTrajectory(TRAJECTORY, np.random.default_rng(seed))


def _q(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def write_video(path: Path, traj: Trajectory, duration_s: float, seed: int = 0) -> GroundCamera:
    """The renderer's frames at k / FPS of the trajectory's time to an MJPG .avi."""
    camera = GroundCamera(CameraRenderConfig(blur_sigma_px=0.6))
    rng = np.random.default_rng(seed)
    c = camera.config
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), FPS, (c.width_px, c.height_px), False)
    assert out.isOpened()
    for k in range(int(round(duration_s * FPS))):
        t = k / FPS
        out.write(camera.render(traj.position(t), _q(traj.rotation(t)), rng))
    out.release()
    return camera


def write_calibration(path: Path, camera: GroundCamera) -> None:
    save_calibration(camera.camera_info(), path)


def autopilot_samples(traj: Trajectory, video_start_s: float, log_s: float,
                      seed: int = 1) -> Iterator[tuple[str, float, Rotation | np.ndarray | float]]:
    """(stream, t_log [s], value) of the autopilot's log of the flight (trajectory time
    t = t_log - video_start_s): "att" its attitude estimate at 50 Hz (2 mrad Gauss-Markov
    error), "pos" p and v at 25 Hz (np.r_[p, v]), "range" at 10 Hz (5 mm noise)."""
    rng = np.random.default_rng(seed)
    phi, err = math.exp(-0.02), rng.normal(0, 0.002, 3)
    for k in range(int(log_s * 50)):
        t_log = k * 0.02
        t = t_log - video_start_s
        rot = traj.rotation(t)
        err = phi * err + math.sqrt(1 - phi ** 2) * rng.normal(0, 0.002, 3)
        yield "att", t_log, rot * Rotation.from_rotvec(err)
        if k % 2 == 0:
            yield "pos", t_log, np.r_[traj.position(t), traj.velocity(t)]
        if k % 5 == 0:
            yield "range", t_log, float(-traj.position(t)[2] / rot.as_matrix()[2, 2] + rng.normal(0, 0.005))


def write_dataflash(path: Path, traj: Trajectory, video_start_s: float, log_s: float, seed: int = 1) -> None:
    """The autopilot log as ArduPilot writes it: ATT (deg), XKF1 (core 0), RFND."""
    w = DataFlashWriter()
    w.define("ATT", ["TimeUS", "Roll", "Pitch", "Yaw"], "Qfff")
    w.define("XKF1", ["TimeUS", "C", "VN", "VE", "VD", "PN", "PE", "PD"], "QBffffff")
    w.define("RFND", ["TimeUS", "Instance", "Dist"], "QBf")
    for _, t_log, value in autopilot_samples(traj, video_start_s, log_s, seed):
        us = int(round(t_log * 1e6))
        if isinstance(value, Rotation):
            yaw, pitch, roll = value.as_euler("ZYX", degrees=True)
            w.write("ATT", [us, roll, pitch, yaw])
        elif isinstance(value, np.ndarray):
            w.write("XKF1", [us, 0, *value[3:], *value[:3]])
        else:
            w.write("RFND", [us, 0, value])
    w.save(path)


def write_ulog(path: Path, traj: Trajectory, video_start_s: float, log_s: float, seed: int = 1) -> None:
    """The autopilot log as PX4 writes it: vehicle_attitude, vehicle_local_position,
    distance_sensor."""
    w = ULogWriter()
    w.topic("vehicle_attitude", [("uint64_t", "timestamp"), ("float[4]", "q")])
    w.topic("vehicle_local_position",
            [("uint64_t", "timestamp")] + [("float", n) for n in ("x", "y", "z", "vx", "vy", "vz")])
    w.topic("distance_sensor", [("uint64_t", "timestamp"), ("float", "current_distance")])
    for _, t_log, value in autopilot_samples(traj, video_start_s, log_s, seed):
        us = int(round(t_log * 1e6))
        if isinstance(value, Rotation):
            w.write("vehicle_attitude", [us, *_q(value)])
        elif isinstance(value, np.ndarray):
            w.write("vehicle_local_position", [us, *value])
        else:
            w.write("distance_sensor", [us, value])
    w.save(path)


def write_pose_csv(path: Path, traj: Trajectory, start_s: float, log_s: float, rate_hz: float = 100.0) -> None:
    """A motion-capture export (x north, y west, z up; body x forward, y left, z up) of
    the flight: trajectory time t = t_mocap - start_s."""
    d = np.diag([1.0, -1.0, -1.0])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"])
        for k in range(int(log_s * rate_hz)):
            t_m = k / rate_hz
            t = t_m - start_s
            q = _q(Rotation.from_matrix(d @ traj.rotation(t).as_matrix() @ d))
            w.writerow([f"{t_m:.4f}", *(f"{v:.5f}" for v in d @ traj.position(t)), *(f"{v:.6f}" for v in q)])

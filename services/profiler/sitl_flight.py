"""A closed-loop SITL flight recorded as a data set: the lockstep stack
deploy/stacks/lockstep-record.toml (sim with its camera rendering, bridge, truth-injected
contract estimator, UKF fusion, contract MPC: the real nodes, services/experiment/flight.py
flies them) along a random smooth reference, recorded from what it taps on the bus. The VO
is not in the loop, so the recording does not depend on the profile being made; the motion
is that of the flying hexrotor (its attitude loop's tilts, the MPC's accelerations, wind),
not a kinematic pose sequence.

Recorded at each frame the sim renders (at t_s,k = kT) once the vehicle is above
min_altitude_m: the frame, the truth and the attitude at t_s,k (the sim's true q at the
frame instant), the newest range reading (fcu/range); and every IMU sample (fcu/imu) from
then on.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import tomli_w

from schemas.messages import AttitudeSample, CameraFrame, CameraInfo, GroundTruth, ImuSample, RangeSample
from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import Flight
from services.profiler.dataset import DatasetWriter

#: the stack the recordings fly
RECORD_STACK = "deploy/stacks/lockstep-record.toml"


class SitlFlightConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """duration_s: reference length [s]; segment_s: (min, max) time between waypoints [s];
    mean_speed_mps: (min, max) mean speed of a segment [m/s] (a min-jerk peak is 1.875x:
    the hourglass's diagonals peak at 1.4 m/s); half_side_m: waypoints within
    +-half_side_m north/east [m]; altitude_m: (min, max) waypoint height [m];
    min_altitude_m: record once the vehicle is this high [m] (a camera on the ground sees
    a blank mat). setting: the controller. stack: the lockstep stack flown (RECORD_STACK:
    the truth-injected estimator, the paper's Table I profile)."""

    duration_s: float = 16.0
    segment_s: tuple[float, float] = (1.6, 3.0)
    mean_speed_mps: tuple[float, float] = (0.3, 0.9)
    half_side_m: float = 1.5
    altitude_m: tuple[float, float] = (0.7, 1.3)
    min_altitude_m: float = 0.6
    setting: Setting = msgspec.field(default_factory=lambda: Setting(controller="rampc", alpha=0.0))
    stack: str = RECORD_STACK


def random_reference(config: SitlFlightConfig, rng: np.random.Generator, name: str) -> dict:
    """A trajectory file (services/mpc/reference.py format): min-jerk through random
    waypoints (random-walk steps at a random mean speed), at rest at both ends."""
    h, (a_lo, a_hi) = config.half_side_m, config.altitude_m
    times, t = [0.0], 0.0
    pts = [np.array([rng.uniform(-h, h), rng.uniform(-h, h), -rng.uniform(a_lo, a_hi)])]
    while t < config.duration_s:
        dt = rng.uniform(*config.segment_s)
        t += dt
        step = rng.normal(size=3) * np.array([1.0, 1.0, 0.3])
        step *= rng.uniform(*config.mean_speed_mps) * dt / np.linalg.norm(step)
        pts.append(np.clip(pts[-1] + step, [-h, -h, -a_hi], [h, h, -a_lo]))
        times.append(t)
    wps = [{"t_s": float(ti), "position_ned_m": [float(v) for v in p]} for ti, p in zip(times, pts, strict=True)]
    for i in (0, -1):
        wps[i]["velocity_ned_mps"] = [0.0, 0.0, 0.0]
    return {"name": name, "waypoints": wps}


class DatasetRecorder:
    """Bus taps writing the frame instants and IMU to a data set (module doc)."""

    def __init__(self, writer: DatasetWriter, min_altitude_m: float) -> None:
        self.writer, self.min_altitude_m = writer, min_altitude_m
        self.recording = False
        self.frames = 0
        self._info: CameraInfo | None = None
        self._truth: dict[int, GroundTruth] = {}
        self._range: RangeSample | None = None
        self._last_range_ns = -1

    def taps(self) -> list[tuple[Any, Callable[[Any], None]]]:
        """(topic, callback) pairs for Flight(taps=...)."""
        return [("sim/camera_info", self.on_info), (GroundTruth, self.on_truth), (RangeSample, self.on_range),
                (ImuSample, self.on_imu), ("sim/camera", self.on_frame)]

    def on_info(self, info: CameraInfo) -> None:
        self._info = info

    def on_truth(self, truth: GroundTruth) -> None:
        self._truth[truth.stamp_ns] = truth

    def on_range(self, rng: RangeSample) -> None:
        self._range = rng

    def on_frame(self, frame: CameraFrame) -> None:
        truth = self._truth.pop(frame.stamp_ns, None)
        self._truth = {t: m for t, m in self._truth.items() if t > frame.stamp_ns}
        if truth is None or self._info is None:
            return
        if not self.recording and -truth.position_ned_m[2] >= self.min_altitude_m:
            self.recording = True
            self.writer.write("sim/camera_info", self._info)
        if not self.recording:
            return
        w = self.writer
        w.write("sim/truth", truth)
        w.write("fcu/attitude", AttitudeSample(seq=self.frames, stamp_ns=frame.stamp_ns, q_wxyz=truth.q_wxyz))
        rng = self._range
        if rng is not None and rng.stamp_ns <= frame.stamp_ns and rng.stamp_ns != self._last_range_ns:
            self._last_range_ns = rng.stamp_ns
            w.write("fcu/range", rng)
        w.write("sim/camera", frame)
        self.frames += 1

    def on_imu(self, imu: ImuSample) -> None:
        if self.recording:
            self.writer.write("fcu/imu", imu)


def write_reference(path: Path, config: SitlFlightConfig, seed: int) -> Path:
    """random_reference of ``seed`` written as a trajectory file at ``path`` (named by its stem)."""
    path.write_text(tomli_w.dumps(random_reference(config, np.random.default_rng(seed), path.stem)))
    return path


def record_sitl_flight(path: str | Path, config: SitlFlightConfig, seed: int) -> int:
    """Fly one closed-loop flight along a random reference (seeded) and write it to
    ``path`` (the reference beside it, ``<stem>-reference.toml``); returns the frames."""
    path = Path(path)
    ref_path = write_reference(path.with_name(f"{path.stem}-reference.toml"), config, seed)
    cfg = FlightConfig(stack=config.stack, trajectory=str(ref_path), seed=seed)
    with DatasetWriter(path) as writer:
        recorder = DatasetRecorder(writer, config.min_altitude_m)
        Flight(config.setting, cfg, taps=recorder.taps()).run()
    return recorder.frames

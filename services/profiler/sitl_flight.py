"""A closed-loop SITL flight recorded as a data set: the lockstep flight of
services/experiment/flight.py (sim + truth-injected contract estimator + UKF fusion + the
contract MPC) along a random smooth reference, with the sim's camera rendering and a
recording hook (flight.FlightObserver). The VO is not in the loop, so the recording does
not depend on the profile being made; the motion is that of the flying hexrotor (its
attitude loop's tilts, the MPC's accelerations, wind), not a kinematic pose sequence.

Recorded at each frame instant t_s,k = kT once the vehicle is above min_altitude_m: the
frame exposed at t_s,k, the truth and the attitude at t_s,k (the sim's true q, what the
lockstep VO gets), the newest range reading; and every IMU sample from then on.
"""
from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import tomli_w

from schemas.messages import AttitudeSample, GroundTruth, ImuSample
from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import Flight
from services.profiler.dataset import DatasetWriter
from services.sim.simulator import Simulator


class SitlFlightConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """duration_s: reference length [s]; segment_s: (min, max) time between waypoints [s];
    mean_speed_mps: (min, max) mean speed of a segment [m/s] (a min-jerk peak is 1.875x:
    the hourglass's diagonals peak at 1.4 m/s); half_side_m: waypoints within
    +-half_side_m north/east [m]; altitude_m: (min, max) waypoint height [m]; min_altitude_m: record once the vehicle is this high [m] (a
    camera on the ground sees a blank mat). setting / profile: the controller and the
    injected estimator's profile ("" = its own, the paper's Table I)."""

    duration_s: float = 16.0
    segment_s: tuple[float, float] = (1.6, 3.0)
    mean_speed_mps: tuple[float, float] = (0.3, 0.9)
    half_side_m: float = 1.5
    altitude_m: tuple[float, float] = (0.7, 1.3)
    min_altitude_m: float = 0.6
    setting: Setting = msgspec.field(default_factory=lambda: Setting(controller="rampc", alpha=0.0))
    profile: str = ""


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
    wps = [{"t_s": float(ti), "position_ned_m": [float(v) for v in p]} for ti, p in zip(times, pts)]
    for i in (0, -1):
        wps[i]["velocity_ned_mps"] = [0.0, 0.0, 0.0]
    return {"name": name, "waypoints": wps}


class DatasetRecorder:
    """FlightObserver writing the frame instants and IMU to a data set (module doc)."""

    def __init__(self, writer: DatasetWriter, min_altitude_m: float) -> None:
        self.writer, self.min_altitude_m = writer, min_altitude_m
        self.recording = False
        self.frames = 0
        self._last_range_ns = -1

    def on_frame_instant(self, sim: Simulator, t_s_ns: int, truth: GroundTruth) -> None:
        frames = sim.drain_frames()
        if not self.recording and -truth.position_ned_m[2] >= self.min_altitude_m:
            self.recording = True
            self.writer.write("sim/camera_info", sim.camera_info())
        frame = next((f for f in frames if f.stamp_ns == t_s_ns), None)
        if not self.recording or frame is None:
            return
        w = self.writer
        w.write("sim/truth", truth)
        w.write("fcu/attitude", AttitudeSample(seq=self.frames, stamp_ns=t_s_ns, q_wxyz=truth.q_wxyz))
        rng = sim.range()
        if rng is not None and rng.stamp_ns != self._last_range_ns:
            self._last_range_ns = rng.stamp_ns
            w.write("fcu/range", rng)
        w.write("sim/camera", frame)
        self.frames += 1

    def on_imu(self, imu: ImuSample) -> None:
        if self.recording:
            self.writer.write("fcu/imu", imu)


def record_sitl_flight(path: str | Path, config: SitlFlightConfig, seed: int) -> int:
    """Fly one closed-loop flight along a random reference (seeded) and write it to
    ``path`` (the reference beside it, ``<stem>-reference.toml``); returns the frames."""
    path = Path(path)
    ref_path = path.with_name(f"{path.stem}-reference.toml")
    ref_path.write_text(tomli_w.dumps(random_reference(config, np.random.default_rng(seed), path.stem)))
    cfg = FlightConfig(trajectory=str(ref_path), seed=seed, estimator="injected", profile=config.profile)
    with DatasetWriter(path) as writer:
        recorder = DatasetRecorder(writer, config.min_altitude_m)
        Flight(config.setting, cfg, observer=recorder).run()
    return recorder.frames

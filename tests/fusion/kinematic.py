"""A smooth analytic trajectory and the messages an ideal-but-noisy vehicle would send.

For the filter's unit tests only (the must-show tests run against services/sim):
truth is closed-form, the IMU is its exact specific force plus a constant bias and white
noise, VO estimates are truth plus the contract's sigma, range is tilt-projected height.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from schemas import AttitudeSample, ImuSample, RangeSample, VoEstimate
from schemas.profile import load_profile
from services.fusion.model import G_NED

PROFILE = load_profile("deploy/profiles/paper-odroid-svo.toml")
SIGMA_M = np.array(PROFILE.mode(0).sigma_m)
SIGMA_V = np.array(PROFILE.mode(0).sigma_vel_mps)
IMU_PERIOD_NS = 4_000_000      # 250 Hz
FRAME_PERIOD_NS = 48_000_000   # VO every 12 IMU samples
RANGE_PERIOD_NS = 20_000_000   # 50 Hz
ACCEL_BIAS = np.array([0.10, -0.05, 0.08])


def truth(t_s: float):
    """(p, v, a) in NED and the body->NED Rotation at t_s."""
    p = np.array([np.sin(0.5 * t_s), np.cos(0.3 * t_s) - 1.0, -1.0 - 0.2 * np.sin(0.7 * t_s)])
    v = np.array([0.5 * np.cos(0.5 * t_s), -0.3 * np.sin(0.3 * t_s), -0.14 * np.cos(0.7 * t_s)])
    a = np.array([-0.25 * np.sin(0.5 * t_s), -0.09 * np.cos(0.3 * t_s), 0.098 * np.sin(0.7 * t_s)])
    rot = Rotation.from_euler("ZYX", [0.3 * t_s, 0.1 * np.sin(t_s), 0.1 * np.cos(0.8 * t_s)])
    return p, v, a, rot


def _wxyz(rot: Rotation) -> tuple[float, float, float, float]:
    x, y, z, w = rot.as_quat()
    return (float(w), float(x), float(y), float(z))


def vo_message(t_ns: int, frame_seq: int, sigma_m, sigma_v, rng, mode_id: int = 0) -> VoEstimate:
    p, v, _, _ = truth(t_ns * 1e-9)
    return VoEstimate(
        stamp_ns=t_ns, seq=frame_seq, frame_seq=frame_seq,
        position_ned_m=tuple((p + rng.standard_normal(3) * sigma_m).tolist()),
        velocity_ned_mps=tuple((v + rng.standard_normal(3) * sigma_v).tolist()),
        covariance=[0.0] * 36, mode_id=mode_id, compute_time_s=0.02, deadline_s=0.024,
        deadline_met=True, source="injected")


def sensor_stream(duration_s: float, sigma_m, sigma_v, seed: int = 1):
    """(imu_stream, vo_list): imu_stream is [(t_ns, AttitudeSample, ImuSample, RangeSample|None)],
    vo_list the VO estimates stamped at their frame instants (not yet delayed)."""
    rng = np.random.default_rng(seed)
    imu, vo = [], []
    n = int(duration_s * 1e9 / IMU_PERIOD_NS)
    for i in range(1, n):
        t_ns = i * IMU_PERIOD_NS
        p, _, a, rot = truth(t_ns * 1e-9)
        f = rot.inv().apply(a - G_NED) + ACCEL_BIAS + rng.normal(0.0, 0.05, 3)
        att = AttitudeSample(stamp_ns=t_ns, seq=i, q_wxyz=_wxyz(rot))
        sample = ImuSample(stamp_ns=t_ns, seq=i, accel_mps2=tuple(f.tolist()), gyro_radps=(0.0, 0.0, 0.0))
        rng_msg = None
        if t_ns % RANGE_PERIOD_NS == 0:
            d = -p[2] / rot.as_matrix()[2, 2] + rng.normal(0.0, 0.01)
            rng_msg = RangeSample(stamp_ns=t_ns, seq=i, distance_m=float(d))
        imu.append((t_ns, att, sample, rng_msg))
        if t_ns % FRAME_PERIOD_NS == 0:
            vo.append(vo_message(t_ns, t_ns // FRAME_PERIOD_NS, sigma_m, sigma_v, rng))
    return imu, vo


def delayed(vo, delay_ns: int, jitter_ns: int = 0, rng=None):
    """[(arrival_ns, VoEstimate)] sorted by arrival: stamp + delay (+ uniform jitter, which
    reorders estimates when it exceeds the frame period)."""
    out = []
    for m in vo:
        extra = int(rng.integers(0, jitter_ns + 1)) if jitter_ns else 0
        out.append((m.stamp_ns + delay_ns + extra, m))
    return sorted(out, key=lambda a: a[0])


def replay(core, imu, arrivals):
    """Feed a core with the IMU stream and VO estimates at their arrival times; returns
    every frame estimate the core emitted. Estimates still in flight when the IMU stream
    ends are delivered at the end."""
    frames, j = [], 0
    for t_ns, att, sample, rng_msg in imu:
        core.on_attitude(att)
        frames += core.on_imu(sample)
        if rng_msg is not None:
            frames += core.on_range(rng_msg)
        while j < len(arrivals) and arrivals[j][0] <= t_ns:
            frames += core.on_vo(arrivals[j][1])
            j += 1
    for _, m in arrivals[j:]:
        frames += core.on_vo(m)
    return frames

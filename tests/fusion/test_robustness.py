"""Bad inputs are counted, not fatal; inconsistency is flagged; the filter can re-initialise."""
import math
import subprocess
import sys

import msgspec
import numpy as np
import pytest

from schemas import ImuSample, RangeSample
from schemas.frames import quat_to_matrix
from schemas.messages import QUALITY_DEGRADED, QUALITY_OK
from schemas.profile import load_profile
from schemas.stack import load_toml_struct
from services.fusion.config import FusionConfig
from services.fusion.core import FusionCore
from services.fusion.measurements import range_measurement
from tests.fusion.kinematic import PROFILE, SIGMA_M, SIGMA_V, delayed, replay, sensor_stream


@pytest.fixture(scope="module")
def stream():
    return sensor_stream(8.0, SIGMA_M, SIGMA_V, seed=3)


def _warm(stream, n_imu=1000, n_vo=80):
    imu, vo = stream
    core = FusionCore(FusionConfig(), PROFILE)
    replay(core, imu[:n_imu], delayed(vo[:n_vo], 30_000_000))
    return core, imu[n_imu - 1][0]


def test_nan_inf_and_absurd_inputs_are_dropped_and_counted(stream):
    core, t = _warm(stream)
    before = core.current(t)
    _, vo = stream
    bad_vo = [msgspec.structs.replace(vo[79], stamp_ns=t - 10_000_000, frame_seq=999,
                                      position_ned_m=(math.nan, 0.0, 0.0)),
              msgspec.structs.replace(vo[79], stamp_ns=t - 9_000_000, frame_seq=998,
                                      position_ned_m=(1e6, 0.0, 0.0)),
              msgspec.structs.replace(vo[79], stamp_ns=t - 8_000_000, mode_id=42)]
    for m in bad_vo:
        assert core.on_vo(m) == []
    assert core.on_imu(ImuSample(stamp_ns=t + 1, accel_mps2=(math.inf, 0, 0), gyro_radps=(0, 0, 0))) == []
    assert core.on_imu(ImuSample(stamp_ns=t + 2, accel_mps2=(0, 0, -900.0), gyro_radps=(0, 0, 0))) == []
    assert core.on_imu(ImuSample(stamp_ns=t - 5, accel_mps2=(0, 0, -9.8), gyro_radps=(0, 0, 0))) == []
    assert core.on_range(RangeSample(stamp_ns=t - 1, distance_m=math.nan)) == []
    counts = core.status(t).counts
    for key in ("vo_nonfinite", "vo_absurd", "vo_unknown_mode", "imu_nonfinite", "imu_absurd",
                "imu_out_of_order", "range_nonfinite"):
        assert counts[key] == 1, key
    assert core.current(t).position_ned_m == before.position_ned_m


def test_vo_jump_raises_nis_flag_then_reinitialises_on_the_new_position(stream):
    imu, vo = stream
    core = FusionCore(FusionConfig(), PROFILE)
    offset = np.array([2.0, 0.0, 0.0])  # the VO re-localised 2 m away
    jumped = [msgspec.structs.replace(m, position_ned_m=tuple(np.add(m.position_ned_m, offset)))
              if i >= 100 else m for i, m in enumerate(vo)]
    frames = replay(core, imu, delayed(jumped, 30_000_000))
    t_end = imu[-1][0]
    status = core.status(t_end)
    assert status.counts["gate_reject_vo"] >= FusionConfig().vo.reinit_after_rejects
    assert status.counts["reinit"] == 1
    n = FusionConfig().vo.reinit_after_rejects
    rejected = [f for f in frames if vo[100].stamp_ns <= f.stamp_ns < vo[100 + n].stamp_ns]
    assert len(rejected) == n and all(f.quality == QUALITY_DEGRADED for f in rejected[:-1])
    np.testing.assert_allclose(rejected[-1].position_ned_m, jumped[100 + n - 1].position_ned_m)  # re-init
    restarted = [f for f in frames if f.stamp_ns > vo[100 + n + 1].stamp_ns]
    assert restarted and all(f.quality == QUALITY_OK for f in restarted)
    assert "nis_high" not in status.flags
    now = core.current(t_end)
    assert now is not None
    final = np.array(now.position_ned_m)
    true_final = np.array(jumped[-1].position_ned_m)
    assert np.linalg.norm(final - true_final) < 0.2


def test_reset_restarts_the_filter_on_the_next_vo_estimate(stream):
    core, t = _warm(stream)
    core.reset()
    assert core.current(t) is None and "not_initialised" in core.status(t).flags
    imu, vo = stream
    frames = replay(core, imu[1000:1100], delayed(vo[80:90], 30_000_000))
    assert frames and frames[0].frame_seq == vo[80].frame_seq
    assert core.status(imu[1099][0]).counts["reinit"] == 1


def test_range_height_is_tilt_compensated():
    tilt = 0.3
    q = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)  # roll by 0.3 rad
    m = range_measurement(RangeSample(stamp_ns=1, distance_m=2.0), quat_to_matrix(np.array(q)),
                          FusionConfig(), gate=10.0)
    assert not isinstance(m, str), m
    assert m.z[0] == pytest.approx(2.0 * math.cos(tilt))
    steep = (math.cos(0.5), math.sin(0.5), 0.0, 0.0)  # 1 rad > max_tilt_rad
    assert range_measurement(RangeSample(stamp_ns=1, distance_m=2.0), quat_to_matrix(np.array(steep)),
                             FusionConfig(), gate=10.0) == "tilt"


def test_vo_covariance_used_when_tighter_and_distrusted_once_dishonest(stream):
    imu, vo = stream
    tiny = np.diag([0.003**2] * 3 + [0.02**2] * 3).ravel().tolist()  # claims 3 mm, really ~3 cm
    liar = [msgspec.structs.replace(m, covariance=tiny) for m in vo]
    core = FusionCore(FusionConfig(), PROFILE)
    replay(core, imu, delayed(liar, 30_000_000))
    status = core.status(imu[-1][0])
    assert "vo_covariance_dishonest" in status.flags
    assert status.counts["vo_covariance_dishonest"] >= 1
    honest = np.diag(np.r_[SIGMA_M * 0.9, SIGMA_V * 0.9] ** 2).ravel().tolist()
    core2 = FusionCore(FusionConfig(), PROFILE)
    replay(core2, imu, delayed([msgspec.structs.replace(m, covariance=honest) for m in vo], 30_000_000))
    assert "vo_covariance_dishonest" not in core2.status(imu[-1][0]).flags
    assert [m.own_covariance for m in core2.filter.meas if m.kind == "vo"][-1]


def test_quality_is_ok_in_steady_flight(stream):
    core, t = _warm(stream, 1500, 120)
    assert core.current(t).quality == QUALITY_OK
    assert core.status(t).flags == []


def test_deploy_config_loads_and_cli_explains_itself():
    cfg = load_toml_struct("deploy/fusion.toml", FusionConfig)
    assert cfg.history_s > 0 and load_profile(cfg.profile).modes
    out = subprocess.run([sys.executable, "-m", "services.runtime.cli", "fusion", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--profile" in out.stdout and "--config" in out.stdout

"""Delayed, reordered and duplicated VO estimates are fused at their own stamps (kinematic data)."""
import numpy as np
import pytest

from services.fusion.config import FusionConfig
from services.fusion.core import FusionCore
from tests.fusion.kinematic import ACCEL_BIAS, PROFILE, SIGMA_M, SIGMA_V, delayed, replay, sensor_stream, truth


@pytest.fixture(scope="module")
def stream():
    return sensor_stream(12.0, SIGMA_M, SIGMA_V, seed=7)


def _frames_by_seq(frames):
    return {f.frame_seq: f for f in frames}


def test_frames_track_truth_and_learn_the_accel_bias(stream):
    imu, vo = stream
    core = FusionCore(FusionConfig(), PROFILE)
    frames = replay(core, imu, delayed(vo, 30_000_000))
    assert len(frames) == len(vo)
    err = [np.subtract(f.position_ned_m, truth(f.stamp_ns * 1e-9)[0]) for f in frames[40:]]
    p90 = np.percentile(np.linalg.norm(err, axis=1), 90)
    raw = [np.subtract(m.position_ned_m, truth(m.stamp_ns * 1e-9)[0]) for m in vo[40:]]
    assert p90 < np.percentile(np.linalg.norm(raw, axis=1), 90)
    latest = core.filter.latest()
    assert latest is not None
    bias = latest[1][6:9]
    np.testing.assert_allclose(bias, ACCEL_BIAS, atol=0.03)


def test_delayed_estimates_give_exactly_the_undelayed_frames(stream):
    imu, vo = stream
    now = _frames_by_seq(replay(FusionCore(FusionConfig(), PROFILE), imu, delayed(vo, 0)))
    late = _frames_by_seq(replay(FusionCore(FusionConfig(), PROFILE), imu, delayed(vo, 40_000_000)))
    assert now.keys() == late.keys()
    for k in now:
        np.testing.assert_allclose(late[k].position_ned_m, now[k].position_ned_m, atol=1e-9)
        np.testing.assert_allclose(late[k].covariance, now[k].covariance, atol=1e-12)


def test_reordered_and_duplicated_estimates_give_the_same_final_state(stream):
    imu, vo = stream
    ref = FusionCore(FusionConfig(), PROFILE)
    replay(ref, imu, delayed(vo, 40_000_000))
    rng = np.random.default_rng(11)
    arrivals = delayed(vo, 40_000_000, jitter_ns=200_000_000, rng=rng)
    dup_idx = rng.choice(len(arrivals), size=len(arrivals) // 5, replace=False)
    arrivals = sorted(arrivals + [(arrivals[i][0] + 30_000_000, arrivals[i][1]) for i in dup_idx],
                      key=lambda a: a[0])
    assert any(b[1].stamp_ns < a[1].stamp_ns for a, b in zip(arrivals, arrivals[1:], strict=False))
    shuffled = FusionCore(FusionConfig(), PROFILE)
    replay(shuffled, imu, arrivals)
    counts = shuffled.status(imu[-1][0]).counts
    assert counts["duplicate"] == len(dup_idx)
    assert counts["rolled_back"] > 0
    t_end = imu[-1][0]
    a, b = ref.current(t_end), shuffled.current(t_end)
    assert a is not None and b is not None
    np.testing.assert_allclose(b.position_ned_m, a.position_ned_m, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-12)


def test_estimate_older_than_the_history_is_dropped_and_counted(stream):
    imu, vo = stream
    core = FusionCore(FusionConfig(history_s=0.5), PROFILE)
    replay(core, imu[:1500], delayed(vo[:100], 40_000_000))
    before = core.current(imu[1499][0])
    core.on_vo(vo[50])  # stamped ~3.6 s before the newest IMU sample
    assert core.status(imu[1499][0]).counts["too_old"] == 1
    after = core.current(imu[1499][0])
    assert after is not None and before is not None
    assert after.position_ned_m == before.position_ned_m


def test_estimate_ahead_of_the_imu_is_published_at_once_then_fused_again_exactly(stream):
    """No wait for the IMU sample after t_s (DESIGN.md §1): the frame estimate comes out of
    on_vo itself, propagated on the held newest sample; once IMU covers t_s the filter holds
    exactly the state of one that got the estimate after the IMU, and publishes it only once."""
    imu, vo = stream
    k = sum(t < vo[9].stamp_ns for t, *_ in imu)  # imu[k - 1] is the last sample before t_s
    early = FusionCore(FusionConfig(), PROFILE)
    replay(early, imu[:k], delayed(vo[:9], 0))
    frames = early.on_vo(vo[9])
    assert [(f.frame_seq, f.stamp_ns) for f in frames] == [(vo[9].frame_seq, vo[9].stamp_ns)]
    assert vo[9].frame_seq not in {f.frame_seq for f in replay(early, imu[k:k + 100], [])}
    ref = FusionCore(FusionConfig(), PROFILE)
    exact = _frames_by_seq(replay(ref, imu[:k + 100], delayed(vo[:9], 0) + [(imu[k + 50][0], vo[9])]))
    a, b = early.current(imu[k + 99][0]), ref.current(imu[k + 99][0])
    assert a is not None and b is not None
    np.testing.assert_allclose(a.position_ned_m, b.position_ned_m, atol=1e-9)
    np.testing.assert_allclose(a.covariance, b.covariance, atol=1e-12)
    # the held sample stands in for at most one IMU period: the published frame is within 1 mm
    np.testing.assert_allclose(frames[0].position_ned_m, exact[vo[9].frame_seq].position_ned_m, atol=1e-3)


class _Stepwise:
    """A FusionCore whose on_vo goes through on_vo_steps (as the node does), noting at each
    frame estimate how many later measurements were still to be re-fused."""

    def __init__(self, core: FusionCore) -> None:
        self.core = core
        self.unfused_at_frame: list[int] = []

    def __getattr__(self, name):
        return getattr(self.core, name)

    def on_vo(self, msg):
        out = []
        for frames in self.core.on_vo_steps(msg):
            self.unfused_at_frame += [len(self.core.filter.meas) - self.core.filter.n_done] * len(frames)
            out += frames
        return out


def test_frame_estimate_comes_before_the_refusion_and_equals_on_vo(stream):
    """on_vo_steps yields the frame estimate before the later measurements (range readings,
    newer estimates) are re-fused, and does exactly on_vo's arithmetic: same frames, same state."""
    imu, vo = stream
    arrivals = delayed(vo, 40_000_000, jitter_ns=60_000_000, rng=np.random.default_rng(3))
    ref = FusionCore(FusionConfig(), PROFILE)
    steps = _Stepwise(FusionCore(FusionConfig(), PROFILE))
    a, b = replay(ref, imu, arrivals), replay(steps, imu, arrivals)
    assert [(f.frame_seq, f.position_ned_m, f.covariance) for f in a] == \
        [(f.frame_seq, f.position_ned_m, f.covariance) for f in b]
    assert any(n > 0 for n in steps.unfused_at_frame)
    t_end = imu[-1][0]
    assert ref.current(t_end) == steps.core.current(t_end)

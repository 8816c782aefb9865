"""The truth-injected estimator delivers its profile's delays and errors (statistical tests)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from schemas.messages import GroundTruth
from schemas.profile import load_profile
from services.vo.injected import InjectedEstimator, truncated_normal

PAPER = "deploy/profiles/paper-odroid-svo.toml"


def _truth(t_ns: int) -> GroundTruth:
    t = t_ns * 1e-9
    return GroundTruth(stamp_ns=t_ns, position_ned_m=(np.sin(t), 0.5 * t, -1.0),
                       velocity_ned_mps=(np.cos(t), 0.5, 0.0), q_wxyz=(1.0, 0.0, 0.0, 0.0))


def _fly(est: InjectedEstimator, seconds: float, step_ns: int = 5_000_000):
    """Truth at 200 Hz; the estimator is polled at each step. Returns (estimate, release_ns)."""
    out = []
    for t_ns in range(0, int(seconds * 1e9), step_ns):
        est.on_truth(_truth(t_ns))
        out += [(e, t_ns) for e in est.due(t_ns)]
    return out


@pytest.mark.parametrize("mode_id", [0, 3])
def test_delivered_delay_and_error_match_the_profile(mode_id):
    profile = load_profile(PAPER)
    mode = profile.mode(mode_id)
    est = InjectedEstimator(profile, np.random.default_rng(mode_id), initial_mode=mode_id)
    out = _fly(est, 150.0)
    assert len(out) >= 2900  # 20 Hz frames
    delays = np.array([(rel - e.stamp_ns) * 1e-9 for e, rel in out])
    # released at the first poll (5 ms grid) at or after stamp + delta
    assert np.all(delays >= mode.delta_s - 1e-9) and np.all(delays < mode.delta_s + 0.005 + 1e-9)
    err = np.array([np.subtract(e.position_ned_m, _truth(e.stamp_ns).position_ned_m) for e, _ in out])
    verr = np.array([np.subtract(e.velocity_ned_mps, _truth(e.stamp_ns).velocity_ned_mps) for e, _ in out])
    assert np.all(np.abs(err) <= mode.epsilon_m + 1e-12)
    assert np.all(np.abs(verr) <= mode.epsilon_vel_mps + 1e-12)
    for axis in range(3):
        s, b = mode.sigma_m[axis], mode.epsilon_m
        expected = stats.truncnorm(-b / s, b / s, scale=s)
        assert stats.kstest(err[:, axis], expected.cdf).pvalue > 0.001
        assert abs(err[:, axis].mean()) < 4 * expected.std() / np.sqrt(len(err))
    assert all(e.mode_id == mode_id and e.source == "injected" and e.deadline_met for e, _ in out)


def test_mode_switch_applies_from_the_requested_frame():
    profile = load_profile(PAPER)
    est = InjectedEstimator(profile, np.random.default_rng(1), initial_mode=0)
    est.request_mode(2, from_frame_seq=10)
    out = _fly(est, 2.0)
    ids = {e.frame_seq: e.mode_id for e, _ in out}
    assert all(ids[k] == 0 for k in range(10)) and all(ids[k] == 2 for k in range(10, 30))
    with pytest.raises(KeyError):
        est.request_mode(99)


def test_truncated_normal_respects_its_bound_with_a_tight_bound():
    x = np.array([truncated_normal(np.random.default_rng(i), np.ones(3), np.full(3, 0.1)) for i in range(300)])
    assert np.all(np.abs(x) <= 0.1) and x.std() > 0.04

"""The offset search (services/profiler/clock_align.py) on plain signals: a random motion
is found to a fraction of a sample and confidently; a periodic one is refused (the
runner-up a period away is as good as the peak); no common motion is refused."""
from __future__ import annotations

import numpy as np
import pytest

from services.profiler.clock_align import AlignConfig, AmbiguousOffset, find_offset


def _smooth_noise(t: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.1, 1.0, (8, 1))
    ph = rng.uniform(0, 2 * np.pi, (8, 1))
    return np.stack([np.sin(2 * np.pi * f[:4] * t + ph[:4]).sum(0), np.sin(2 * np.pi * f[4:] * t + ph[4:]).sum(0)], 1)


def test_a_random_motion_is_found_within_a_fraction_of_a_sample():
    t_log = np.arange(0.0, 60.0, 0.02)
    ref_t = np.arange(0.0, 10.0, 0.05)
    x = _smooth_noise(t_log, 0)
    ref = np.stack([np.interp(ref_t + 23.456, t_log, x[:, c]) for c in range(2)], 1)
    ref += np.random.default_rng(1).normal(0, 0.05, ref.shape)
    off = find_offset(ref_t, ref, t_log, x, "test")
    assert off.offset_s == pytest.approx(23.456, abs=0.002)
    assert off.correlation > 0.99 and off.correlation - off.runner_up > 0.15


def test_a_periodic_motion_is_refused_not_guessed():
    t_log = np.arange(0.0, 60.0, 0.02)
    x = np.stack([np.sin(2 * np.pi * t_log / 2.0), np.cos(2 * np.pi * t_log / 2.0)], 1)
    ref_t = np.arange(0.0, 10.0, 0.05)
    ref = np.stack([np.interp(ref_t + 20.3, t_log, x[:, c]) for c in range(2)], 1)
    with pytest.raises(AmbiguousOffset, match="repeated motion"):
        find_offset(ref_t, ref, t_log, x, "test", AlignConfig(exclusion_s=1.0))


def test_no_common_motion_is_refused():
    t_log = np.arange(0.0, 60.0, 0.02)
    ref_t = np.arange(0.0, 10.0, 0.05)
    with pytest.raises(AmbiguousOffset, match="no common motion"):
        find_offset(ref_t, _smooth_noise(ref_t, 2), t_log, _smooth_noise(t_log, 3), "test")

"""The fused-error figures of a flight (services/experiment/fused_error.py) on known arrays."""
from __future__ import annotations

import numpy as np
import pytest

from services.experiment.fused_error import fused_error_figures


def test_figures_are_the_peaks_sums_and_increments_of_x_hat_minus_x():
    x = np.zeros((4, 6))
    x_hat = np.array([[0.01, 0, 0, 0.1, 0, 0],
                      [-0.03, 0, 0.002, 0.1, 0, 0],
                      [np.nan] * 6,                       # no estimate: not a step, breaks the increments
                      [0.02, 0.005, 0, -0.2, 0, 0.05]])
    f = fused_error_figures(x, x_hat)
    assert f.steps == 3
    assert f.pos_max_m == pytest.approx((0.03, 0.005, 0.002))
    assert f.vel_max_mps == pytest.approx((0.2, 0.0, 0.05))
    assert f.pos_sq_sum_m2 == pytest.approx((0.01**2 + 0.03**2 + 0.02**2, 0.005**2, 0.002**2))
    assert f.vel_sq_sum_m2ps2 == pytest.approx((0.01 + 0.01 + 0.04, 0.0, 0.05**2))
    # only frames 0 -> 1 are consecutive with both estimates finite
    assert f.pos_increment_max_m == pytest.approx((0.04, 0.0, 0.002))
    assert f.vel_increment_max_mps == pytest.approx((0.0, 0.0, 0.0))


def test_no_finite_estimate_gives_zero_steps():
    f = fused_error_figures(np.zeros((2, 6)), np.full((2, 6), np.nan))
    assert f.steps == 0 and f.pos_max_m == (0.0, 0.0, 0.0)

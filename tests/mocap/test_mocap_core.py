"""services/mocap/core.py: frames, stamps, the low-passed finite-difference velocity, rejects."""
from __future__ import annotations

import math

import pytest

from services.mocap.config import MocapConfig
from services.mocap.core import MocapEstimator, diagonal_covariance, to_ned

MS = 1_000_000


def test_z_up_x_north_is_turned_into_ned_and_ned_is_kept():
    assert to_ned((1.0, 2.0, 3.0), "zup_xnorth") == (1.0, -2.0, -3.0)
    assert to_ned((1.0, 2.0, 3.0), "ned") == (1.0, 2.0, 3.0)


def test_the_stamp_is_the_receipt_less_the_latency_and_the_first_pose_has_no_velocity():
    est = MocapEstimator(MocapConfig(latency_s=0.004, position_sigma_m=0.002, velocity_sigma_mps=0.03))
    e = est.update((0.5, -0.25, 1.0), 100 * MS)
    assert e is not None and e.stamp_ns == 96 * MS and e.frame_seq == 1 and e.source == "mocap"
    assert e.position_ned_m == (0.5, 0.25, -1.0) and not e.has_velocity
    assert e.covariance == diagonal_covariance(0.002, 0.03)
    assert e.covariance[0] == pytest.approx(4e-6) and e.covariance[21] == pytest.approx(9e-4)


def test_velocity_is_the_finite_difference_through_the_first_order_low_pass():
    cfg = MocapConfig(world_frame="ned", latency_s=0.0, velocity_tau_s=0.03, max_gap_s=0.1)
    est = MocapEstimator(cfg)
    est.update((0.0, 0.0, 0.0), 0)
    e1 = est.update((0.01, 0.0, 0.0), 10 * MS)            # the first difference is taken as it is
    assert e1 is not None and e1.has_velocity and e1.velocity_ned_mps == pytest.approx((1.0, 0.0, 0.0))
    e2 = est.update((0.03, 0.0, 0.0), 20 * MS)            # raw 2 m/s, k = 0.01 / (0.03 + 0.01)
    assert e2 is not None and e2.velocity_ned_mps[0] == pytest.approx(1.0 + 0.25 * (2.0 - 1.0))


def test_a_gap_restarts_the_velocity_and_non_finite_or_repeated_poses_are_no_estimate():
    est = MocapEstimator(MocapConfig(world_frame="ned", latency_s=0.0, max_gap_s=0.1))
    assert est.update((0.0, 0.0, 0.0), 0) is not None
    assert est.update((math.nan, 0.0, 0.0), 10 * MS) is None      # occluded
    assert est.update((0.0, 0.0, 0.0), 0) is None                 # same stamp again
    e = est.update((1.0, 0.0, 0.0), 300 * MS)                     # after a 0.3 s gap
    assert e is not None and not e.has_velocity and e.frame_seq == 2
    assert est.rejected == 2

"""Honest quality on frames drawn by the sim's renderer: blank ground, an exposure step,
the motion prior across a restart, and the relative inlier gate. Compute time is the
VO's cost model (ModelComputeClock), never the wall clock."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import QUALITY_LOST, QUALITY_OK
from schemas.profile import Knobs
from services.profiler.flight_eval import run_vo_on_flight
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from services.vo.deadline import CostModel
from services.vo.vo_config import VoMode
from tests.vo.ground_patch import camera_with_patch, line_flight

RELAXED_S = 0.045
COST = CostModel()
PATCH_EAST_M = (3.0, 5.0)  # a uniform 2 x 2 m square, north 3..5 m, east 3..5 m
HALF_WIDTH_M = 0.8  # half the 640 px image width at 1 m (fx 400 px), along east at yaw 0


def _modes(n_corners: int) -> dict[int, VoMode]:
    return {0: VoMode(mode_id=0, knobs=Knobs(n_corners=n_corners), deadline_s=RELAXED_S)}


@pytest.fixture(scope="module")
def patch_flight():
    """1 m/s east at 1 m over the mat, across the uniform square and out again."""
    cam = camera_with_patch(GroundCamera(CameraRenderConfig(blur_sigma_px=0.6)), (3.0, 5.0), PATCH_EAST_M)
    return line_flight(cam, (4.0, 0.5, -1.0), (0.0, 1.0, 0.0), 100)


def _blank_share(east_m: float) -> float:
    """Share of the image width over the uniform square (the view's north extent is inside it)."""
    lo, hi = east_m - HALF_WIDTH_M, east_m + HALF_WIDTH_M
    return max(min(hi, PATCH_EAST_M[1]) - max(lo, PATCH_EAST_M[0]), 0.0) / (hi - lo)


def test_a_uniform_patch_is_degraded_or_lost_within_3_frames_and_no_ok_frame_is_off_by_5cm(patch_flight):
    r = run_vo_on_flight(patch_flight, _modes(150), 0, None, cost_model=COST)
    err = np.abs(r.pos_err).max(axis=1)
    share = np.array([_blank_share(f.truth_position_ned_m[1]) for f in patch_flight.frames])
    mostly_blank = np.flatnonzero(share >= 0.75)
    assert len(mostly_blank) > 20 and np.all(np.diff(mostly_blank) == 1)
    assert np.all(r.quality[mostly_blank[2:]] != QUALITY_OK)
    assert np.all(r.quality[share == 1.0] == QUALITY_LOST)
    ok = r.quality == QUALITY_OK
    assert np.all(err[ok] < 0.05), f"OK frames off by {err[ok].max():.3f} m"
    assert np.all(ok[-10:]) and np.all(err[-10:] < 0.03)  # re-acquired on the far side


def test_the_reported_sigma_grows_as_the_view_runs_onto_blank_ground(patch_flight):
    r = run_vo_on_flight(patch_flight, _modes(150), 0, None, cost_model=COST)
    share = np.array([_blank_share(f.truth_position_ned_m[1]) for f in patch_flight.frames])
    sigma = r.sigma_m[:, :2].max(axis=1)
    tracked = r.quality != QUALITY_LOST
    on_mat, half_on = tracked & (share == 0.0), tracked & (share > 0.6)
    assert half_on.sum() >= 3
    assert sigma[half_on].min() > 2 * np.median(sigma[on_mat])
    err = np.abs(r.pos_err).max(axis=1)
    assert np.all(err[half_on] < 3 * sigma[half_on])


def test_a_brightness_step_to_0_6_loses_no_frame_and_leaves_no_offset(flight_short):
    import msgspec

    frames = [msgspec.structs.replace(f, image=(f.image * 0.6).astype(np.uint8)) if i >= 40 else f
              for i, f in enumerate(flight_short.frames)]
    stepped = msgspec.structs.replace(flight_short, frames=frames)
    base = run_vo_on_flight(flight_short, _modes(150), 0, None, cost_model=COST)
    r = run_vo_on_flight(stepped, _modes(150), 0, None, cost_model=COST)
    assert np.count_nonzero(r.quality == QUALITY_LOST) == 0
    late = slice(len(frames) - 20, None)
    offset = np.abs(r.pos_err[late] - base.pos_err[late]).max()
    assert offset < 0.005, f"offset after the step {offset:.4f} m"


def test_mode_0_with_15_corners_reports_ok_on_the_mat(flight_short):
    r = run_vo_on_flight(flight_short, _modes(15), 0, None, cost_model=COST)
    assert np.count_nonzero(r.quality == QUALITY_OK) >= 0.8 * len(r.quality)

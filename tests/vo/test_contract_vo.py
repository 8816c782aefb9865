"""Contract VO on frames rendered by the sim's camera renderer (real OpenCV, no canned data)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST, QUALITY_OK
from schemas.profile import Knobs
from services.vo.contract_vo import ContractVo, VoFrame
from services.profiler.flight_eval import run_vo_on_flight
from services.vo.vo_config import VoMode

RELAXED_S = 0.045  # a deadline that never binds (just below the 50 ms frame period)


def _modes(*corners: int, deadline_s: float = RELAXED_S) -> dict[int, VoMode]:
    return {i: VoMode(mode_id=i, knobs=Knobs(n_corners=c), deadline_s=deadline_s) for i, c in enumerate(corners)}


def _p90_inf(err: np.ndarray) -> float:
    return float(np.max(np.nanpercentile(np.abs(err), 90, axis=0)))


def test_best_mode_p90_position_error_within_5cm_over_20s_flight_at_1m(flight_20s):
    assert len(flight_20s.frames) == 400
    assert np.allclose([f.truth_position_ned_m[2] for f in flight_20s.frames], -1.0, atol=0.1)
    result = run_vo_on_flight(flight_20s, _modes(200), 0)
    assert _p90_inf(result.pos_err) <= 0.05
    assert np.count_nonzero(result.quality == QUALITY_LOST) == 0
    assert np.count_nonzero(result.quality == QUALITY_OK) >= 0.95 * len(result.quality)


def test_accuracy_improves_with_corner_count_until_the_scene_runs_out(flight_20s):
    corners = (10, 25, 200, 1500)
    results = {c: run_vo_on_flight(flight_20s, _modes(c), 0) for c in corners}
    pos = {c: _p90_inf(r.pos_err) for c, r in results.items()}
    vel = {c: _p90_inf(r.vel_err) for c, r in results.items()}
    assert pos[10] > 2 * pos[200] and pos[25] > pos[200]
    assert vel[10] > vel[200] and vel[25] > vel[200]
    # the mat has only so many good corners: a cap of 1500 is never reached
    assert results[1500].n_features.mean() < 0.8 * 1500


def test_deadline_of_a_freshly_profiled_mode_is_met_on_99_percent_of_frames(flight_short):
    measured = run_vo_on_flight(flight_short, _modes(100), 0)
    p90 = float(np.percentile(measured.compute_s, 90))
    # shared machine: a generous margin over the delta just measured here
    deadline = min(max(2.0 * p90, p90 + 0.004), RELAXED_S)
    result = run_vo_on_flight(flight_short, _modes(100, deadline_s=deadline), 0)
    assert result.deadline_met.mean() >= 0.99
    assert np.all(result.compute_s[result.deadline_met] <= deadline)


def test_tight_deadline_stops_refining_early_and_still_estimates(flight_short):
    full = run_vo_on_flight(flight_short, _modes(300), 0)
    tight = float(np.percentile(full.compute_s, 50)) * 0.7
    result = run_vo_on_flight(flight_short, _modes(300, deadline_s=tight), 0)
    assert np.count_nonzero(result.quality == QUALITY_LOST) <= 0.05 * len(result.quality)
    assert _p90_inf(result.pos_err) <= 0.1
    assert np.median(result.compute_s) < np.median(full.compute_s)
    reported_misses = ~result.deadline_met
    assert np.all(result.compute_s[reported_misses] > tight)


def test_contract_change_takes_effect_on_the_next_frame(flight_short):
    modes = {0: VoMode(mode_id=0, knobs=Knobs(n_corners=40), deadline_s=0.03),
             1: VoMode(mode_id=1, knobs=Knobs(n_corners=200, klt_window_px=15), deadline_s=0.04)}
    result = run_vo_on_flight(flight_short, modes, 0, mode_schedule={30: 1, 60: 0})
    assert np.all(result.mode_id[:30] == 0)
    assert np.all(result.mode_id[30:60] == 1)
    assert np.all(result.mode_id[60:] == 0)
    assert result.n_features[31:60].mean() > 2 * result.n_features[:30].mean()


def test_contract_for_a_later_frame_waits_for_that_frame(flight_short):
    vo = ContractVo(flight_short.camera, _modes(40, 80), initial_mode=0,
                    initial_position_ned_m=flight_short.frames[0].truth_position_ned_m)
    vo.request_mode(1, from_frame_seq=flight_short.frames[3].frame_seq)
    ids = [vo.process(_frame(f)).mode_id for f in flight_short.frames[:6]]
    assert ids == [0, 0, 0, 1, 1, 1]
    with pytest.raises(KeyError):
        vo.request_mode(7)


def _frame(f, image=None, range_m=None) -> VoFrame:
    return VoFrame(image=f.image if image is None else image, stamp_ns=f.stamp_ns, frame_seq=f.frame_seq,
                   q_wxyz=f.q_wxyz, range_m=f.range_m if range_m is None else range_m)


def test_blank_saturated_frozen_and_noise_frames_are_flagged_without_a_jump(flight_short):
    frames = flight_short.frames
    vo = ContractVo(flight_short.camera, _modes(150), initial_position_ned_m=frames[0].truth_position_ned_m)
    shape = frames[0].image.shape
    bad = {20: np.zeros(shape, np.uint8), 21: np.full(shape, 128, np.uint8),
           40: np.full(shape, 255, np.uint8), 60: None, 61: None,
           80: np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)}
    for i, f in enumerate(frames):
        image = frames[59].image if i in (60, 61) else bad.get(i, f.image)
        est = vo.process(_frame(f, image=image))
        err = np.abs(np.asarray(est.position_ned_m) - f.truth_position_ned_m).max()
        if i in (20, 21, 40):
            assert est.quality == QUALITY_LOST and not est.has_velocity
        elif i in (60, 61):
            assert est.quality in (QUALITY_DEGRADED, QUALITY_LOST)
        elif i == 80:
            assert est.quality != QUALITY_OK or err < 0.05
        assert err < 0.15, f"frame {i}: error {err:.3f} m"
        assert all(math.isfinite(v) for v in est.position_ned_m + est.velocity_ned_mps)
    assert vo.stats.lost >= 3


def test_missing_range_degrades_but_keeps_tracking(flight_short):
    frames = flight_short.frames
    vo = ContractVo(flight_short.camera, _modes(150), initial_position_ned_m=frames[0].truth_position_ned_m)
    for i, f in enumerate(frames[:40]):
        est = vo.process(_frame(f, range_m=math.nan if 10 <= i < 20 else None))
        if 10 <= i < 20:
            assert est.quality == QUALITY_DEGRADED
        assert np.abs(np.asarray(est.position_ned_m) - f.truth_position_ned_m).max() < 0.05


def test_a_height_error_in_the_first_map_is_pulled_out_by_the_range_finder(flight_short):
    """The first map is placed at the first range reading; 3 cm off there is a scale error
    the image alone keeps. The scale pull (VoConfig.range_scale_gain) averages it out."""
    import msgspec

    from services.vo.vo_config import VoConfig

    frames = list(flight_short.frames)
    frames[0] = msgspec.structs.replace(frames[0], range_m=frames[0].range_m + 0.03)
    biased = msgspec.structs.replace(flight_short, frames=frames)
    late = slice(len(frames) // 2, None)
    z_err = {g: np.abs(run_vo_on_flight(biased, _modes(200), 0, VoConfig(range_scale_gain=g)).pos_err[late, 2])
             for g in (0.0, VoConfig().range_scale_gain)}
    assert np.median(z_err[0.0]) > 0.01
    assert np.percentile(z_err[VoConfig().range_scale_gain], 90) < 0.005

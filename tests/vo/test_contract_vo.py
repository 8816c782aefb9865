"""Contract VO on frames rendered by the sim's camera renderer (real OpenCV, no canned data).

Compute time comes from the VO's stage cost model (ModelComputeClock), not the wall clock:
every run here is deterministic, and the anytime cut-off and the deadline are asserted
exactly. The wall-clock figures (compute time, deadlines met) are in tests/bench/bench_vo.py."""
from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST, QUALITY_OK
from schemas.profile import Knobs
from services.profiler.flight_eval import run_vo_on_flight
from services.vo.contract_vo import ContractVo, VoFrame
from services.vo.deadline import Charge, CostModel, ModelComputeClock
from services.vo.vo_config import VoConfig, VoMode

RELAXED_S = 0.045  # a deadline that never binds (just below the 50 ms frame period)
COST = CostModel()  # the VO's own prior: its stage cost predictions are exact


def _run(flight, modes, mode_id=0, config=None, **kw):
    return run_vo_on_flight(flight, modes, mode_id, config, cost_model=COST, **kw)


def _vo(flight, modes, trace: list[Charge] | None = None, **kw) -> ContractVo:
    return ContractVo(flight.camera, modes, initial_position_ned_m=flight.frames[0].truth_position_ned_m,
                      clock=ModelComputeClock(COST, trace), **kw)


def _modes(*corners: int, deadline_s: float = RELAXED_S) -> dict[int, VoMode]:
    return {i: VoMode(mode_id=i, knobs=Knobs(n_corners=c), deadline_s=deadline_s) for i, c in enumerate(corners)}


def _p90_inf(err: np.ndarray) -> float:
    return float(np.max(np.nanpercentile(np.abs(err), 90, axis=0)))


@pytest.mark.slow  # the VO over the 400 frames of the 20 s flight
def test_best_mode_p90_position_error_within_5cm_over_20s_flight_at_1m(flight_20s):
    assert len(flight_20s.frames) == 400
    assert np.allclose([f.truth_position_ned_m[2] for f in flight_20s.frames], -1.0, atol=0.1)
    result = _run(flight_20s, _modes(200))
    assert _p90_inf(result.pos_err) <= 0.05
    assert np.count_nonzero(result.quality == QUALITY_LOST) == 0
    assert np.count_nonzero(result.quality == QUALITY_OK) >= 0.95 * len(result.quality)


@pytest.mark.slow
def test_accuracy_improves_with_corner_count(flight_20s):
    corners = (10, 25, 200)
    results = {c: _run(flight_20s, _modes(c), 0) for c in corners}
    pos = {c: _p90_inf(r.pos_err) for c, r in results.items()}
    vel = {c: _p90_inf(r.vel_err) for c, r in results.items()}
    assert pos[10] > 2 * pos[200] and pos[25] > pos[200]
    assert vel[10] > vel[200] and vel[25] > vel[200]


def test_the_scene_runs_out_of_corners_before_a_cap_of_1500(flight_short):
    # the mat has only so many good corners: a cap of 1500 is never reached
    assert _run(flight_short, _modes(1500), 0).n_features.mean() < 0.8 * 1500


def _frames_of(trace: list[Charge]) -> list[list[Charge]]:
    """The trace cut at each frame's first charge."""
    cuts = [i for i, c in enumerate(trace) if c.stage == "frame"] + [len(trace)]
    return [trace[a:b] for a, b in zip(cuts, cuts[1:], strict=False)]


def _rebuilt_maps(flight, result) -> set[int]:
    """Frames whose map was built from nothing: the first one and every LOST restart."""
    return {0} | {int(k) for k in np.flatnonzero(result.quality == QUALITY_LOST)}


def test_a_freshly_profiled_deadline_is_met_on_every_frame_that_keeps_its_map(flight_short):
    measured = _run(flight_short, _modes(100))
    deadline = float(np.percentile(measured.compute_s, 90))
    result = _run(flight_short, _modes(100, deadline_s=deadline))
    misses = set(np.flatnonzero(~result.deadline_met).tolist())
    # an empty map is always detected in full (no estimate without one): those frames may overrun
    assert misses <= _rebuilt_maps(flight_short, result) and len(misses) <= 0.02 * len(result.compute_s)
    met = result.deadline_met
    assert np.all(result.compute_s[met] <= deadline - VoConfig().deadline_margin_s + 1e-12)
    assert np.array_equal(met, result.compute_s <= deadline)
    assert np.count_nonzero(result.quality == QUALITY_LOST) <= 1


def test_the_anytime_cut_off_runs_a_stage_only_when_its_cost_fits_the_deadline(flight_short):
    """From the charge trace of the cost-model clock: every refinement iteration and every
    detection cell of a map that is being kept started with its cost inside the frame's
    budget, and KLT tracked exactly what left room for RANSAC, one refinement iteration and
    one detection cell (never fewer than min_inliers)."""
    cfg, trace = VoConfig(), list[Charge]()
    deadline = 0.0015
    vo = _vo(flight_short, _modes(400, deadline_s=deadline), trace)
    tracked, rebuilt = [], {0}
    for k, f in enumerate(flight_short.frames):
        tracked.append(len(vo._track))
        if vo.process(_frame(f)).quality == QUALITY_LOST:
            rebuilt.add(k)
    limit = deadline - cfg.deadline_margin_s
    cut = 0
    for k, charges in enumerate(_frames_of(trace)):
        t0 = charges[0].t_s
        for c in charges:
            if c.stage == "refine" or (c.stage == "detect" and k not in rebuilt):
                assert c.t_s + COST.stage(c.stage).cost_s(1) - t0 <= limit + 1e-12, (k, c)
        for c in (c for c in charges if c.stage == "klt"):
            # KLT + RANSAC of n points, one refinement iteration and one detection cell fit
            reserve = COST.refine.cost_s(1) + COST.detect.cost_s(1) + COST.ransac.fixed_s + COST.klt.fixed_s
            fit = int((limit - (c.t_s - t0) - reserve) / (COST.klt.per_unit_s + COST.ransac.per_unit_s))
            # the VO budgets by its online fit of the costs: exact up to float rounding (+-1 point)
            assert abs(c.units - min(tracked[k], max(fit, cfg.min_inliers))) <= 1, (k, c, tracked[k], fit)
            cut += c.units < tracked[k]
    assert cut > 0 and vo.stats.truncated_tracking == cut


def test_tight_deadline_stops_refining_early_and_still_estimates(flight_short):
    full = _run(flight_short, _modes(300))
    tight = float(np.percentile(full.compute_s, 50)) * 0.7
    result = _run(flight_short, _modes(300, deadline_s=tight))
    assert np.count_nonzero(result.quality == QUALITY_LOST) <= 0.05 * len(result.quality)
    assert _p90_inf(result.pos_err) <= 0.1
    assert np.median(result.compute_s) < np.median(full.compute_s)
    reported_misses = ~result.deadline_met
    assert np.all(result.compute_s[reported_misses] > tight)
    assert set(np.flatnonzero(reported_misses).tolist()) <= _rebuilt_maps(flight_short, result)


def test_a_modelled_run_repeats_bit_for_bit(flight_short):
    a, b = (_run(flight_short, _modes(100, deadline_s=0.001)) for _ in range(2))
    for name in ("pos_err", "vel_err", "compute_s", "quality", "deadline_met", "n_features"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=name != "deadline_met"), name


def test_contract_change_takes_effect_on_the_next_frame(flight_short):
    modes = {0: VoMode(mode_id=0, knobs=Knobs(n_corners=40), deadline_s=0.03),
             1: VoMode(mode_id=1, knobs=Knobs(n_corners=200, klt_window_px=15), deadline_s=0.04)}
    result = _run(flight_short, modes, 0, mode_schedule={30: 1, 60: 0})
    assert np.all(result.mode_id[:30] == 0)
    assert np.all(result.mode_id[30:60] == 1)
    assert np.all(result.mode_id[60:] == 0)
    assert result.n_features[31:60].mean() > 2 * result.n_features[:30].mean()


def test_contract_for_a_later_frame_waits_for_that_frame(flight_short):
    vo = _vo(flight_short, _modes(40, 80), initial_mode=0)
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
    vo = _vo(flight_short, _modes(150))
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
    vo = _vo(flight_short, _modes(150))
    for i, f in enumerate(frames[:40]):
        est = vo.process(_frame(f, range_m=math.nan if 10 <= i < 20 else None))
        if 10 <= i < 20:
            assert est.quality == QUALITY_DEGRADED
        assert np.abs(np.asarray(est.position_ned_m) - f.truth_position_ned_m).max() < 0.05


def test_a_height_error_in_the_first_map_is_pulled_out_by_the_range_finder(flight_short):
    """The first map is placed at the first range reading; 3 cm off there is a scale error
    the image alone keeps. The scale pull (VoConfig.range_scale_gain) averages it out."""
    import msgspec

    frames = list(flight_short.frames)
    frames[0] = msgspec.structs.replace(frames[0], range_m=frames[0].range_m + 0.03)
    biased = msgspec.structs.replace(flight_short, frames=frames)
    late = slice(len(frames) // 2, None)
    z_err = {g: np.abs(_run(biased, _modes(200), 0, VoConfig(range_scale_gain=g)).pos_err[late, 2])
             for g in (0.0, VoConfig().range_scale_gain)}
    assert np.median(z_err[0.0]) > 0.01
    assert np.percentile(z_err[VoConfig().range_scale_gain], 90) < 0.005

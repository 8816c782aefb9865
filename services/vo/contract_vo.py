"""Contract visual odometry for a downward camera over planar ground (the report's
Sec. III "anytime" estimator and Sec. VII-A contract SVO, DESIGN.md §1).

Per frame, under the mode m = (knobs, delta_m) the last Contract selected:

1. frame check, whole-frame and per cell (blank / saturated / frozen -> flagged estimate,
   tracking reset; low texture -> tracked, DEGRADED, sigma inflated); an exposure step
   scales the last frame by the mean ratio before KLT;
2. altitude h = range * (R_wb e_z)_z (flat ground) from the range finder;
3. KLT (cv2.calcOpticalFlowPyrLK, knobs: pyramid levels, window, iterations) of the map's
   ground points from the last frame, seeded by projecting them at the predicted position;
4. outlier rejection: RANSAC homography ground -> image (cv2.findHomography), then a gate
   around the median of the per-point positions p_xy = G_xy - h d_xy / d_z;
5. Gauss-Newton refinement of p (refine_iterations) with a range prior on p_z;
6. keyframe: when fewer than replenish_fraction * #C corners remain, new corners are
   detected cell by cell (cap #C) and back-projected to the ground at the new estimate.

Honest quality: DEGRADED below good_inlier_fraction * #C inliers, on low texture, a
truncated track or no range; the reported std grows as sqrt(#C / inliers) and with
1 / textured fraction, so it rises with the loss of support, before the error does.
A restart keeps the motion prior: the new map is placed at the predicted position
(constant velocity from the last fit, at most max_coast_s) and the velocity fit is kept.

Anytime contract, scheduled within the budget: the frame's budget is delta_m from its
arrival. Every frame's schedule holds KLT + RANSAC for the points that fit, one refinement
iteration and one detection cell: KLT tracks only as many points as leave room for the
rest, RANSAC is skipped when it would not fit, refinement stops when the next iteration
would not fit, and replenishment (whenever the map is below replenish_fraction * #C, the
emptiest cells first, each cell's quota raised so that the cells that fit can refill the
map) stops between cells. A restart re-detects within the budget too (at least one cell);
only the very first map is detected whole. Stage costs are fitted online per mode
(StageCost: fixed and per-unit parts). While the velocity is unknown (first frames, after
a restart) KLT runs with at least acquire_pyramid_levels levels and acquire_window_px.
The estimate reports the compute time used, deadline_met and the mode.
Time is passed in (stamp_ns); compute time comes from the ComputeClock the VO is given
(services/vo/deadline.py: the wall clock, or a cost model for deterministic runs).
"""
from __future__ import annotations

import logging
import math

import cv2
import msgspec
import numpy as np

from schemas.frames import quat_to_matrix, vec3
from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST, QUALITY_OK, CameraInfo, VoEstimate
from services.vo.contract_switch import ContractSwitch
from services.vo.corner_detect import detect_corners
from services.vo.deadline import ComputeClock, FrameBudget, OverrunMargin, StageCost, WallComputeClock
from services.vo.frame_quality import FrameCheck, FrameVerdict, check_frame
from services.vo.ground_geometry import GroundCameraModel
from services.vo.pose_solve import PosePrior, linear_position, refine_pose
from services.vo.velocity_fit import VelocityFit
from services.vo.vo_config import VoConfig, VoMode

log = logging.getLogger(__name__)


class VoFrame(msgspec.Struct, kw_only=True):
    """One VO input. image: (H, W) uint8 rectified. stamp_ns: exposure time [ns].
    q_wxyz: autopilot attitude at the frame (body FRD -> NED). range_m: downward range [m]
    (NaN when none). arrival_s: the VO's compute clock at frame arrival (None: now).
    """

    image: np.ndarray
    stamp_ns: int
    frame_seq: int
    q_wxyz: tuple[float, float, float, float]
    range_m: float = math.nan
    arrival_s: float | None = None


class VoStats(msgspec.Struct, kw_only=True):
    """Counters since construction."""

    frames: int = 0
    lost: int = 0
    degraded: int = 0
    deadline_missed: int = 0
    truncated_tracking: int = 0
    skipped_ransac: int = 0
    keyframes: int = 0
    mode_switches: int = 0


class _Track:
    """The map: ground points (N, 2) [m] and their pixels (N, 2) in the last frame."""

    def __init__(self) -> None:
        self.ground = np.empty((0, 2))
        self.pixels = np.empty((0, 2), np.float32)
        self.pyramid: np.ndarray | None = None  # last frame (KLT builds its pyramid)

    def keep(self, mask: np.ndarray) -> None:
        self.ground, self.pixels = self.ground[mask], self.pixels[mask]

    def __len__(self) -> int:
        return len(self.ground)


class _ModeCosts:
    """The learnt stage costs of one mode (its knobs set the per-point KLT cost) and the
    margin it keeps before its deadline."""

    def __init__(self, config: VoConfig, deadline_s: float) -> None:
        prior = config.cost_model
        self.klt = StageCost.from_model(prior.klt)
        self.detect = StageCost.from_model(prior.detect)
        self.ransac = StageCost.from_model(prior.ransac)
        self.refine = StageCost.from_model(prior.refine)
        self.margin = OverrunMargin(config.deadline_margin_s, config.max_margin_fraction * deadline_s,
                                    config.margin_step_fraction * deadline_s, config.late_share)


class ContractVo:
    """The VO core. ``process(VoFrame) -> VoEstimate``; ``request_mode`` switches the mode
    from a given frame on (a Contract's from_frame_seq). ``clock``: where compute time is
    read and work charged (default: the wall clock)."""

    def __init__(self, camera: CameraInfo, modes: dict[int, VoMode], config: VoConfig | None = None,
                 initial_mode: int | None = None, initial_position_ned_m=(0.0, 0.0, 0.0),
                 clock: ComputeClock | None = None) -> None:
        if not modes:
            raise ValueError("ContractVo needs at least one mode")
        self.config = config or VoConfig()
        self.model = GroundCameraModel(camera)
        self.modes = dict(modes)
        self.mode = self.modes[min(self.modes) if initial_mode is None else initial_mode]
        self._switch = ContractSwitch(self.mode.mode_id, self.modes)
        self.stats = VoStats()
        self.position = np.asarray(initial_position_ned_m, dtype=float).copy()
        self.velocity = np.zeros(3)
        self._velocity_fit = VelocityFit(self.config.velocity_window)
        self._track = _Track()
        self._prev_image: np.ndarray | None = None
        self._prev_mean = math.nan
        self._check = FrameCheck(FrameVerdict.OK, math.nan, 1.0)
        self._last_stamp_ns: int | None = None
        self._last_altitude_m = max(-self.position[2], self.config.min_range_m)
        self.clock: ComputeClock = clock or WallComputeClock()
        self._mode_costs: dict[int, _ModeCosts] = {}
        self._acquiring = True

    @property
    def costs(self) -> _ModeCosts:
        """The current mode's learnt stage costs."""
        mode_id = self.mode.mode_id
        if mode_id not in self._mode_costs:
            self._mode_costs[mode_id] = _ModeCosts(self.config, self.mode.deadline_s)
        return self._mode_costs[mode_id]

    # -- contract -----------------------------------------------------------------------
    def request_mode(self, mode_id: int, from_frame_seq: int = 0) -> None:
        """Use mode ``mode_id`` for frames with seq >= from_frame_seq (KeyError if unknown)."""
        self._switch.request(mode_id, from_frame_seq)

    def _apply_pending(self, frame_seq: int) -> None:
        self.mode = self.modes[self._switch.mode_for(frame_seq)]
        self.stats.mode_switches = self._switch.switches

    # -- per frame ----------------------------------------------------------------------
    def process(self, frame: VoFrame) -> VoEstimate:
        """Estimate position/velocity at frame.stamp_ns within the mode's deadline."""
        self._apply_pending(frame.frame_seq)
        budget = FrameBudget(self.mode.deadline_s, frame.arrival_s, self.costs.margin.margin_s, self.clock)
        self.clock.charge("frame", 1)
        self.stats.frames += 1
        self._check = check_frame(frame.image, self._prev_image, self.config.frame_check)
        verdict = self._check.verdict
        frozen = verdict is FrameVerdict.FROZEN
        if verdict not in (FrameVerdict.OK, FrameVerdict.LOW_TEXTURE):
            return self._flagged(frame, budget, QUALITY_DEGRADED if frozen else QUALITY_LOST, reset=not frozen)
        self._prev_image = frame.image
        self._compensate_exposure(self._check.mean_gray)
        R_wb = quat_to_matrix(frame.q_wxyz)
        altitude_m, range_ok = self._altitude(frame.range_m, R_wb)
        levels, win_px = self.mode.knobs.pyramid_levels, self.mode.knobs.klt_window_px
        tracking = not self._acquiring  # a frame of the mode's own schedule (not a new map's)
        if not tracking:
            levels, win_px = max(levels, self.config.acquire_pyramid_levels), max(win_px, self.config.acquire_window_px)
        win = (win_px, win_px)
        pyramid = frame.image  # OpenCV 5's Python binding takes images, not built pyramids
        n_tracked, truncated = self._track_points(pyramid, win, levels, R_wb, altitude_m, frame, budget)
        if n_tracked < self.config.min_inliers:
            return self._restart(frame, pyramid, R_wb, altitude_m, budget)
        p_pred = self._predicted_position(frame.stamp_ns)
        p, n_inliers, iterations, rms = self._estimate(R_wb, altitude_m, p_pred, budget)
        if p is None:
            return self._restart(frame, pyramid, R_wb, altitude_m, budget)
        if range_ok:
            p = self._rescale_map(p, altitude_m)
        self._accept(frame.stamp_ns, p)
        self._acquiring = self._velocity_fit.velocity() is None
        self._replenish(frame.image, self._R_wb, budget)
        self._track.pyramid = pyramid
        degraded = (truncated or not range_ok or verdict is FrameVerdict.LOW_TEXTURE
                    or n_inliers < self.config.good_inlier_fraction * self.mode.knobs.n_corners
                    or (iterations == 0 and self.mode.knobs.refine_iterations > 0))
        est = self._estimate_msg(frame, budget, QUALITY_DEGRADED if degraded else QUALITY_OK,
                                 n_inliers, rms, altitude_m)
        if tracking:  # a new map's detection overruns by design: the margin cannot help it
            self.costs.margin.update(late=not est.deadline_met)
        return est

    def _altitude(self, range_m: float, R_wb: np.ndarray) -> tuple[float, bool]:
        """Height above the flat ground [m] from the range along body z; last one if invalid."""
        c = self.config
        tilt_cos = float(R_wb[2, 2])
        if math.isfinite(range_m) and c.min_range_m <= range_m <= c.max_range_m and tilt_cos > 0.3:
            self._last_altitude_m = range_m * tilt_cos
            return self._last_altitude_m, True
        return self._last_altitude_m, False

    def _compensate_exposure(self, mean_gray: float) -> None:
        """Brightness constancy across an exposure step: scale the last frame (KLT's
        template) by the ratio of the frame means when it differs by > brightness_step."""
        prev, self._prev_mean = self._prev_mean, mean_gray
        tr = self._track
        if tr.pyramid is None or not math.isfinite(prev) or prev <= 0.0:
            return
        ratio = mean_gray / prev
        if abs(ratio - 1.0) > self.config.brightness_step:
            tr.pyramid = cv2.convertScaleAbs(tr.pyramid, alpha=ratio)

    def _predicted_position(self, stamp_ns: int) -> np.ndarray:
        """Constant-velocity prediction p + v dt, dt capped at max_coast_s."""
        if self._last_stamp_ns is None or self._velocity_fit.velocity() is None:
            return self.position.copy()
        dt = max((stamp_ns - self._last_stamp_ns) * 1e-9, 0.0)
        return self.position + self.velocity * min(dt, self.config.max_coast_s)

    def _track_points(self, pyramid, win, levels, R_wb, altitude_m, frame, budget) -> tuple[int, bool]:
        """KLT of the map points into this frame; returns (points kept, truncated)."""
        tr = self._track
        if tr.pyramid is None or len(tr) == 0:
            return 0, False
        n_fit = self._trackable_points(budget)
        truncated = n_fit < len(tr)
        if truncated:
            self.stats.truncated_tracking += 1
            tr.keep(np.arange(len(tr)) < max(n_fit, self.config.min_inliers))
        p_pred = self._predicted_position(frame.stamp_ns)
        p_pred[2] = -altitude_m
        guess, _ = self.model.project(tr.ground, R_wb, p_pred)
        guess = guess.astype(np.float32)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, self.mode.knobs.klt_iterations, 0.01)
        t0 = self.clock.now_s()
        nxt, status, err = cv2.calcOpticalFlowPyrLK(
            tr.pyramid, pyramid, tr.pixels.reshape(-1, 1, 2), guess.reshape(-1, 1, 2).copy(),
            winSize=win, maxLevel=levels, criteria=criteria, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        self.clock.charge("klt", len(tr))
        self.costs.klt.update(self.clock.now_s() - t0, len(tr))
        nxt = np.asarray(nxt, np.float32).reshape(-1, 2)
        b = self.config.border_px
        inside = ((nxt[:, 0] >= b) & (nxt[:, 0] < self.model.width - b)
                  & (nxt[:, 1] >= b) & (nxt[:, 1] < self.model.height - b))
        ok = (status.ravel() == 1) & (err.ravel() < self.config.klt_max_error) & inside
        tr.pixels = nxt
        tr.keep(ok)
        return len(tr), truncated

    def _trackable_points(self, budget: FrameBudget) -> int:
        """Points KLT may track this frame: KLT and RANSAC of n points plus the reserve
        (one refinement iteration, one detection cell) fit in the remaining budget."""
        c = self.costs
        reserve = c.refine.predict(1) + c.detect.predict(1) + c.ransac.fixed_s + c.klt.fixed_s
        per_point = c.klt.per_unit_s + c.ransac.per_unit_s
        if per_point <= 0.0:
            return 1 << 30
        return max(int((budget.remaining_s() - reserve) / per_point), 0)

    def _ransac_inliers(self, budget: FrameBudget) -> None:
        tr = self._track
        if not budget.fits(self.costs.ransac.predict(len(tr)) + self.costs.refine.predict(1)):
            self.stats.skipped_ransac += 1
            return
        t0 = self.clock.now_s()
        H, mask = cv2.findHomography(tr.ground, tr.pixels, cv2.RANSAC, self.config.ransac_reproj_px,
                                     maxIters=200, confidence=0.99)
        self.clock.charge("ransac", len(tr))
        self.costs.ransac.update(self.clock.now_s() - t0, len(tr))
        if H is not None and mask is not None and int(mask.sum()) >= self.config.min_inliers:
            tr.keep(mask.ravel().astype(bool))

    def _estimate(self, R_wb, altitude_m, p_pred, budget) -> tuple[np.ndarray | None, int, int, float]:
        """(position (3,) or None, inliers, refinement iterations, rms px) of this frame."""
        c, tr = self.config, self._track
        self._ransac_inliers(budget)
        per_point = linear_position(self.model, tr.pixels, tr.ground, R_wb, altitude_m)
        finite = np.all(np.isfinite(per_point), axis=1)
        if finite.sum() < c.min_inliers:
            return None, 0, 0, math.nan
        tr.keep(finite)
        p0 = np.array([*np.median(per_point[finite], axis=0), -altitude_m])
        t0 = self.clock.now_s()

        def keep_going() -> bool:  # asked before each iteration: charge the one it allows
            if not budget.fits(self.costs.refine.predict(1)):
                return False
            self.clock.charge("refine", 1)
            return True

        prior = PosePrior(-altitude_m, c.range_sigma_m, c.attitude_sigma_rad)
        p, R_wb, iterations, rms = refine_pose(
            self.model, tr.pixels.astype(float), tr.ground, R_wb, p0, prior,
            c.pixel_sigma_px, c.huber_px, self.mode.knobs.refine_iterations, keep_going)
        self.costs.refine.update(self.clock.now_s() - t0, iterations)
        self._R_wb = R_wb
        uv, _ = self.model.project(tr.ground, R_wb, p)
        tr.keep(np.linalg.norm(uv - tr.pixels, axis=1) <= c.gate_px)
        jump_m = float(np.linalg.norm(p[:2] - p_pred[:2]))
        if len(tr) < c.min_inliers or jump_m > c.max_jump_m:
            log.debug("frame rejected: %d inliers, %.2f m from the prediction", len(tr), jump_m)
            return None, len(tr), iterations, rms
        return p, len(tr), iterations, rms

    def _rescale_map(self, p: np.ndarray, altitude_m: float) -> np.ndarray:
        """Pull the map's scale toward the range finder (first-order filter, gain g).

        The map's points were placed at a keyframe's estimated height, so that height's error
        is a scale error the image alone keeps for as long as the points are tracked.
        Scaling the ground points about the camera's nadir (p_xy, 0) and the height by
        f = 1 + g (h_range - h) / h leaves every projection unchanged (a similarity of the
        scene), so only the range readings move the scale, averaged over ~1/g frames.
        """
        g, h = self.config.range_scale_gain, -float(p[2])
        if g <= 0.0 or h <= 0.0:
            return p
        f = 1.0 + g * (altitude_m - h) / h
        tr = self._track
        tr.ground = p[:2] + (tr.ground - p[:2]) * f
        return np.array([p[0], p[1], -h * f])

    def _accept(self, stamp_ns: int, p: np.ndarray) -> None:
        self.position = p
        self._velocity_fit.add(stamp_ns, p)
        fit = self._velocity_fit.velocity()
        self.velocity = fit if fit is not None else np.zeros(3)
        self._last_stamp_ns = stamp_ns

    def _replenish(self, image: np.ndarray, R_wb: np.ndarray, budget: FrameBudget) -> None:
        """Keyframe: add corners (cap #C) when tracking fell below replenish_fraction * #C."""
        c, tr, n_c = self.config, self._track, self.mode.knobs.n_corners
        if len(tr) >= c.replenish_fraction * n_c:
            return
        self.stats.keyframes += 1
        cells = c.detect_cells_x * c.detect_cells_y
        free = cells if self._last_stamp_ns is None else (1 if len(tr) == 0 else 0)  # first map; restart
        fit = min(max(self.costs.detect.affordable_units(budget.remaining_s()), free, 1), cells)
        done = [0]
        new = detect_corners(
            image, tr.pixels, n_c - len(tr), c.detect_cells_x, c.detect_cells_y, c.quality_level,
            c.min_distance_px, c.min_eigen, lambda: self._may_detect_cell(done, free, budget),
            lambda s: self.costs.detect.update(s, 1), self.clock.now_s, max_cells=fit)
        if len(new) == 0:
            return
        ground = self.model.back_project(new.astype(float), R_wb, self.position)
        ok = np.all(np.isfinite(ground), axis=1)
        tr.ground = np.concatenate((tr.ground, ground[ok]))
        tr.pixels = np.concatenate((tr.pixels, new[ok])).astype(np.float32)

    def _may_detect_cell(self, done: list[int], free: int, budget: FrameBudget) -> bool:
        """The anytime check before a detection cell: it fits, or it is one of the ``free``
        cells (the whole first map; the first cell of a restart)."""
        if not (done[0] < free or budget.fits(self.costs.detect.predict(1))):
            return False
        done[0] += 1
        self.clock.charge("detect", 1)
        return True

    def _restart(self, frame, pyramid, R_wb, altitude_m, budget) -> VoEstimate:
        """Tracking lost (or first frame): new map at the last position; LOST estimate."""
        first = self._last_stamp_ns is None
        self._track = _Track()
        p = self._predicted_position(frame.stamp_ns)  # the motion prior carries the map on
        self.position = np.array([p[0], p[1], -altitude_m])
        if not first:
            self._last_stamp_ns = frame.stamp_ns
        self._acquiring = True
        self._replenish(frame.image, R_wb, budget)
        self._track.pyramid = pyramid
        if first:
            self._last_stamp_ns = frame.stamp_ns
            self._velocity_fit.add(frame.stamp_ns, self.position)
            return self._estimate_msg(frame, budget, QUALITY_DEGRADED, len(self._track), math.nan,
                                      altitude_m, has_velocity=False)
        return self._flagged(frame, budget, QUALITY_LOST, reset=False)

    def _flagged(self, frame, budget, quality: int, reset: bool) -> VoEstimate:
        """Estimate for a frame that could not be tracked: last position, flagged."""
        if reset:  # the map goes, the motion prior stays (a restart carries it on)
            self._track = _Track()
            self._prev_image = None
            self._prev_mean = math.nan
        return self._estimate_msg(frame, budget, quality, 0, math.nan, self._last_altitude_m,
                                  has_velocity=False)

    def _covariance(self, quality: int, n: int, rms_px: float, altitude_m: float) -> list[float]:
        c, m = self.config, self.mode
        if quality == QUALITY_LOST:
            sp, sv = np.full(3, c.lost_sigma_m), np.full(3, c.lost_sigma_m)
        else:
            rms = c.pixel_sigma_px if not math.isfinite(rms_px) else rms_px
            meas = rms * altitude_m / self.model.K[0, 0] / math.sqrt(max(n, 1))
            support = math.sqrt(max(m.knobs.n_corners / max(n, 1), 1.0)) / max(self._check.textured_fraction, 0.1)
            sp = np.maximum(np.maximum(np.asarray(m.sigma_m), c.sigma_floor_m) * support, meas)
            sv = np.maximum(np.asarray(m.sigma_vel_mps), c.sigma_vel_floor_mps)
        return np.diag(np.concatenate((sp, sv)) ** 2).ravel().tolist()

    def _estimate_msg(self, frame, budget, quality, n, rms_px, altitude_m, has_velocity=True) -> VoEstimate:
        if quality == QUALITY_LOST:
            self.stats.lost += 1
        elif quality == QUALITY_DEGRADED:
            self.stats.degraded += 1
        cov = self._covariance(quality, n, rms_px, altitude_m)
        compute_s = budget.elapsed_s()
        met = compute_s <= self.mode.deadline_s
        self.stats.deadline_missed += 0 if met else 1
        return VoEstimate(
            stamp_ns=frame.stamp_ns, frame_seq=frame.frame_seq,
            position_ned_m=vec3(self.position),
            velocity_ned_mps=vec3(self.velocity if has_velocity else np.zeros(3)),
            covariance=cov, mode_id=self.mode.mode_id, compute_time_s=compute_s,
            deadline_s=self.mode.deadline_s, deadline_met=met, quality=quality,
            n_features=int(n), has_velocity=has_velocity, source="vo")

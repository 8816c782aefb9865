"""Configuration of the contract VO and the modes it can run in (DESIGN.md §5)."""
from __future__ import annotations

import msgspec

from schemas.frames import vec3
from schemas.profile import ContractProfile, Knobs
from services.vo.deadline import CostModel
from services.vo.frame_quality import FrameCheckConfig


class VoConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Tunables of the VO core that are not mode knobs.

    quality_level: cv2.goodFeaturesToTrack quality relative to the best corner of a cell.
    min_eigen: absolute floor of a corner's Shi-Tomasi response (cv2.cornerMinEigenVal,
    blockSize 5; sensor noise of std 2 gray levels gives ~1e-4, the sim mat 2e-2..8e-2).
    min_distance_px: minimum spacing of corners [px]. detect_cells_x/_y: detection grid.
    replenish_fraction: detect new corners when tracked < fraction * #C.
    acquire_pyramid_levels / acquire_window_px: KLT's least pyramid levels and window [px]
    while the velocity is unknown (first frames, after a restart): the prediction is then
    the last position, and the image may have moved by v * T.
    border_px: tracked points closer than this to the image edge are dropped [px].
    klt_max_error: KLT error above which a track is dropped (cv2 err, gray levels).
    ransac_reproj_px: RANSAC homography inlier threshold [px].
    gate_px: per-point gate around the robust position (in pixels at the altitude) [px].
    huber_px: Huber threshold of the Gauss-Newton refinement [px].
    pixel_sigma_px: assumed tracking noise [px]; range_sigma_m: range finder noise [m];
    attitude_sigma_rad: autopilot attitude error std (prior of the refinement) [rad].
    range_scale_gain: per-frame gain pulling the map's scale toward the range finder
    (0: the scale of the keyframe that placed the points is kept) [1].
    min_inliers: below this the frame is LOST; good_inlier_fraction: below this fraction
    of the mode's #C inliers the frame is DEGRADED [1].
    brightness_step: a frame mean differing from the last frame's by more than this ratio
    has the last frame scaled by the ratio before KLT (exposure change) [1].
    max_coast_s: longest a lost VO carries its position on the motion prior [s].
    max_jump_m: a position change beyond this from the prediction is rejected [m].
    min_range_m/max_range_m: valid range finder readings [m].
    velocity_window: positions in the velocity line fit.
    deadline_margin_s: least safety margin kept before the deadline [s]; above it the
    margin is learnt per mode (deadline.OverrunMargin) so that a share late_share [0..1]
    of the frames finish late, in steps of margin_step_fraction of the deadline, and at
    most max_margin_fraction of it [1].
    sigma_floor_m / sigma_vel_floor_mps: lower bounds of the reported std [m], [m/s].
    lost_sigma_m: std reported with a LOST estimate [m].
    cost_model: stage costs [s] (services/vo/deadline.py): the prior of the learnt stage
    costs, and what a modelled compute clock charges.
    """

    quality_level: float = 0.01
    min_eigen: float = 1e-3
    min_distance_px: float = 8.0
    detect_cells_x: int = 4
    detect_cells_y: int = 3
    replenish_fraction: float = 0.9
    acquire_pyramid_levels: int = 3
    acquire_window_px: int = 11
    border_px: int = 8
    klt_max_error: float = 30.0
    ransac_reproj_px: float = 2.0
    gate_px: float = 3.0
    huber_px: float = 1.0
    pixel_sigma_px: float = 0.3
    range_sigma_m: float = 0.01
    attitude_sigma_rad: float = 0.003
    range_scale_gain: float = 0.05
    min_inliers: int = 8
    good_inlier_fraction: float = 0.5
    brightness_step: float = 0.05
    max_coast_s: float = 1.0
    max_jump_m: float = 0.5
    min_range_m: float = 0.1
    max_range_m: float = 20.0
    velocity_window: int = 7
    deadline_margin_s: float = 0.0003
    late_share: float = 0.01
    margin_step_fraction: float = 0.05
    max_margin_fraction: float = 0.3
    sigma_floor_m: float = 0.003
    sigma_vel_floor_mps: float = 0.02
    lost_sigma_m: float = 10.0
    frame_check: FrameCheckConfig = msgspec.field(default_factory=FrameCheckConfig)
    cost_model: CostModel = msgspec.field(default_factory=CostModel)


class VoMode(msgspec.Struct, frozen=True, kw_only=True):
    """One operating mode: knobs, the deadline delta [s] and the profiled error std.

    sigma_m / sigma_vel_mps: per-axis std [m], [m/s] the VO reports as covariance
    (zeros when not profiled yet: the VO's own residual-based figure is used).
    """

    mode_id: int
    knobs: Knobs
    deadline_s: float
    sigma_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_vel_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)


def modes_from_profile(profile: ContractProfile) -> dict[int, VoMode]:
    """The VO modes of a contract profile, by mode id (dominated ones included)."""
    return {
        m.id: VoMode(mode_id=m.id, knobs=m.knobs, deadline_s=m.delta_s,
                     sigma_m=vec3(m.sigma_m), sigma_vel_mps=vec3(m.sigma_vel_mps))
        for m in profile.modes
    }

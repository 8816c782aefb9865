"""Configuration of the UKF state fusion (deploy/fusion.toml), one msgspec Struct.

Every field carries its unit in its name or its doc. Loaded with
``schemas.stack.load_toml_struct(path, FusionConfig)``.
"""
from __future__ import annotations

from typing import Annotated

import msgspec
from msgspec import Meta

Pos = Annotated[float, Meta(gt=0.0)]
NonNeg = Annotated[float, Meta(ge=0.0)]
Prob = Annotated[float, Meta(gt=0.0, lt=1.0)]


class UkfConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Merwe scaled sigma points (filterpy ``MerweScaledSigmaPoints``): alpha spread,
    beta prior knowledge (2 = Gaussian), kappa secondary scaling."""

    alpha: Pos = 0.5
    beta: NonNeg = 2.0
    kappa: float = 0.0


class NoiseConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Process noise and initial uncertainty.

    accel_noise_mps2_rthz: white acceleration noise density [m/s^2/sqrt(Hz)] (IMU noise
    plus what the model misses: attitude error, vibration).
    accel_bias_rw_mps3_rthz: accelerometer bias random walk [m/s^3/sqrt(Hz)].
    init_vel_sigma_mps: initial velocity std when the first VO estimate has none [m/s].
    init_bias_sigma_mps2: initial accelerometer bias std [m/s^2].
    """

    accel_noise_mps2_rthz: Pos = 0.25
    accel_bias_rw_mps3_rthz: Pos = 0.02
    init_vel_sigma_mps: Pos = 0.5
    init_bias_sigma_mps2: Pos = 0.3


class VoConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """VO measurement handling.

    use_vo_covariance: take the VO's own covariance when every variance is below the
    contract's (profile sigma^2) and the honesty monitor has not caught it too small.
    covariance_floor_m: smallest position std accepted from a VO covariance [m].
    fuse_velocity: fuse the VO velocity when the estimate has one.
    gate_prob: chi-square probability above which one VO update is rejected as an outlier.
    reinit_after_rejects: that many consecutive rejected VO estimates re-initialise the
    filter on the newest one (the VO re-localised, or the filter diverged).
    gap_s: VO silence that raises the ``vo_gap`` flag and degrades the quality [s].
    lost_s: VO silence after which the estimate's quality is ``lost`` [s].
    degraded_sigma_scale: contract sigma multiplier for estimates the VO marks degraded.
    """

    use_vo_covariance: bool = True
    covariance_floor_m: Pos = 0.002
    fuse_velocity: bool = True
    gate_prob: Prob = 0.99999
    reinit_after_rejects: Annotated[int, Meta(ge=1)] = 5
    gap_s: Pos = 0.25
    lost_s: Pos = 3.0
    degraded_sigma_scale: Annotated[float, Meta(ge=1.0)] = 2.0


class RangeConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Range-finder height (tilt-compensated over flat ground: -z = range * cos(tilt)).

    sigma_m: range noise std [m]. max_tilt_rad: larger tilt -> reading not used [rad].
    gate_prob: chi-square (1 dof) probability above which a reading is rejected (obstacle).
    min_quality: MAVLink signal quality below which a reading is dropped (-1 = unknown is kept).
    """

    enabled: bool = True
    sigma_m: Pos = 0.01
    max_tilt_rad: Pos = 0.6
    gate_prob: Prob = 0.9999
    min_quality: Annotated[int, Meta(ge=0, le=100)] = 1


class ConsistencyConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """NIS monitor: mean NIS of the last ``window`` VO updates checked against the
    two-sided chi-square ``bound_prob`` interval of a mean of that many samples."""

    window: Annotated[int, Meta(ge=2, le=1000)] = 20
    bound_prob: Prob = 0.99


class LimitsConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Absurd-input rejection: anything beyond these is dropped and counted.

    max_position_m [m], max_velocity_mps [m/s], max_accel_mps2 [m/s^2],
    max_gyro_radps [rad/s], max_range_m [m], imu_max_gap_s: longer IMU silence is
    bridged by holding the last sample and counted [s]. attitude_max_age_s: an IMU
    sample rotated by an older attitude is counted as ``stale_attitude`` [s].
    """

    max_position_m: Pos = 1000.0
    max_velocity_mps: Pos = 50.0
    max_accel_mps2: Pos = 160.0
    max_gyro_radps: Pos = 35.0
    max_range_m: Pos = 100.0
    imu_max_gap_s: Pos = 0.1
    attitude_max_age_s: Pos = 0.1


class FusionConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The whole fusion service.

    profile: contract profile file (its modes' sigma are the VO measurement noise).
    history_s: how far back a delayed or out-of-order measurement is still fused [s].
    control_period_s: period of the ``state/current`` output [s].
    """

    profile: str = "deploy/profiles/paper-odroid-svo.toml"
    history_s: Pos = 1.0
    control_period_s: Pos = 0.02
    ukf: UkfConfig = msgspec.field(default_factory=UkfConfig)
    noise: NoiseConfig = msgspec.field(default_factory=NoiseConfig)
    vo: VoConfig = msgspec.field(default_factory=VoConfig)
    range: RangeConfig = msgspec.field(default_factory=RangeConfig)
    consistency: ConsistencyConfig = msgspec.field(default_factory=ConsistencyConfig)
    limits: LimitsConfig = msgspec.field(default_factory=LimitsConfig)

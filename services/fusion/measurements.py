"""Measurements the filter fuses, built (and validated) from bus messages.

VO estimate (position, and velocity when given): noise from the contract of the mode
that produced it (profile sigma_m / sigma_vel_mps), or the VO's own covariance when
every variance is below the contract's and it has stayed honest (NIS monitor).
Range finder: height above flat ground -p_d = range * cos(tilt), cos(tilt) = R[2, 2]
(the body z axis' down component), noise (sigma cos(tilt))^2.

A builder returns a ``Measurement`` or the reason (a short string) it was rejected.
"""
from __future__ import annotations

import math

import numpy as np

from schemas import RangeSample, VoEstimate
from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST
from schemas.profile import ContractProfile
from services.fusion.config import FusionConfig
from services.fusion.model import RANGE_HEIGHT, VO_POSITION, VO_POSITION_VELOCITY, LinearObservation

KIND_RANK = {"vo": 0, "range": 1}


class Measurement:
    """One measurement at stamp t_ns: z (m,), noise r (m, m), h = obs, chi-square gate.

    key: (t_ns, kind rank) -- a second measurement with the same key is a duplicate; also
    the fusion order of measurements with equal stamps. After fusion: x_post (9,),
    p_post (9, 9), nis_pos (position-block NIS, 3 dof for VO), fused (passed the gate),
    initialiser (it started the filter: no prior, no innovation), seen (fused once).
    """

    __slots__ = ("kind", "t_ns", "z", "r", "obs", "gate", "frame_seq", "mode_id",
                 "own_covariance", "quality", "x_post", "p_post", "nis_pos", "fused", "seen",
                 "initialiser")

    def __init__(self, kind: str, t_ns: int, z: np.ndarray, r: np.ndarray,
                 obs: LinearObservation, gate: float) -> None:
        self.kind, self.t_ns, self.z, self.r, self.obs, self.gate = kind, t_ns, z, r, obs, gate
        self.frame_seq = self.mode_id = self.quality = 0
        self.own_covariance = False
        self.x_post: np.ndarray | None = None
        self.p_post: np.ndarray | None = None
        self.nis_pos = 0.0
        self.fused = False
        self.seen = False
        self.initialiser = False

    @property
    def key(self) -> tuple[int, int]:
        return (self.t_ns, KIND_RANK[self.kind])


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def _vo_own_covariance(msg: VoEstimate, floor_m: float) -> np.ndarray | None:
    """The VO's 6x6 covariance when symmetric positive definite above the floor, else None."""
    if len(msg.covariance) != 36:
        return None
    c = np.array(msg.covariance, dtype=float).reshape(6, 6)
    if not math.isfinite(float(c.sum())) or float(c.diagonal()[:3].min()) < floor_m**2:
        return None
    c_sym = 0.5 * (c + c.T)
    if float(np.abs(c - c_sym).max()) > 1e-9 * float(np.abs(c).max()):
        return None
    try:
        np.linalg.cholesky(c_sym)
    except np.linalg.LinAlgError:
        return None
    return c_sym


def _contract_covariance(profile: ContractProfile, mode_id: int) -> np.ndarray | None:
    """diag(sigma_m^2, sigma_vel_mps^2) of the contract mode, None when the profile lacks it."""
    try:
        mode = profile.mode(mode_id)
    except KeyError:
        return None
    return np.diag(np.square([*mode.sigma_m, *mode.sigma_vel_mps]))


def vo_measurement(msg: VoEstimate, profile: ContractProfile, cfg: FusionConfig,
                   trust_own: bool, gate: float) -> Measurement | str:
    """Measurement from a VO estimate, or why not ("lost", "nonfinite", "absurd", ...)."""
    if msg.quality >= QUALITY_LOST:
        return "vo_lost"
    if not (_finite(msg.position_ned_m) and _finite(msg.velocity_ned_mps)):
        return "nonfinite"
    lim = cfg.limits
    if max(map(abs, msg.position_ned_m)) > lim.max_position_m or (
            msg.has_velocity and max(map(abs, msg.velocity_ned_mps)) > lim.max_velocity_mps):
        return "absurd"
    contract = _contract_covariance(profile, msg.mode_id)
    own = _vo_own_covariance(msg, cfg.vo.covariance_floor_m)
    if contract is None and own is None:
        return "unknown_mode"
    use_own = own is not None and (contract is None or (
        cfg.vo.use_vo_covariance and trust_own and msg.quality < QUALITY_DEGRADED
        and bool(np.all(np.diag(own) <= np.diag(contract)))))
    r = own if use_own else contract
    assert r is not None  # one of the two exists (checked above)
    if msg.quality == QUALITY_DEGRADED and not use_own:
        r = r * cfg.vo.degraded_sigma_scale**2
    with_vel = msg.has_velocity and cfg.vo.fuse_velocity
    obs = VO_POSITION_VELOCITY if with_vel else VO_POSITION
    z = np.array([*msg.position_ned_m, *msg.velocity_ned_mps]) if with_vel else np.array(msg.position_ned_m)
    n = len(z)
    m = Measurement("vo", int(msg.stamp_ns), z, r[:n, :n].copy(), obs, gate)
    m.frame_seq, m.mode_id, m.quality, m.own_covariance = msg.frame_seq, msg.mode_id, msg.quality, use_own
    return m


def range_measurement(msg: RangeSample, rot: np.ndarray, cfg: FusionConfig,
                      gate: float) -> Measurement | str:
    """Tilt-compensated height measurement from a range reading (rot: body -> NED at its stamp)."""
    d = msg.distance_m
    if not math.isfinite(d):
        return "nonfinite"
    if d < msg.min_m or d > msg.max_m or d > cfg.limits.max_range_m:
        return "out_of_range"
    if 0 <= msg.quality < cfg.range.min_quality:
        return "low_quality"
    cos_tilt = float(rot[2, 2])
    if cos_tilt < math.cos(cfg.range.max_tilt_rad):
        return "tilt"
    z = np.array([d * cos_tilt])
    r = np.array([[(cfg.range.sigma_m * cos_tilt) ** 2]])
    return Measurement("range", int(msg.stamp_ns), z, r, RANGE_HEIGHT, gate)

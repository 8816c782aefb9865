"""The truth-injected contract estimator (the report's Sec. XII / appendix: what was
actually flown): ground truth at each frame instant t_s,k, delayed by the contracted
mode's delta and corrupted by an error drawn from that mode's profile, published as the
same VoEstimate the VO produces (source="injected").

Error model: per axis a Gaussian with the mode's sigma truncated at +-epsilon (position:
sigma_m / epsilon_m; velocity: sigma_vel_mps / epsilon_vel_mps), so every delivered
error honours the contract's bound |e|_inf <= epsilon (report eq. (2)).
"""
from __future__ import annotations

import msgspec
import numpy as np

from schemas.frames import vec3
from schemas.messages import GroundTruth, VoEstimate
from schemas.profile import ContractProfile, Mode
from services.vo.contract_switch import ContractSwitch
from services.vo.release_queue import ReleaseQueue


class InjectedConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """frame_period_s: frame instants every T [s] (0: take it from the profile).
    max_pending: estimates waiting for their release time, beyond which the oldest drop."""

    frame_period_s: float = 0.0
    max_pending: int = 64


def truncated_normal(rng: np.random.Generator, sigma: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """One draw per axis of N(0, sigma^2) conditioned on |x| <= bound (rejection, vectorised)."""
    sigma = np.maximum(np.asarray(sigma, float), 1e-12)
    bound = np.asarray(bound, float)
    out = rng.normal(0.0, sigma)
    bad = np.abs(out) > bound
    while np.any(bad):
        out[bad] = rng.normal(0.0, sigma[bad])
        bad = np.abs(out) > bound
    return out


class InjectedEstimator:
    """``on_truth(GroundTruth)`` samples frame instants; ``due(now_ns)`` releases estimates
    whose stamp + delta has passed. ``request_mode`` switches from a frame seq on."""

    def __init__(self, profile: ContractProfile, rng: np.random.Generator,
                 config: InjectedConfig | None = None, initial_mode: int | None = None) -> None:
        self.config = config or InjectedConfig()
        self.profile = profile
        usable = profile.usable_modes() or profile.modes
        self.mode: Mode = profile.mode(initial_mode) if initial_mode is not None else usable[0]
        self.period_ns = int(round((self.config.frame_period_s or profile.frame_period_s) * 1e9))
        self.rng = rng
        self._switch = ContractSwitch(self.mode.id, {m.id for m in profile.modes})
        self._releases = ReleaseQueue(self.config.max_pending)
        self._next_frame_ns: int | None = None
        self.frame_seq = 0

    def request_mode(self, mode_id: int, from_frame_seq: int = 0) -> None:
        self._switch.request(mode_id, from_frame_seq)  # KeyError when unknown

    def on_truth(self, truth: GroundTruth) -> VoEstimate | None:
        """Sample the truth at the next frame instant it reaches; returns the queued estimate."""
        if self._next_frame_ns is None:
            self._next_frame_ns = truth.stamp_ns
        if truth.stamp_ns < self._next_frame_ns:
            return None
        self._next_frame_ns += self.period_ns * max(1, 1 + (truth.stamp_ns - self._next_frame_ns) // self.period_ns)
        self.mode = self.profile.mode(self._switch.mode_for(self.frame_seq))
        est = self._corrupt(truth)
        self.frame_seq += 1
        self._releases.push(truth.stamp_ns + int(round(self.mode.delta_s * 1e9)), est)
        return est

    def _corrupt(self, truth: GroundTruth) -> VoEstimate:
        m = self.mode
        sp, sv = np.asarray(m.sigma_m), np.asarray(m.sigma_vel_mps)
        ep = truncated_normal(self.rng, sp, np.full(3, m.epsilon_m))
        ev = truncated_normal(self.rng, sv, np.full(3, m.epsilon_vel_mps))
        cov = np.diag(np.concatenate((sp, sv)) ** 2).ravel().tolist()
        return VoEstimate(
            stamp_ns=truth.stamp_ns, frame_seq=self.frame_seq,
            position_ned_m=vec3(np.asarray(truth.position_ned_m) + ep),
            velocity_ned_mps=vec3(np.asarray(truth.velocity_ned_mps) + ev),
            covariance=cov, mode_id=m.id, compute_time_s=m.delta_s, deadline_s=m.delta_s,
            deadline_met=True, n_features=m.knobs.n_corners, source="injected")

    def due(self, now_ns: int) -> list[VoEstimate]:
        """Estimates whose release time stamp + delta <= now_ns, oldest first."""
        return self._releases.due(now_ns)

    def next_release_ns(self) -> int | None:
        return self._releases.next_release_ns()

    @property
    def dropped(self) -> int:
        """Estimates dropped because more than max_pending waited for release."""
        return self._releases.dropped

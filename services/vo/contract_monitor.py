"""Online contract monitor: does the running mode keep its (delta, epsilon) in flight?

Per frame of mode m, two checks against the mode's contract:

- delay: the delivered delay (compute time from frame arrival to the estimate, plus the
  time the node took to publish) against delta_m;
- error: the innovation e = |p_vo - p_ref|_inf against epsilon_m, where p_ref is the
  reference's position predicted to the frame, p_ref = p_fused + v_fused (t_k - t_fused)
  (the fused state before this measurement, the innovation of a Kalman update), with the
  reference's own std added to the bound: e <= epsilon_m + k_sigma * sigma_ref.
  A LOST estimate counts as an error break (no estimate is not an estimate within epsilon).

A frame breaks the contract when either check fails. Over the mode's last ``window``
frames, more than ``max_broken_fraction`` broken ones is a violation, and so are
``lost_frames`` LOST estimates in a row (at once: a lost mode gives fusion nothing, and
the bridge's stale-setpoint failsafe fires after a few frames without a fused state) (epsilon is the
profile's p95 at delta, so 5 % of frames outside it is what the contract allows; the
default allows 30 % within a short window). A violated mode is blocked until it is shown good
again: after ``hold_s`` the monitor clears it (a probation), the MPC may choose it again,
and its frames are judged afresh; a repeat violation doubles the hold (up to max_hold_s).

Pure core: no bus. The VO node feeds it and publishes the ContractViolation it returns.
"""
from __future__ import annotations

import collections
import logging
import math

import msgspec
import numpy as np

from schemas.messages import QUALITY_LOST, ContractViolation, StateEstimate, VoEstimate
from schemas.profile import ContractProfile

log = logging.getLogger(__name__)


class MonitorConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """enabled: on by default (the shipped profile's usable modes break their contract on
    1.4-7.1 % of held-out frames, docs/VO.md; in the lockstep VO flight at the profiled
    speeds it reports modes only in the take-off transient, at twice those speeds every
    mode in turn, tests/vo/test_monitor_flight.py). A stack whose profile is not a
    contract turns it off with ``[monitor] enabled = false`` in the VO node's config.
    window: frames of a mode judged together. max_broken_fraction: share of broken
    frames above which the mode is violated [0..1]. min_frames: frames before a verdict.
    k_sigma: the reference's std added to epsilon, in stds [1]. max_reference_age_s: an
    older reference is not used [s]. hold_s / max_hold_s: probation of a blocked mode and
    its cap [s] (doubled at each repeat). lost_frames: consecutive LOST estimates that
    are a violation without waiting for min_frames [1]."""

    enabled: bool = True
    window: int = 10
    max_broken_fraction: float = 0.3
    min_frames: int = 5
    k_sigma: float = 3.0
    max_reference_age_s: float = 0.2
    hold_s: float = 2.0
    max_hold_s: float = 16.0
    lost_frames: int = 2


class _ModeContract(msgspec.Struct, frozen=True):
    delta_s: float
    epsilon_m: float


class ContractMonitor:
    """``on_estimate(est, publish_delay_s, reference) -> ContractViolation | None``;
    ``tick(now_ns)`` clears blocked modes whose hold has passed."""

    def __init__(self, profile: ContractProfile, config: MonitorConfig | None = None) -> None:
        self.config = config or MonitorConfig()
        self.contracts = {m.id: _ModeContract(m.delta_s, m.epsilon_m) for m in profile.modes}
        self._windows: dict[int, collections.deque] = {}
        self._blocked_until_ns: dict[int, int] = {}
        self._hold_s: dict[int, float] = {}
        self._lost_run: dict[int, int] = {}   # consecutive LOST estimates per mode

    @property
    def blocked(self) -> set[int]:
        return set(self._blocked_until_ns)

    def innovation_m(self, est: VoEstimate, reference: StateEstimate | None) -> tuple[float, float]:
        """(|p_vo - p_ref|_inf [m], the reference's largest position std [m]); NaN without one."""
        if reference is None:
            return math.nan, math.nan
        dt = (est.stamp_ns - reference.stamp_ns) * 1e-9
        if abs(dt) > self.config.max_reference_age_s:
            return math.nan, math.nan
        p_ref = np.asarray(reference.position_ned_m) + np.asarray(reference.velocity_ned_mps) * dt
        cov = np.asarray(reference.covariance).reshape(6, 6)
        sigma = float(np.sqrt(np.max(np.diag(cov)[:3])))
        return float(np.max(np.abs(np.asarray(est.position_ned_m) - p_ref))), sigma

    def on_estimate(self, est: VoEstimate, publish_delay_s: float = 0.0,
                    reference: StateEstimate | None = None) -> ContractViolation | None:
        """Judge one estimate of mode est.mode_id; a violation when the mode starts breaking."""
        c, contract = self.config, self.contracts.get(est.mode_id)
        if not c.enabled or contract is None or est.mode_id in self._blocked_until_ns:
            return None
        delay = est.compute_time_s + publish_delay_s
        error, sigma_ref = self.innovation_m(est, reference)
        bound = contract.epsilon_m + c.k_sigma * (sigma_ref if math.isfinite(sigma_ref) else 0.0)
        late = delay > contract.delta_s
        off = est.quality == QUALITY_LOST or (math.isfinite(error) and error > bound)
        window = self._windows.setdefault(est.mode_id, collections.deque(maxlen=c.window))
        window.append((late, off))
        broken = sum(1 for lt, of in window if lt or of) / len(window)
        run = self._lost_run.get(est.mode_id, 0) + 1 if est.quality == QUALITY_LOST else 0
        self._lost_run[est.mode_id] = run
        if run < c.lost_frames and (len(window) < c.min_frames or broken <= c.max_broken_fraction):
            return None
        reason = ("lost" if run >= c.lost_frames
                  else "delay" if sum(lt for lt, _ in window) >= sum(of for _, of in window) else "error")
        self._lost_run[est.mode_id] = 0
        hold = min(self._hold_s.get(est.mode_id, c.hold_s / 2) * 2, c.max_hold_s)
        self._hold_s[est.mode_id] = hold
        self._blocked_until_ns[est.mode_id] = est.stamp_ns + int(round(hold * 1e9))
        window.clear()
        log.warning("mode %d breaks its contract (%s): %.0f %% of its last frames; blocked %.1f s",
                    est.mode_id, reason, 100 * broken, hold)
        return ContractViolation(stamp_ns=est.stamp_ns, mode_id=est.mode_id, violated=True, reason=reason,
                                 frame_seq=est.frame_seq, delay_s=delay, delta_s=contract.delta_s,
                                 error_m=error if math.isfinite(error) else 0.0, epsilon_m=contract.epsilon_m,
                                 broken_fraction=broken)

    def tick(self, now_ns: int) -> list[ContractViolation]:
        """Clear (violated=False) every blocked mode whose hold ended by now_ns: on probation."""
        cleared = [m for m, t in self._blocked_until_ns.items() if now_ns >= t]
        out = []
        for mode_id in cleared:
            del self._blocked_until_ns[mode_id]
            k = self.contracts[mode_id]
            out.append(ContractViolation(stamp_ns=now_ns, mode_id=mode_id, violated=False, reason="cleared",
                                         delta_s=k.delta_s, epsilon_m=k.epsilon_m))
        return out

"""FusionCore: bus messages in, StateEstimates out (no Zenoh; the node and the lockstep
runner both drive it).

- ``on_attitude`` / ``on_imu``: autopilot attitude and IMU; each IMU sample is rotated to
  NED by the attitude at its stamp and drives the propagation (model.py).
- ``on_vo`` / ``on_range``: measurements, fused at their own stamps (delayed_filter.py).
- Each returns the ``kind="frame"`` estimates that became available: the posterior at
  the frame instant t_s,k of every VO estimate fused for the first time (DESIGN.md §1).
- ``current(now_ns)``: the state propagated to now (``kind="current"``).
- ``status(now_ns)``: flags (vo_gap, vo_lost, nis_high, imu_stale, not_initialised)
  and counters of every rejected or dropped input.
Inputs that are NaN/inf, absurd, out of order or duplicated are counted, never raised.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from typing import Literal

import msgspec
import numpy as np

from schemas import AttitudeSample, ImuSample, RangeSample, StateEstimate, VoEstimate
from schemas.frames import quat_to_matrix
from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST, QUALITY_OK
from schemas.profile import ContractProfile
from services.fusion.attitude_history import AttitudeHistory
from services.fusion.chi2 import chi2_ppf
from services.fusion.config import FusionConfig
from services.fusion.consistency import NisMonitor
from services.fusion.delayed_filter import DelayedFilter
from services.fusion.measurements import Measurement, range_measurement, vo_measurement


class FusionStatus(msgspec.Struct, kw_only=True):
    """Snapshot for Health: raised flags, counters, the NIS monitor's window mean and bounds."""

    initialised: bool
    flags: list[str]
    counts: dict[str, int]
    nis_mean: float
    nis_bounds: tuple[float, float]
    vo_age_s: float


class FusionCore:
    """UKF fusion of IMU, attitude, VO and range (see module doc)."""

    def __init__(self, cfg: FusionConfig, profile: ContractProfile) -> None:
        self.cfg = cfg
        self.profile = profile
        self.filter = DelayedFilter(cfg)
        self.attitude = AttitudeHistory()
        self.counts: Counter[str] = Counter()
        self.nis = NisMonitor(3, cfg.consistency.window, cfg.consistency.bound_prob)
        # VO covariance honesty: blocks of 2 windows at 99.9 % (a latching test must not
        # fire by chance over a long flight; a covariance 10x too small fails its first block)
        self.honesty = NisMonitor(3, 2 * cfg.consistency.window, 0.999)
        self.trust_vo_covariance = True
        self.last_vo_ns: int | None = None
        self.last_nis = 0.0
        self._gates = {n: chi2_ppf(cfg.vo.gate_prob, n) for n in (3, 6)}
        self._range_gate = chi2_ppf(cfg.range.gate_prob, 1)
        self._max_gap_ns = int(cfg.limits.imu_max_gap_s * 1e9)
        self._max_att_age_ns = int(cfg.limits.attitude_max_age_s * 1e9)
        self._reinits_seen = 0

    # --- inputs -------------------------------------------------------------------------
    def on_attitude(self, msg: AttitudeSample) -> None:
        q = np.asarray(msg.q_wxyz, dtype=float)
        norm = float(np.linalg.norm(q))
        if not math.isfinite(norm) or abs(norm - 1.0) > 0.1:
            self.counts["attitude_invalid"] += 1
        elif not self.attitude.append(msg.stamp_ns, q / norm):
            self.counts["attitude_out_of_order"] += 1

    def on_imu(self, msg: ImuSample) -> list[StateEstimate]:
        a, w = msg.accel_mps2, msg.gyro_radps   # checked on floats (numpy on 3-vectors costs more)
        lim = self.cfg.limits
        if not (all(map(math.isfinite, a)) and all(map(math.isfinite, w))):
            return self._drop("imu_nonfinite")
        if max(map(abs, a)) > lim.max_accel_mps2 or max(map(abs, w)) > lim.max_gyro_radps:
            return self._drop("imu_absurd")
        last = self.filter.imu.last_ns
        if last is not None and msg.stamp_ns <= last:
            return self._drop("imu_out_of_order")
        if len(self.attitude) == 0:
            return self._drop("imu_no_attitude")
        q, age_ns = self.attitude.at(msg.stamp_ns)
        if age_ns > self._max_att_age_ns:
            self.counts["stale_attitude"] += 1
        if last is not None and msg.stamp_ns - last > self._max_gap_ns:
            self.counts["imu_gap"] += 1
        rot = quat_to_matrix(q)
        return self._frames(self.filter.add_imu(int(msg.stamp_ns), rot @ np.array(a, dtype=float), rot))

    def on_vo(self, msg: VoEstimate) -> list[StateEstimate]:
        return [est for frames in self.on_vo_steps(msg) for est in frames]

    def on_vo_steps(self, msg: VoEstimate) -> Iterator[list[StateEstimate]]:
        """on_vo in steps (DelayedFilter.add_measurement_steps): the frame estimate of this
        estimate as soon as it is fused, the re-fusion of the later measurements when
        resumed. Exhaust it before the next input."""
        m = vo_measurement(msg, self.profile, self.cfg, self.trust_vo_covariance,
                           self._gates[6 if msg.has_velocity and self.cfg.vo.fuse_velocity else 3])
        if isinstance(m, str):
            self._drop("vo_" + m if not m.startswith("vo_") else m)
            return
        for fresh in self.filter.add_measurement_steps(m):
            yield self._frames(fresh)

    def on_range(self, msg: RangeSample) -> list[StateEstimate]:
        if not self.cfg.range.enabled:
            return []
        if len(self.attitude) == 0:
            return self._drop("range_no_attitude")
        q, _ = self.attitude.at(msg.stamp_ns)
        m = range_measurement(msg, quat_to_matrix(q), self.cfg, self._range_gate)
        if isinstance(m, str):
            return self._drop("range_" + m)
        return self._frames(self.filter.add_measurement(m))

    def reset(self) -> None:
        """Re-initialise: forget the state; the next VO estimate starts the filter again."""
        self.filter.reset()

    # --- outputs ------------------------------------------------------------------------
    def current(self, now_ns: int) -> StateEstimate | None:
        """State propagated to now_ns with the IMU (kind="current"); None before init."""
        s = self.filter.state_at(now_ns)
        if s is None:
            return None
        return self._estimate(now_ns, s[1], s[2], "current", self.last_nis, self._quality(now_ns))

    def status(self, now_ns: int) -> FusionStatus:
        flags = []
        age = self._vo_age_s(now_ns)
        if not self.filter.initialised:
            flags.append("not_initialised")
        if age > self.cfg.vo.gap_s:
            flags.append("vo_gap")
        if age > self.cfg.vo.lost_s:
            flags.append("vo_lost")
        if self.nis.too_high:
            flags.append("nis_high")
        last_imu = self.filter.imu.last_ns
        if last_imu is None or now_ns - last_imu > self._max_gap_ns:
            flags.append("imu_stale")
        if not self.trust_vo_covariance:
            flags.append("vo_covariance_dishonest")
        counts = dict(self.counts)
        counts.update(self.filter.counts)
        return FusionStatus(initialised=self.filter.initialised, flags=flags, counts=counts,
                            nis_mean=self.nis.mean, nis_bounds=(self.nis.lower, self.nis.upper),
                            vo_age_s=age)

    # --- internals ----------------------------------------------------------------------
    def _drop(self, reason: str) -> list[StateEstimate]:
        self.counts[reason] += 1
        return []

    def _vo_age_s(self, now_ns: int) -> float:
        return math.inf if self.last_vo_ns is None else max(0.0, (now_ns - self.last_vo_ns) * 1e-9)

    def _quality(self, now_ns: int) -> int:
        age = self._vo_age_s(now_ns)
        if age > self.cfg.vo.lost_s:
            return QUALITY_LOST
        if age > self.cfg.vo.gap_s or self.nis.too_high:
            return QUALITY_DEGRADED
        return QUALITY_OK

    def _frames(self, fresh: list[Measurement]) -> list[StateEstimate]:
        """Monitors fed with first-time VO fusions; one frame estimate per VO estimate with
        a prior (a gated one too: the state at t_s,k from IMU alone, quality degraded)."""
        if self.filter.counts["reinit"] != self._reinits_seen:
            self._reinits_seen = self.filter.counts["reinit"]
            self.nis.clear()  # the filter restarted; the VO honesty record stays
        out = []
        for m in fresh:
            if m.kind != "vo" or m.x_post is None or m.p_post is None:
                continue
            if not m.initialiser:
                self._monitor(m)
            if m.fused:
                self.last_vo_ns = m.t_ns if self.last_vo_ns is None else max(self.last_vo_ns, m.t_ns)
            quality = self._quality(m.t_ns)
            if m.quality or not m.fused:
                quality = max(quality, QUALITY_DEGRADED)
            out.append(self._estimate(m.t_ns, m.x_post, m.p_post, "frame", m.nis_pos, quality,
                                      m.frame_seq, m.mode_id))
        return out

    def _monitor(self, m: Measurement) -> None:
        self.nis.add(m.nis_pos)
        self.last_nis = m.nis_pos
        if m.own_covariance and self.trust_vo_covariance:
            self.honesty.add(m.nis_pos)
            if self.honesty.too_high:
                self.trust_vo_covariance = False
                self.counts["vo_covariance_dishonest"] += 1
            if self.honesty.full:
                self.honesty.clear()

    @staticmethod
    def _estimate(t_ns: int, x: np.ndarray, p: np.ndarray, kind: Literal["frame", "current"], nis: float,
                  quality: int, frame_seq: int = 0, mode_id: int = 0) -> StateEstimate:
        return StateEstimate(
            stamp_ns=int(t_ns), position_ned_m=tuple(x[0:3].tolist()),
            velocity_ned_mps=tuple(x[3:6].tolist()), covariance=p[:6, :6].ravel().tolist(),
            kind=kind, frame_seq=frame_seq, mode_id=mode_id, quality=quality, nis=float(nis))

"""One rigid body's poses -> VoEstimate (the numerical part; no zenoh, no motioncapture).

- Frame: "zup_xnorth" (x north, y west, z up) -> NED: (x, -y, -z); "ned": unchanged.
- Stamp: t_s = t_receive - latency_s (the system's measured exposure-to-receipt delay).
- Velocity: finite difference of consecutive poses through a first-order low pass,
  v_k = v_{k-1} + (dt / (tau + dt)) (dp / dt - v_{k-1}) (backward Euler of tau v' = dp/dt - v);
  the first pose after a start or a gap > max_gap_s has no velocity (has_velocity false).
- A non-finite pose (libmotioncapture reports an occluded body as NaN) or an unchanged
  pose stamp is not an estimate.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from schemas.messages import VoEstimate
from services.mocap.config import MocapConfig


def to_ned(p: Sequence[float], world_frame: str) -> tuple[float, float, float]:
    """A mocap position [m] in NED (module doc)."""
    x, y, z = (float(v) for v in p)
    return (x, -y, -z) if world_frame == "zup_xnorth" else (x, y, z)


def diagonal_covariance(position_sigma_m: float, velocity_sigma_mps: float) -> list[float]:
    """6x6 row-major covariance over [p, v] with those standard deviations."""
    c = [0.0] * 36
    for i in range(3):
        c[7 * i] = position_sigma_m ** 2
        c[7 * (i + 3)] = velocity_sigma_mps ** 2
    return c


class MocapEstimator:
    """``update(position, t_receive_ns)`` -> VoEstimate (source "mocap") or None (module doc)."""

    def __init__(self, cfg: MocapConfig) -> None:
        self.cfg = cfg
        self.latency_ns = int(round(cfg.latency_s * 1e9))
        self.frame_seq = 0
        self.rejected = 0
        self._last: tuple[int, tuple[float, float, float]] | None = None
        self._v = (0.0, 0.0, 0.0)
        self._has_v = False

    def update(self, position: Sequence[float], t_receive_ns: int) -> VoEstimate | None:
        p = to_ned(position, self.cfg.world_frame)
        stamp = t_receive_ns - self.latency_ns
        if not all(math.isfinite(v) for v in p) or (self._last is not None and stamp <= self._last[0]):
            self.rejected += 1
            return None
        self._velocity(p, stamp)
        self._last = (stamp, p)
        self.frame_seq += 1
        return VoEstimate(stamp_ns=stamp, frame_seq=self.frame_seq, position_ned_m=p, velocity_ned_mps=self._v,
                          covariance=diagonal_covariance(self.cfg.position_sigma_m, self.cfg.velocity_sigma_mps),
                          mode_id=0, compute_time_s=0.0, deadline_s=self.cfg.latency_s, deadline_met=True,
                          has_velocity=self._has_v, source="mocap")

    def _velocity(self, p: tuple[float, float, float], stamp: int) -> None:
        if self._last is None or (stamp - self._last[0]) * 1e-9 > self.cfg.max_gap_s:
            self._v, self._has_v = (0.0, 0.0, 0.0), False
            return
        dt = (stamp - self._last[0]) * 1e-9
        raw = [(a - b) / dt for a, b in zip(p, self._last[1], strict=True)]
        if not self._has_v:
            self._v, self._has_v = (raw[0], raw[1], raw[2]), True
            return
        k = dt / (self.cfg.velocity_tau_s + dt)
        self._v = tuple(v + k * (r - v) for v, r in zip(self._v, raw, strict=True))  # type: ignore[assignment]

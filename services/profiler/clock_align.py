"""The offset between two clocks, found by cross-correlating one motion signal seen on
both (an autopilot log against a recording or a video).

The offset o maps the reference clock to the other one: t_other = t_ref + o. Every o
at which the other series covers the whole reference series is tried (step ``step_s``,
then refined to step_s / 20 around the best): the score is the normalised cross-
correlation NCC(o) = sum_c,k a_ck b_ck(o) / sqrt(sum a^2 sum b^2) of the de-meaned
channels, b(o) the other series linearly interpolated at t_ref + o.

Confidence: the peak NCC and its margin over the best NCC at least ``exclusion_s``
away (the runner-up). A peak below ``min_correlation`` (no common motion: a hover, a
wrong log) or a margin below ``min_margin`` (a periodic motion, two flights alike) is
refused: AmbiguousOffset, never a guess.
"""
from __future__ import annotations

import msgspec
import numpy as np
from scipy.spatial.transform import Rotation


class ClockOffset(msgspec.Struct, frozen=True, kw_only=True):
    """offset_s: t_other = t_ref + offset_s [s]; correlation: NCC at it; runner_up:
    the best NCC >= exclusion_s away (-1: no other offset possible) at runner_up_offset_s;
    signal: what was correlated; n_samples: reference samples used."""

    offset_s: float
    correlation: float
    runner_up: float
    runner_up_offset_s: float
    signal: str
    n_samples: int

    def describe(self) -> str:
        return (f"clock offset {self.offset_s:+.3f} s from {self.signal} ({self.n_samples} samples): "
                f"correlation {self.correlation:.3f}, runner-up {self.runner_up:.3f} "
                f"at {self.runner_up_offset_s:+.3f} s")


class AmbiguousOffset(ValueError):
    """No offset could be trusted (the message gives the figures and why)."""


class AlignConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """step_s: coarse search step [s]; search_s: largest |offset| tried [s] (0: any that
    covers); exclusion_s: half-width of the peak left out when finding the runner-up [s];
    min_correlation, min_margin: refusal thresholds of the peak NCC and of its margin."""

    step_s: float = 0.01
    search_s: float = 0.0
    exclusion_s: float = 1.0
    min_correlation: float = 0.7
    min_margin: float = 0.15


def _ncc(a: np.ndarray, other_t: np.ndarray, other_x: np.ndarray, t: np.ndarray) -> float:
    b = np.stack([np.interp(t, other_t, other_x[:, c]) for c in range(other_x.shape[1])], axis=1)
    b = b - b.mean(axis=0)
    den = float(np.sqrt(np.sum(a * a) * np.sum(b * b)))
    return float(np.sum(a * b) / den) if den > 0 else 0.0


def find_offset(ref_t: np.ndarray, ref_x: np.ndarray, other_t: np.ndarray, other_x: np.ndarray,
                signal: str, config: AlignConfig | None = None) -> ClockOffset:
    """The offset (module doc) of the other series (other_t (M,) [s], other_x (M, C))
    against the reference (ref_t (N,) [s], ref_x (N, C)); AmbiguousOffset if untrusted."""
    cfg = config or AlignConfig()
    lo, hi = other_t[0] - ref_t[0], other_t[-1] - ref_t[-1]
    if cfg.search_s > 0:
        lo, hi = max(lo, -cfg.search_s), min(hi, cfg.search_s)
    if hi < lo:
        raise AmbiguousOffset(f"{signal}: the log ({other_t[-1] - other_t[0]:.1f} s) does not cover the "
                              f"recording ({ref_t[-1] - ref_t[0]:.1f} s) at any offset"
                              + (f" within +-{cfg.search_s} s" if cfg.search_s > 0 else ""))
    a = ref_x - ref_x.mean(axis=0)
    coarse = np.arange(lo, hi + 1e-12, cfg.step_s)
    scores = np.array([_ncc(a, other_t, other_x, ref_t + o) for o in coarse])
    k = int(np.argmax(scores))
    fine = np.clip(coarse[k] + np.linspace(-cfg.step_s, cfg.step_s, 41), lo, hi)
    fine_scores = [_ncc(a, other_t, other_x, ref_t + o) for o in fine]
    j = int(np.argmax(fine_scores))
    best, best_o = float(fine_scores[j]), float(fine[j])
    away = np.abs(coarse - best_o) >= cfg.exclusion_s
    r = int(np.argmax(np.where(away, scores, -np.inf))) if away.any() else -1
    result = ClockOffset(offset_s=best_o, correlation=best, runner_up=float(scores[r]) if r >= 0 else -1.0,
                         runner_up_offset_s=float(coarse[r]) if r >= 0 else best_o, signal=signal,
                         n_samples=len(ref_t))
    if best < cfg.min_correlation:
        raise AmbiguousOffset(f"{result.describe()}: the peak is below {cfg.min_correlation} "
                              "(no common motion: a hover, or not the same flight); give the offset by hand")
    if best - result.runner_up < cfg.min_margin:
        raise AmbiguousOffset(f"{result.describe()}: the runner-up is within {cfg.min_margin} of the peak "
                              "(a repeated motion); give the offset by hand or a shorter --search")
    return result


def body_rates(t_s: np.ndarray, rot: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """Body angular rate from consecutive attitudes, omega = log(R_k^T R_k+1) / dt
    [rad/s] (FRD), at the midpoints (N-1,) [s]."""
    dt = np.diff(t_s)
    rel = rot[:-1].inv() * rot[1:]
    return 0.5 * (t_s[:-1] + t_s[1:]), rel.as_rotvec() / dt[:, None]

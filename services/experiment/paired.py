"""Paired statistics of the experiment: every setting flies the same seeds (the same sim
noise and injected errors), so a setting is compared with a reference seed by seed.

- paired_interval: the mean of the per-seed relative differences d_s = J_s / J_ref,s - 1
  with its 95 % Student-t interval, mean +- t_{0.975, n-1} s / sqrt(n) (s: sample std,
  ddof = 1); significant when the interval excludes 0.
- the references: the best fixed mode (the fixed-mode RMPC with the lowest mean J_true),
  and the equal-energy frontier of the fixed modes: per seed, the lower convex hull of
  the fixed modes' (energy, J_true) points (what time-sharing between fixed modes can
  reach), read at the setting's energy (clamped to the hull's energy range).
"""
from __future__ import annotations

import math

import msgspec
import numpy as np
from scipy import stats

from services.experiment.metrics import FlightScore

FIXED = "fixed_rmpc"


class Interval(msgspec.Struct, frozen=True):
    """Mean relative difference [%] with its 95 % t-interval half-width [%] over n seeds."""

    mean_pct: float
    half_pct: float
    n: int

    @property
    def significant(self) -> bool:
        return self.n > 1 and abs(self.mean_pct) > self.half_pct

    def text(self) -> str:
        """'+1.2 ± 0.8 %*' (* = the interval excludes 0)."""
        return f"{self.mean_pct:+.1f} ± {self.half_pct:.1f} %{'*' if self.significant else ''}"


def sample_std(x: list[float]) -> float:
    """Sample std, ddof = 1 (0 for a single value)."""
    return float(np.std(x, ddof=1)) if len(x) > 1 else 0.0


def paired_interval(values: dict[int, float], refs: dict[int, float], level: float = 0.95) -> Interval:
    """Interval of mean_s (values_s / refs_s - 1) over the seeds both have."""
    seeds = sorted(set(values) & set(refs))
    d = np.array([100.0 * (values[s] / refs[s] - 1.0) for s in seeds])
    if d.size == 0:
        return Interval(math.nan, math.nan, 0)
    half = float(stats.t.ppf(0.5 + level / 2, d.size - 1) * sample_std(list(d)) / math.sqrt(d.size)) \
        if d.size > 1 else math.inf
    return Interval(float(d.mean()), half, int(d.size))


def by_seed(scores: list[FlightScore], field: str = "j_true") -> dict[str, dict[int, float]]:
    """label -> seed -> field."""
    out: dict[str, dict[int, float]] = {}
    for s in scores:
        out.setdefault(s.label, {})[s.seed] = getattr(s, field)
    return out


def best_fixed(scores: list[FlightScore]) -> str:
    """Label of the fixed-mode RMPC with the lowest mean J_true ('' if none flew)."""
    j = by_seed([s for s in scores if s.label.startswith(FIXED)])
    return min(j, key=lambda k: np.mean(list(j[k].values()))) if j else ""


def lower_hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Lower convex hull of (energy, J) points, by increasing energy (monotone chain)."""
    hull: list[tuple[float, float]] = []
    for p in sorted(points):
        while len(hull) >= 2 and ((hull[-1][0] - hull[-2][0]) * (p[1] - hull[-2][1])
                                  - (hull[-1][1] - hull[-2][1]) * (p[0] - hull[-2][0])) <= 0:
            hull.pop()
        hull.append(p)
    return hull


def frontier_refs(scores: list[FlightScore], label: str) -> dict[int, float]:
    """Per seed, the fixed modes' equal-energy frontier at `label`'s energy of that seed."""
    fixed = [s for s in scores if s.label.startswith(FIXED)]
    out = {}
    for s in scores:
        if s.label != label:
            continue
        hull = lower_hull([(f.energy_j, f.j_true) for f in fixed if f.seed == s.seed])
        if hull:
            e, j = zip(*hull, strict=True)
            out[s.seed] = float(np.interp(s.energy_j, e, j))
    return out


def comparisons(scores: list[FlightScore]) -> dict[str, tuple[Interval, Interval]]:
    """label -> (vs the best fixed mode, vs the equal-energy frontier), one trajectory's scores."""
    j = by_seed(scores)
    best = best_fixed(scores)
    if not best:
        return {}
    return {label: (paired_interval(j[label], j[best]), paired_interval(j[label], frontier_refs(scores, label)))
            for label in j}

"""Innovation consistency monitor: windowed mean NIS against chi-square bounds.

For a consistent filter the NIS y' S^-1 y of a dof-dimensional update is chi-square with
dof degrees of freedom, so the sum of N independent ones is chi-square(N dof). The mean
of the last N lies in [chi2.ppf(a/2, N dof) / N, chi2.ppf(1 - a/2, N dof) / N] with
probability 1 - a (Bar-Shalom, Li, Kirubarajan, "Estimation with Applications to Tracking
and Navigation", sec. 5.4.2). Above the upper bound the filter is over-confident or the
measurement is wrong (e.g. VO lost track); below the lower one it is too cautious.
"""
from __future__ import annotations

from collections import deque

from services.fusion.chi2 import chi2_ppf


class NisMonitor:
    """Mean of the last ``window`` NIS values of dimension ``dof``, checked at ``prob``."""

    def __init__(self, dof: int, window: int, prob: float) -> None:
        self.dof = dof
        self.window = window
        tail = (1.0 - prob) / 2.0
        self.lower = chi2_ppf(tail, dof * window) / window
        self.upper = chi2_ppf(1.0 - tail, dof * window) / window
        self._values: deque[float] = deque(maxlen=window)

    def add(self, nis: float) -> None:
        self._values.append(float(nis))

    def clear(self) -> None:
        self._values.clear()

    @property
    def full(self) -> bool:
        return len(self._values) == self.window

    @property
    def mean(self) -> float:
        return sum(self._values) / len(self._values) if self._values else 0.0

    @property
    def too_high(self) -> bool:
        """Over-confident / inconsistent measurements (needs a full window)."""
        return self.full and self.mean > self.upper

    @property
    def too_low(self) -> bool:
        """Over-cautious filter (needs a full window)."""
        return self.full and self.mean < self.lower

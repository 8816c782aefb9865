"""Short history of IMU samples rotated to NED, for propagation between any two instants.

Sample i (stamp t_i) holds over (t_{i-1}, t_i]; the first sample also holds before its
stamp and the last one after it (zero-order hold), so ``preintegrate(t_a, t_b)`` covers
any interval. Samples must arrive in stamp order (the caller drops the others).
"""
from __future__ import annotations

import numpy as np

from services.fusion.model import Preintegrated, preintegrate

_NS = 1e-9


class ImuHistory:
    """Ring of (t_ns, R f, R) in growing arrays, compacted when full.

    capacity: samples kept at most (oldest dropped first).
    """

    def __init__(self, capacity: int = 4096) -> None:
        self._cap = int(capacity)
        self._t = np.zeros(2 * self._cap, dtype=np.int64)
        self._rf = np.zeros((2 * self._cap, 3))
        self._rot = np.zeros((2 * self._cap, 3, 3))
        self._lo = 0
        self._hi = 0

    def __len__(self) -> int:
        return self._hi - self._lo

    @property
    def last_ns(self) -> int | None:
        return int(self._t[self._hi - 1]) if self._hi > self._lo else None

    @property
    def first_ns(self) -> int | None:
        return int(self._t[self._lo]) if self._hi > self._lo else None

    def clear(self) -> None:
        self._lo = self._hi = 0

    def append(self, t_ns: int, rf: np.ndarray, rot: np.ndarray) -> None:
        """Add a sample newer than the last one (caller checks the order)."""
        if self._hi == len(self._t):
            keep = min(len(self), self._cap - 1)
            src = slice(self._hi - keep, self._hi)
            self._t[:keep], self._rf[:keep], self._rot[:keep] = self._t[src], self._rf[src], self._rot[src]
            self._lo, self._hi = 0, keep
        elif len(self) >= self._cap:
            self._lo += 1
        self._t[self._hi], self._rf[self._hi], self._rot[self._hi] = t_ns, rf, rot
        self._hi += 1

    def prune_before(self, t_ns: int) -> None:
        """Drop samples no longer needed to propagate from t_ns on (keeps the one holding at t_ns)."""
        t, lo, hi = self._t, self._lo, self._hi
        for _ in range(4):                        # usually one sample per call: no searchsorted
            if lo + 1 >= hi or t[lo + 1] >= t_ns:
                self._lo = lo
                return
            lo += 1
        k = int(np.searchsorted(t[lo:hi], t_ns, side="left"))
        self._lo = lo + max(0, k - 1)

    def preintegrate(self, t_a_ns: int, t_b_ns: int) -> Preintegrated:
        """IMU motion over [t_a, t_b] (model.preintegrate); needs at least one sample."""
        t = self._t[self._lo:self._hi]
        if len(t) == 0:
            raise ValueError("no IMU sample to propagate with")
        first = int(np.searchsorted(t, t_a_ns, side="right"))
        last = min(int(np.searchsorted(t, t_b_ns, side="left")), len(t) - 1)
        first = min(first, last)
        sel = slice(self._lo + first, self._lo + last + 1)
        dt_s = (t_b_ns - t_a_ns) * _NS
        bounds = np.empty(last - first + 2)  # sample j overlaps [bounds[j], bounds[j+1]]
        bounds[0] = 0.0
        bounds[1:-1] = (t[first:last] - t_a_ns) * _NS
        bounds[-1] = dt_s
        return preintegrate(bounds[:-1], bounds[1:], self._rf[sel], self._rot[sel], dt_s, dt_s)

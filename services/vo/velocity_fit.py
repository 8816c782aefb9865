"""Velocity from the last few VO positions: least-squares fit p(t) = a + v t + c t^2 / 2
(t = 0 at the newest frame), so the velocity is read at the newest frame, not lagging
by half the window as a straight-line slope would. Fewer than 4 samples: the line fit.
"""
from __future__ import annotations

from collections import deque

import numpy as np


class VelocityFit:
    """Keeps the last ``window`` (stamp_ns, position (3,)) pairs; ``velocity()`` -> (3,) or None."""

    def __init__(self, window: int = 5) -> None:
        self.window = max(int(window), 2)
        self._t: deque[int] = deque(maxlen=self.window)
        self._p: deque[np.ndarray] = deque(maxlen=self.window)

    def reset(self) -> None:
        self._t.clear()
        self._p.clear()

    def add(self, stamp_ns: int, position: np.ndarray) -> None:
        if self._t and stamp_ns <= self._t[-1]:
            return  # out of order or repeated: ignored
        self._t.append(stamp_ns)
        self._p.append(np.asarray(position, dtype=float))

    def velocity(self) -> np.ndarray | None:
        """Velocity (3,) [m/s] at the newest sample, or None (< 2 samples)."""
        if len(self._t) < 2:
            return None
        t = (np.asarray(self._t, dtype=float) - self._t[-1]) * 1e-9
        p = np.asarray(self._p)
        order = 2 if len(t) >= 4 else 1
        A = np.vander(t, order + 1, increasing=True)  # columns 1, t, t^2
        coef, *_ = np.linalg.lstsq(A, p, rcond=None)
        return coef[1]

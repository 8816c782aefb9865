"""Recent autopilot attitudes, looked up at an IMU or range-finder stamp.

Between two samples the quaternion is interpolated linearly and renormalised (nlerp:
within a few ms of rotation it equals slerp to well below the attitude's own error);
before the first or after the last sample the nearest one is held.
"""
from __future__ import annotations

import bisect
from collections import deque

import numpy as np


class AttitudeHistory:
    """Up to ``capacity`` (t_ns, q_wxyz) in stamp order; older-than-last samples are refused."""

    def __init__(self, capacity: int = 512) -> None:
        self._t: deque[int] = deque(maxlen=capacity)
        self._q: deque[np.ndarray] = deque(maxlen=capacity)

    def __len__(self) -> int:
        return len(self._t)

    @property
    def last_ns(self) -> int | None:
        return self._t[-1] if self._t else None

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()

    def append(self, t_ns: int, q_wxyz: np.ndarray) -> bool:
        """Add a unit quaternion; False (not stored) when not newer than the last one."""
        if self._t and t_ns <= self._t[-1]:
            return False
        self._t.append(int(t_ns))
        self._q.append(np.asarray(q_wxyz, dtype=float))
        return True

    def at(self, t_ns: int) -> tuple[np.ndarray, int]:
        """(q_wxyz at t_ns, age of the nearest sample [ns]); needs one sample."""
        if not self._t:
            raise LookupError("no attitude sample")
        i = bisect.bisect_left(self._t, t_ns)
        if i == 0:
            return self._q[0], self._t[0] - t_ns
        if i == len(self._t):
            return self._q[-1], t_ns - self._t[-1]
        t0, t1 = self._t[i - 1], self._t[i]
        q0, q1 = self._q[i - 1], self._q[i]
        if float(q0 @ q1) < 0.0:
            q1 = -q1
        u = (t_ns - t0) / (t1 - t0)
        q = (1.0 - u) * q0 + u * q1
        return q / np.linalg.norm(q), min(t_ns - t0, t1 - t_ns)

"""Autopilot time -> stack time (core): stack_ns = autopilot_ns + offset_ns.

Two estimators, both minimum filters over a sliding window (so they follow slow drift and
forget a reboot within the window):

- TIMESYNC (preferred when the autopilot answers): we send (tc1 = 0, ts1 = our t0); it
  answers (tc1 = its time, ts1 = t0), received at t1. offset = (t0 + t1) / 2 - tc1, exact
  when the link is symmetric; the answer with the smallest round trip t1 - t0 in the
  window is kept.
- One-way (always): each stamped message gives arrival - time_usec = offset + latency with
  latency >= 0, so the window's minimum is the offset plus the smallest latency seen
  (microseconds on loopback, the transmission time on a serial link).

A remote time that jumps back by more than a second (autopilot reboot) resets both.
Stamps are never put after the arrival instant.
"""
from __future__ import annotations

import collections

REBOOT_JUMP_NS = 1_000_000_000


class _WindowMin:
    """Sliding-window minimum of (key, value) samples over time (monotonic deque)."""

    def __init__(self, window_ns: int) -> None:
        self.window_ns = window_ns
        self._q: collections.deque[tuple[int, int, int]] = collections.deque()  # (t, key, value)

    def add(self, t_ns: int, key: int, value: int) -> None:
        while self._q and self._q[-1][1] >= key:
            self._q.pop()
        self._q.append((t_ns, key, value))
        while self._q and self._q[0][0] < t_ns - self.window_ns:
            self._q.popleft()

    def best(self) -> int | None:
        return self._q[0][2] if self._q else None

    def clear(self) -> None:
        self._q.clear()


class ClockOffset:
    """See the module doc. Times in ns; ``offset_ns()`` is None until a first sample."""

    def __init__(self, window_s: float = 10.0) -> None:
        w = int(window_s * 1e9)
        self._oneway = _WindowMin(w)
        self._timesync = _WindowMin(w)
        self._last_remote: int | None = None
        self.resets = 0
        self.source = "none"

    def _check_reboot(self, remote_ns: int) -> None:
        if self._last_remote is not None and remote_ns < self._last_remote - REBOOT_JUMP_NS:
            self._oneway.clear()
            self._timesync.clear()
            self.resets += 1
        self._last_remote = remote_ns

    def one_way(self, remote_ns: int, arrival_ns: int) -> None:
        self._check_reboot(remote_ns)
        d = arrival_ns - remote_ns
        self._oneway.add(arrival_ns, d, d)

    def timesync(self, remote_ns: int, sent_ns: int, received_ns: int) -> None:
        """An answer to our TIMESYNC request sent at ``sent_ns``, received at ``received_ns``."""
        if received_ns < sent_ns:
            return
        self._check_reboot(remote_ns)
        self._timesync.add(received_ns, received_ns - sent_ns, (sent_ns + received_ns) // 2 - remote_ns)

    def offset_ns(self) -> int | None:
        ts = self._timesync.best()
        if ts is not None:
            self.source = "timesync"
            return ts
        ow = self._oneway.best()
        self.source = "one_way" if ow is not None else "none"
        return ow

    def to_stack(self, remote_ns: int, arrival_ns: int) -> int:
        """Stack time of an autopilot stamp (arrival time when no estimate yet)."""
        off = self.offset_ns()
        if off is None:
            return arrival_ns
        return min(remote_ns + off, arrival_ns)

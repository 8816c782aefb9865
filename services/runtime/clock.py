"""The stack clock (DESIGN.md §2): every service reads time only through a Clock.

- ``WallClock``: monotonic wall time (real-time runs).
- ``SteppedClock``: time that moves only when ``advance_to``/``step`` is called, by the
  in-process lockstep runner or by the node runtime from ``cf/<vehicle>/clock`` ticks.

Both give integer nanoseconds and a ``sleep_until`` that waits on the same time base,
so the same core and node code runs in both.
"""
from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until(self, t_ns: int, stop: threading.Event | None = None) -> bool:
        """Wait until now_ns() >= t_ns; False if ``stop`` was set first."""
        ...


class WallClock:
    """Monotonic wall time in ns (``time.monotonic_ns``)."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, t_ns: int, stop: threading.Event | None = None) -> bool:
        while True:
            dt = (t_ns - time.monotonic_ns()) / 1e9
            if dt <= 0:
                return True
            if stop is not None:
                if stop.wait(min(dt, 0.1)):
                    return False
            else:
                time.sleep(min(dt, 0.1))


class SteppedClock:
    """Simulated time: advanced explicitly, never backwards. Thread-safe."""

    def __init__(self, start_ns: int = 0) -> None:
        self._now = int(start_ns)
        self._cond = threading.Condition()

    def now_ns(self) -> int:
        return self._now

    def advance_to(self, t_ns: int) -> None:
        """Move time forward to t_ns (ignored when t_ns is not later: never backwards)."""
        with self._cond:
            if t_ns > self._now:
                self._now = int(t_ns)
                self._cond.notify_all()

    def step(self, dt_ns: int) -> int:
        self.advance_to(self._now + int(dt_ns))
        return self._now

    def sleep_until(self, t_ns: int, stop: threading.Event | None = None) -> bool:
        with self._cond:
            while self._now < t_ns:
                if stop is not None and stop.is_set():
                    return False
                self._cond.wait(0.05)
        return True

"""Traffic counters per topic, read by the health reporter (no zenoh here)."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Literal

from schemas.messages import TopicStats

#: a time source in seconds (time.monotonic in a process, the stack clock in lockstep)
TimeSource = Callable[[], float]
Direction = Literal["in", "out"]


class TopicCounter:
    """Counts of one topic in one direction. Increments are GIL-atomic enough for
    statistics; ``snapshot`` computes the rate since the previous snapshot."""

    __slots__ = ("key", "direction", "count", "drops", "decode_errors", "_last_count", "_last_t", "_time_s")

    def __init__(self, key: str, direction: Direction, time_s: TimeSource = time.monotonic) -> None:
        self.key = key
        self.direction = direction
        self.count = 0
        self.drops = 0
        self.decode_errors = 0
        self._last_count = 0
        self._time_s = time_s
        self._last_t = time_s()

    def snapshot(self) -> TopicStats:
        now = self._time_s()
        dt = max(now - self._last_t, 1e-9)
        rate = (self.count - self._last_count) / dt
        self._last_count, self._last_t = self.count, now
        return TopicStats(key=self.key, direction=self.direction, count=self.count,
                          rate_hz=round(rate, 2), drops=self.drops, decode_errors=self.decode_errors)


class Stats:
    """All counters of one node; rates are per second of ``time_s``."""

    def __init__(self, time_s: TimeSource = time.monotonic) -> None:
        self._lock = threading.Lock()
        self._time_s = time_s
        self.counters: list[TopicCounter] = []

    def counter(self, key: str, direction: Direction) -> TopicCounter:
        with self._lock:
            for c in self.counters:
                if c.key == key and c.direction == direction:
                    return c
            c = TopicCounter(key, direction, self._time_s)
            self.counters.append(c)
            return c

    def snapshot(self) -> list[TopicStats]:
        with self._lock:
            return [c.snapshot() for c in self.counters]

    @property
    def decode_errors(self) -> int:
        return sum(c.decode_errors for c in self.counters)

    @property
    def drops(self) -> int:
        return sum(c.drops for c in self.counters)

"""A rate limit that keeps its average (core): an event passes when its time reaches the
next due instant, and the due instant then advances by one period from the previous due
instant, not from the event, so inputs at 100 Hz through a 30 Hz gate come out at 30 Hz on
average (gaps of 30 and 40 ms), never below. After a gap longer than a period it restarts
from the event."""
from __future__ import annotations


class RateGate:
    """``passes(t_ns)``: True at most ``rate_hz`` times per second on average."""

    def __init__(self, rate_hz: float) -> None:
        self.period_ns = int(1e9 / rate_hz)
        self._due_ns: int | None = None

    def passes(self, t_ns: int) -> bool:
        if self._due_ns is not None and t_ns < self._due_ns:
            return False
        due = (self._due_ns if self._due_ns is not None else t_ns) + self.period_ns
        self._due_ns = due if due > t_ns else t_ns + self.period_ns
        return True

"""Logical execution time (DESIGN.md §1): each setpoint takes effect exactly at its
``apply_at_ns`` = t_s,k + delta_k + L, never earlier (core, time passed in).

``offer(value, apply_at_ns, now_ns)`` queues a setpoint; ``pop_due(now_ns)`` applies every
queued one whose instant has come (the node calls it when the stack clock reaches
``next_due_ns()``; with several due at once the newest wins, the others are counted as
superseded). A setpoint offered after its instant is applied at once and counted in
``late`` (a contract violation). One whose instant is before that of the setpoint
already in force is dropped and counted in ``out_of_order``: the plant never goes back to
an older input. ``current`` is what the bridge streams between MPC outputs.
"""
from __future__ import annotations

import heapq
import itertools
from typing import Any

import msgspec


class Applied(msgspec.Struct, kw_only=True):
    """A setpoint in force. applied_ns - apply_at_ns is the LET timing error [ns]
    (>= 0; for a late one it is how late it arrived)."""

    value: Any
    apply_at_ns: int
    received_ns: int
    applied_ns: int
    late: bool = False


class LetScheduler:
    """Queue of (apply_at_ns, value); bounded to ``maxlen`` (oldest dropped, counted)."""

    def __init__(self, maxlen: int = 64) -> None:
        self.maxlen = maxlen
        self._heap: list[tuple[int, int, int, Any]] = []   # (apply_at, n, received, value)
        self._n = itertools.count()
        self.current: Applied | None = None
        self.late = 0
        self.superseded = 0
        self.out_of_order = 0
        self.overflow = 0
        self.applied = 0

    def offer(self, value: Any, apply_at_ns: int, now_ns: int) -> Applied | None:
        """Queue ``value`` for ``apply_at_ns``. Returns the Applied record when it took
        effect at once (late: its instant is past), else None (queued or dropped)."""
        apply_at_ns = int(apply_at_ns)
        if self.current is not None and apply_at_ns < self.current.apply_at_ns:
            self.out_of_order += 1
            return None
        if apply_at_ns < now_ns:
            self.late += 1
            return self._make_current(value, apply_at_ns, now_ns, now_ns, late=True)
        if len(self._heap) >= self.maxlen:
            heapq.heappop(self._heap)
            self.overflow += 1
        heapq.heappush(self._heap, (apply_at_ns, next(self._n), now_ns, value))
        if apply_at_ns == now_ns:
            return self.pop_due(now_ns)
        return None

    def next_due_ns(self) -> int | None:
        """Instant of the earliest queued setpoint (None when the queue is empty)."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now_ns: int) -> Applied | None:
        """Apply every setpoint due at ``now_ns``; the Applied record of the newest, or None."""
        due = None
        while self._heap and self._heap[0][0] <= now_ns:
            if due is not None:
                self.superseded += 1
            due = heapq.heappop(self._heap)
        if due is None:
            return None
        apply_at, _, received, value = due
        return self._make_current(value, apply_at, received, now_ns, late=False)

    def _make_current(self, value: Any, apply_at_ns: int, received_ns: int, now_ns: int,
                      late: bool) -> Applied:
        self.current = Applied(value=value, apply_at_ns=apply_at_ns, received_ns=received_ns,
                               applied_ns=now_ns, late=late)
        self.applied += 1
        return self.current

    def pending(self) -> int:
        return len(self._heap)

    def clear(self) -> None:
        """Drop every queued setpoint (the one in force stays)."""
        self._heap.clear()

    def reset(self) -> None:
        """Drop every queued setpoint and the one in force (recovery from a failsafe: an old
        setpoint is never streamed again, and the next one may have any instant)."""
        self._heap.clear()
        self.current = None

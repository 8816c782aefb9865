"""The lockstep executor: every node of an in-process stack served on ONE thread, in a
fixed order, on a SteppedClock (DESIGN.md §2, the lockstep transport).

The order is the whole contract: at the current stack time the executor serves every
queued input in global FIFO order (a message put while serving is queued behind the
others), then the timers due now in (due time, registration order), draining the
inputs again after each timer; then the clock jumps to the next due timer. Nothing
here reads the wall clock, so the same stack run twice does exactly the same work.

Inputs are bounded per queue (``maxlen``; 1 = newest wins): a full queue drops its
oldest pending item and calls ``on_drop``, as the process inbox does. Pushes are meant
for the executor's own thread (the stack is single-threaded); they never block.
"""
from __future__ import annotations

import collections
import heapq
import itertools
from collections.abc import Callable
from typing import Any

from services.runtime.clock import SteppedClock

ErrorHandler = Callable[[Callable, BaseException], None]


def _raise(fn: Callable, exc: BaseException) -> None:
    raise exc


def _ignore(item: Any) -> None:
    """The callback of a closed queue: its pending items are discarded."""


class InputQueue:
    """One bounded input queue (a subscription or a node's ``input_queue``)."""

    __slots__ = ("callback", "maxlen", "pending", "on_drop", "on_error", "_fifo")

    def __init__(self, fifo: collections.deque, callback: Callable[[Any], object], maxlen: int,
                 on_drop: Callable[[], None] | None, on_error: ErrorHandler) -> None:
        if maxlen < 1:
            raise ValueError(f"queue length must be >= 1, got {maxlen}")
        self.callback, self.maxlen, self.on_drop, self.on_error = callback, maxlen, on_drop, on_error
        self.pending: collections.deque = collections.deque()
        self._fifo = fifo

    def push(self, item: Any) -> None:
        """Queue ``item`` behind everything already queued (never blocks)."""
        pending = self.pending
        if len(pending) >= self.maxlen:
            pending.popleft()[0] = None  # the global FIFO skips it
            if self.on_drop is not None:
                self.on_drop()
        entry = [self, item]
        pending.append(entry)
        self._fifo.append(entry)

    def close(self) -> None:
        self.callback = _ignore


class Timer:
    """A periodic (``period_ns`` > 0) or one-shot timer; ``cancel`` stops it."""

    __slots__ = ("period_ns", "fn", "order", "on_error", "cancelled")

    def __init__(self, period_ns: int, fn: Callable[[int], object], order: int, on_error: ErrorHandler) -> None:
        self.period_ns, self.fn, self.order, self.on_error = period_ns, fn, order, on_error
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True


class LockstepExecutor:
    """Deterministic discrete-event executor on a SteppedClock (see the module doc)."""

    def __init__(self, clock: SteppedClock | None = None, metered: bool = False) -> None:
        self.clock = clock or SteppedClock()
        self.metered = metered   # nodes' drivers time their callbacks (lockstep_driver.py)
        self._fifo: collections.deque = collections.deque()
        self._timers: list[tuple[int, int, Timer]] = []   # heap of (due_ns, order, timer)
        self._order = itertools.count()
        self.served_inputs = 0
        self.fired_timers = 0

    def now_ns(self) -> int:
        return self.clock.now_ns()

    # ---- registration -------------------------------------------------------------------
    def queue(self, callback: Callable[[Any], object], maxlen: int = 64, on_drop: Callable[[], None] | None = None,
              on_error: ErrorHandler = _raise) -> InputQueue:
        """A bounded input queue; ``queue.push(item)`` delivers ``callback(item)`` in FIFO order."""
        return InputQueue(self._fifo, callback, maxlen, on_drop, on_error)

    def every(self, period_ns: int, fn: Callable[[int], object], on_error: ErrorHandler = _raise) -> Timer:
        """``fn(now_ns)`` at now + period, now + 2 period, ... (exactly: the executor never lags)."""
        if period_ns <= 0:
            raise ValueError(f"timer period must be > 0 ns, got {period_ns}")
        timer = Timer(period_ns, fn, next(self._order), on_error)
        heapq.heappush(self._timers, (self.clock.now_ns() + period_ns, timer.order, timer))
        return timer

    def at(self, t_ns: int, fn: Callable[[int], object], on_error: ErrorHandler = _raise) -> Timer:
        """``fn(now_ns)`` once at ``t_ns`` (at the current time, after the queued inputs, if past)."""
        timer = Timer(0, fn, next(self._order), on_error)
        heapq.heappush(self._timers, (max(int(t_ns), self.clock.now_ns()), timer.order, timer))
        return timer

    # ---- running ------------------------------------------------------------------------
    def run_until(self, t_ns: int, stop: Callable[[], bool] | None = None) -> bool:
        """Serve every event up to and including ``t_ns``; the clock ends at ``t_ns``.

        With ``stop``, it is checked after every event; when it returns True the run ends
        there (the clock stays at that event's time) and run_until returns True.
        """
        timers, clock = self._timers, self.clock
        while True:
            if self._drain(stop):
                return True
            if timers and timers[0][0] <= t_ns:
                due = timers[0][0]
                if due > clock.now_ns():
                    clock.advance_to(due)
                self._fire(heapq.heappop(timers))
                if stop is not None and stop():
                    return True
                continue
            clock.advance_to(t_ns)
            return False

    def run_for(self, seconds: float, stop: Callable[[], bool] | None = None) -> bool:
        return self.run_until(self.clock.now_ns() + int(round(seconds * 1e9)), stop)

    def pending(self) -> int:
        """Inputs queued and not yet served (dropped ones excluded)."""
        return sum(1 for entry in self._fifo if entry[0] is not None)

    def _drain(self, stop: Callable[[], bool] | None) -> bool:
        fifo = self._fifo
        while fifo:
            entry = fifo.popleft()
            q = entry[0]
            if q is None:
                continue
            q.pending.popleft()
            self.served_inputs += 1
            try:
                q.callback(entry[1])
            except Exception as e:
                q.on_error(q.callback, e)
            if stop is not None and stop():
                return True
        return False

    def _fire(self, item: tuple[int, int, Timer]) -> None:
        due, order, timer = item
        if timer.cancelled:
            return
        if timer.period_ns:
            heapq.heappush(self._timers, (due + timer.period_ns, order, timer))
        self.fired_timers += 1
        try:
            timer.fn(due)
        except Exception as e:
            timer.on_error(timer.fn, e)

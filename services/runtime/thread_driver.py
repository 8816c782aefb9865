"""The process driver of a Node: one worker thread serves every input and timer in
arrival order (DESIGN.md §3), so the core a node wraps needs no locks.

Inputs (subscriptions, ``input_queue`` pushes from other threads) go through the Inbox;
timers are checked between inputs and the worker sleeps until the next one is due, at
most 0.1 s at a time, so a stop request is seen within that. Health is published from
its own thread so that a stalled worker still shows (``worker_stalled``).

The worker's timed waits are the stack's precise instants (a setpoint's apply_at in the
bridge, an estimate's release in the estimator), so on Linux it runs with a timer slack of
WORKER_TIMER_SLACK_NS instead of the default 50 us, by which the kernel may defer a timed
wake-up to coalesce it with others (tests/bench/bench_timer_slack.py measures a timed wait's
lateness with either; BENCHMARKS.md "End to end"). The cost is a timer interrupt of its own
per wait, at the node's few hundred waits a second.
"""
from __future__ import annotations

import ctypes
import functools
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from services.runtime.clock import Clock, SteppedClock
from services.runtime.executor import ErrorHandler
from services.runtime.health import HealthState
from services.runtime.inbox import Inbox

#: the longest the worker waits for an input before looking at its timers and stop flag [s]
MAX_WAIT_S = 0.1
#: the worker thread's timer slack (Linux prctl PR_SET_TIMERSLACK; the default is 50 us) [ns]
WORKER_TIMER_SLACK_NS = 1_000
_PR_SET_TIMERSLACK = 29


def set_timer_slack(slack_ns: int) -> bool:
    """The calling thread's timer slack (Linux); False where it cannot be set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class _Timer:
    __slots__ = ("period_ns", "next_ns", "fn", "overruns")

    def __init__(self, period_ns: int, next_ns: int, fn: Callable[[int], object]) -> None:
        self.period_ns, self.next_ns, self.fn, self.overruns = period_ns, next_ns, fn, 0


def _no_drop() -> None:
    """Drops of an input queue nobody counts."""


class ThreadDriver:
    """Inputs and timers of one node, served by ``serve`` on the calling (worker) thread."""

    lockstep = False

    def __init__(self, clock: Clock, on_error: ErrorHandler, health: HealthState,
                 stop_event: threading.Event) -> None:
        self.clock, self.on_error, self.health, self.stop_event = clock, on_error, health, stop_event
        self.inbox = Inbox()
        self._timers: list[_Timer] = []

    # ---- registration (from setup and from the worker) ----------------------------------
    def queue(self, callback: Callable[[Any], object], maxlen: int,
              on_drop: Callable[[], None] | None) -> Callable[[Any], object]:
        """A thread-safe, never-blocking push into a bounded queue served on the worker."""
        slot = self.inbox.slot(callback, maxlen, on_drop or _no_drop)
        return functools.partial(self.inbox.push, slot)

    def every(self, period_ns: int, fn: Callable[[int], object]) -> None:
        self._timers.append(_Timer(period_ns, self.clock.now_ns() + period_ns, fn))

    def at(self, t_ns: int, fn: Callable[[int], object]) -> None:
        self._timers.append(_Timer(0, int(t_ns), fn))

    def start_health(self, period_s: float, publish: Callable[[], None]) -> None:
        def loop() -> None:
            while not self.stop_event.wait(period_s):
                publish()

        threading.Thread(target=loop, name=f"{self.health.service}-health", daemon=True).start()

    def wake(self) -> None:
        self.inbox.wake()

    # ---- the worker loop -----------------------------------------------------------------
    def serve(self) -> None:
        """Serve inputs and timers until the stop event is set."""
        stepped = isinstance(self.clock, SteppedClock)
        if not stepped:   # wall-clock instants: wake on time (module doc)
            set_timer_slack(WORKER_TIMER_SLACK_NS)
        while not self.stop_event.is_set():
            next_due = self._run_due_timers(self.clock.now_ns())
            wait_s = MAX_WAIT_S if (stepped or next_due is None) else (next_due - self.clock.now_ns()) / 1e9
            item = self.inbox.pop(max(0.0, min(wait_s, MAX_WAIT_S)))
            self.health.beat()
            if item is not None:
                self._call(item[0].callback, item[1])

    def drain(self, budget_s: float) -> None:
        """Serve what is already queued at stop (a recorder keeps its tail), for at most budget_s."""
        deadline = time.monotonic() + budget_s
        while time.monotonic() < deadline:
            item = self.inbox.pop(0.0)
            if item is None:
                return
            self._call(item[0].callback, item[1])

    def _run_due_timers(self, now: int) -> int | None:
        next_due = None
        for t in list(self._timers):
            if t.next_ns <= now and t.period_ns == 0:  # one-shot (Node.at)
                self._timers.remove(t)
                self._call(t.fn, now)
                continue
            if t.next_ns <= now:
                self._call(t.fn, now)
                t.next_ns += t.period_ns
                if t.next_ns <= now:  # behind: skip missed periods rather than burst
                    t.overruns += 1
                    t.next_ns = now + t.period_ns
            next_due = t.next_ns if next_due is None else min(next_due, t.next_ns)
        return next_due

    def _call(self, fn: Callable, arg: Any) -> None:
        try:
            fn(arg)
        except Exception as e:
            self.on_error(fn, e)

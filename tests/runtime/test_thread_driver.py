"""The process driver of a Node, on an injected clock: timers fire at exactly the stack
time the clock was moved to (missed periods skipped and counted, no bursts), inputs from
other threads are served in arrival order, every wait is bounded by MAX_WAIT_S (so a stop
is seen within it), and a failing callback does not end the loop."""
from __future__ import annotations

import ctypes
import queue
import sys
import threading

import pytest

from services.runtime.clock import SteppedClock, WallClock
from services.runtime.health import HealthState
from services.runtime.stats import Stats
from services.runtime.thread_driver import MAX_WAIT_S, WORKER_TIMER_SLACK_NS, ThreadDriver

MS = 1_000_000
PR_GET_TIMERSLACK = 30
WAIT_S = 30.0   # how long the test waits for the worker at most (a bound, not a speed claim)


class Running:
    """A ThreadDriver serving on its own thread; ``events`` gets what the callbacks saw."""

    def __init__(self, clock) -> None:
        self.clock = clock
        self.events: queue.Queue = queue.Queue()
        self.errors: list[str] = []
        self.stop = threading.Event()
        self.driver = ThreadDriver(clock, lambda fn, e: self.errors.append(repr(e)),
                                   HealthState("t", Stats()), self.stop)
        self.thread = threading.Thread(target=self.driver.serve, daemon=True)

    def start(self) -> Running:
        self.thread.start()
        return self

    def next(self):
        return self.events.get(timeout=WAIT_S)

    def close(self) -> None:
        self.stop.set()
        self.driver.wake()
        self.thread.join(WAIT_S)
        assert not self.thread.is_alive()


def test_timers_fire_at_the_stepped_time_and_skip_missed_periods():
    clock = SteppedClock(0)
    r = Running(clock)
    r.driver.every(10 * MS, lambda now: r.events.put(("tick", now)))
    r.driver.at(12 * MS, lambda now: r.events.put(("at", now)))
    r.start()
    clock.advance_to(10 * MS)
    r.driver.wake()
    assert r.next() == ("tick", 10 * MS)
    clock.advance_to(35 * MS)   # 20 and 30 ms were missed: one call, at 35 ms
    r.driver.wake()
    assert {r.next(), r.next()} == {("tick", 35 * MS), ("at", 35 * MS)}
    clock.advance_to(44 * MS)
    r.driver.wake()
    clock.advance_to(45 * MS)
    r.driver.wake()
    assert r.next() == ("tick", 45 * MS)
    r.close()
    assert r.driver._timers[0].overruns == 1 and r.events.empty()


def test_inputs_from_other_threads_are_served_in_arrival_order_and_errors_do_not_stop_it():
    r = Running(SteppedClock(0))
    a = r.driver.queue(lambda x: r.events.put(("a", x)), 8, None)
    b = r.driver.queue(lambda x: r.events.put(("b", x)) if x else 1 // x, 8, None)
    for push, x in ((a, 1), (b, 0), (b, 2), (a, 3)):
        push(x)
    r.start()
    assert [r.next() for _ in range(3)] == [("a", 1), ("b", 2), ("a", 3)]
    r.close()
    assert r.errors == ["ZeroDivisionError('integer division or modulo by zero')"]


def test_every_wait_is_bounded_so_a_stop_is_seen_within_max_wait():
    r = Running(WallClock())
    r.driver.at(WallClock().now_ns() + 3600 * 10**9, lambda now: None)  # due in an hour
    waits: list[float] = []
    pop = r.driver.inbox.pop

    def recording_pop(timeout_s: float):
        waits.append(timeout_s)
        if len(waits) == 3:
            r.events.put("looped")
        return pop(min(timeout_s, 0.001))

    r.driver.inbox.pop = recording_pop  # type: ignore[method-assign]
    r.start()
    assert r.next() == "looped"
    r.close()
    assert waits and max(waits) <= MAX_WAIT_S == 0.1


def test_drain_serves_what_was_queued_before_the_stop():
    r = Running(SteppedClock(0))
    got: list[int] = []
    push = r.driver.queue(got.append, 8, None)
    r.stop.set()
    for i in range(3):
        push(i)
    r.driver.serve()          # returns at once: stopped
    assert got == []
    r.driver.drain(WAIT_S)
    assert got == [0, 1, 2]


def test_the_worker_of_a_wall_clock_node_has_a_tight_timer_slack():
    """A worker on the wall clock sets its own thread's timer slack (Linux), so its timed
    waits (apply_at, a release instant) are not deferred by the kernel's default 50 us."""
    if not sys.platform.startswith("linux"):
        pytest.skip("timer slack is a Linux setting")
    libc = ctypes.CDLL(None, use_errno=True)
    seen: queue.Queue = queue.Queue()
    run = Running(WallClock())
    run.driver.every(MS, lambda now: seen.put(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)))
    run.start()
    try:
        assert seen.get(timeout=WAIT_S) == WORKER_TIMER_SLACK_NS
    finally:
        run.close()
    assert libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) != WORKER_TIMER_SLACK_NS   # this thread's own is untouched

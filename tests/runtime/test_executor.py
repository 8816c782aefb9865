"""The lockstep executor's order, exactly: queued inputs in global FIFO order, then the
timers due now in (due time, registration order), inputs drained after each timer, then
the clock jumps to the next due timer. Bounded queues drop their oldest item."""
from __future__ import annotations

import pytest

from services.runtime.clock import SteppedClock
from services.runtime.executor import LockstepExecutor

MS = 1_000_000


def test_inputs_are_served_in_global_fifo_order_before_timers():
    ex = LockstepExecutor()
    log: list = []
    a = ex.queue(lambda x: log.append(("a", x)))
    b = ex.queue(lambda x: log.append(("b", x)))
    ex.at(0, lambda now: log.append(("timer", now)))
    for q, x in ((a, 1), (b, 2), (a, 3), (b, 4)):
        q.push(x)
    ex.run_until(0)
    assert log == [("a", 1), ("b", 2), ("a", 3), ("b", 4), ("timer", 0)]


def test_an_input_pushed_while_serving_queues_behind_the_others():
    ex = LockstepExecutor()
    log: list = []
    b = ex.queue(lambda x: log.append(("b", x)))

    def on_a(x: int) -> None:
        log.append(("a", x))
        b.push(x * 10)

    a = ex.queue(on_a)
    a.push(1)
    a.push(2)
    ex.run_until(0)
    assert log == [("a", 1), ("a", 2), ("b", 10), ("b", 20)]


def test_timers_fire_by_due_time_then_registration_order_and_the_clock_jumps():
    clock = SteppedClock(1000)
    ex = LockstepExecutor(clock)
    log: list = []
    ex.every(10 * MS, lambda now: log.append(("p10", now)))
    ex.every(5 * MS, lambda now: log.append(("p5", now)))
    ex.at(1000 + 10 * MS, lambda now: log.append(("at", now)))
    ex.run_until(1000 + 20 * MS)
    t = lambda ms: 1000 + ms * MS  # noqa: E731
    assert log == [("p5", t(5)), ("p10", t(10)), ("p5", t(10)), ("at", t(10)),
                   ("p5", t(15)), ("p10", t(20)), ("p5", t(20))]
    assert ex.now_ns() == t(20) and ex.fired_timers == 7


def test_inputs_a_timer_produces_are_served_before_the_next_timer_at_the_same_time():
    ex = LockstepExecutor()
    log: list = []
    q = ex.queue(lambda x: log.append(("in", x, ex.now_ns())))

    def t1(now: int) -> None:
        log.append(("t1", now))
        q.push("from t1")

    ex.at(5, t1)
    ex.at(5, lambda now: log.append(("t2", now)))
    ex.run_until(10)
    assert log == [("t1", 5), ("in", "from t1", 5), ("t2", 5)]
    assert ex.now_ns() == 10


def test_at_in_the_past_runs_now_and_run_until_is_inclusive():
    ex = LockstepExecutor(SteppedClock(100))
    seen: list = []
    ex.at(50, seen.append)
    ex.at(200, seen.append)
    ex.run_until(200)
    assert seen == [100, 200]
    ex.run_until(200)  # nothing twice
    assert seen == [100, 200]


def test_a_full_queue_drops_its_oldest_item_and_counts_it():
    ex = LockstepExecutor()
    got: list[tuple[str, int]] = []
    drops: list[int] = []
    latest = ex.queue(got.append, maxlen=1, on_drop=lambda: drops.append(1))
    fifo = ex.queue(got.append, maxlen=2, on_drop=lambda: drops.append(2))
    for i in range(4):
        latest.push(("latest", i))
        fifo.push(("fifo", i))
    assert ex.pending() == 3
    ex.run_until(0)
    assert got == [("fifo", 2), ("latest", 3), ("fifo", 3)]
    assert sorted(drops) == [1, 1, 1, 2, 2]


def test_stop_predicate_ends_the_run_at_the_event_that_satisfied_it():
    ex = LockstepExecutor()
    ticks: list = []
    ex.every(MS, ticks.append)
    assert ex.run_until(100 * MS, stop=lambda: len(ticks) == 3) is True
    assert ex.now_ns() == 3 * MS and ticks == [MS, 2 * MS, 3 * MS]
    assert ex.run_for(0.002) is False
    assert ex.now_ns() == 5 * MS and len(ticks) == 5


def test_cancelled_timers_and_closed_queues_do_nothing_more():
    ex = LockstepExecutor()
    log: list = []
    timer = ex.every(MS, log.append)
    q = ex.queue(log.append)
    q.push("x")
    q.close()
    ex.run_until(MS)
    timer.cancel()
    ex.run_until(5 * MS)
    assert log == [MS]


def test_a_failing_callback_goes_to_its_error_handler_and_the_run_goes_on():
    ex = LockstepExecutor()
    errors: list[type] = []
    log: list[int] = []

    def fail(arg: int) -> None:
        raise RuntimeError("t") if arg else ZeroDivisionError()

    bad = ex.queue(fail, on_error=lambda fn, e: errors.append(type(e)))
    ex.every(MS, fail, on_error=lambda fn, e: errors.append(type(e)))
    ex.at(2 * MS, log.append)
    bad.push(0)
    ex.run_until(2 * MS)
    assert errors == [ZeroDivisionError, RuntimeError, RuntimeError] and log == [2 * MS]


def test_bad_arguments_are_refused():
    ex = LockstepExecutor()
    with pytest.raises(ValueError):
        ex.every(0, print)
    with pytest.raises(ValueError):
        ex.queue(print, maxlen=0)

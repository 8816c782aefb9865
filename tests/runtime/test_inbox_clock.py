"""The node's inbox (arrival order, bounded, newest-wins) and the stack clocks."""
from __future__ import annotations

import threading

from services.runtime.clock import SteppedClock, WallClock
from services.runtime.inbox import Inbox


def _item(popped):
    assert popped is not None
    return popped[1]


def test_inbox_serves_in_arrival_order_across_subscriptions():
    inbox = Inbox()
    drops = []
    a = inbox.slot(lambda m: None, 10, lambda: drops.append("a"))
    b = inbox.slot(lambda m: None, 10, lambda: drops.append("b"))
    for i, slot in enumerate([a, b, b, a, b]):
        inbox.push(slot, i)
    got = [_item(inbox.pop(0.0)) for _ in range(5)]
    assert got == [0, 1, 2, 3, 4]
    assert inbox.pop(0.0) is None and drops == []


def test_full_queue_drops_oldest_and_counts_it():
    inbox = Inbox()
    drops = []
    latest = inbox.slot(lambda m: None, 1, lambda: drops.append(1))
    for i in range(5):
        inbox.push(latest, i)
    assert _item(inbox.pop(0.0)) == 4
    assert len(drops) == 4


def test_pop_waits_for_a_push_from_another_thread():
    inbox = Inbox()
    s = inbox.slot(lambda m: None, 4, lambda: None)
    threading.Timer(0.05, lambda: inbox.push(s, "x")).start()
    assert _item(inbox.pop(30.0)) == "x"   # woken by the push (a timeout would give None)


def test_stepped_clock_never_goes_backwards_and_wakes_sleepers():
    c = SteppedClock(100)
    c.advance_to(50)
    assert c.now_ns() == 100
    woke = []
    t = threading.Thread(target=lambda: woke.append(c.sleep_until(1_000)))
    t.start()
    c.step(400)
    assert not woke
    c.advance_to(1_000)
    t.join(2)
    assert woke == [True]


def test_sleep_until_returns_false_when_stopped():
    stop = threading.Event()
    stop.set()
    assert SteppedClock().sleep_until(10, stop) is False
    assert WallClock().sleep_until(WallClock().now_ns() + 10**10, stop) is False

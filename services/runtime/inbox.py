"""The node's inbox: bounded per-subscription queues served in arrival order.

Zenoh delivers samples on its own threads; they must never block there. Each
subscription gets a bounded deque (``latest=True`` means length 1: newest wins). A
push never blocks: when a deque is full its oldest item is dropped and counted. The
node's one worker thread pops items in global arrival order across subscriptions, so
cores see IMU and VO messages in the order they arrived.
"""
from __future__ import annotations

import collections
import itertools
import threading
from collections.abc import Callable
from typing import Any


class Slot:
    """One subscription's queue."""

    __slots__ = ("callback", "items", "on_drop")

    def __init__(self, callback: Callable[[Any], object], maxlen: int, on_drop: Callable[[], None]):
        self.callback = callback
        self.items: collections.deque = collections.deque(maxlen=maxlen)
        self.on_drop = on_drop


class Inbox:
    def __init__(self) -> None:
        self._slots: list[Slot] = []
        self._order = itertools.count()
        self._cond = threading.Condition()

    def slot(self, callback: Callable[[Any], object], maxlen: int, on_drop: Callable[[], None]) -> Slot:
        s = Slot(callback, maxlen, on_drop)
        with self._cond:
            self._slots.append(s)
        return s

    def push(self, slot: Slot, item: Any) -> None:
        """Never blocks; drops (and counts) the oldest item of a full slot."""
        with self._cond:
            if len(slot.items) == slot.items.maxlen:
                slot.on_drop()
            slot.items.append((next(self._order), item))
            self._cond.notify()

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def pop(self, timeout_s: float) -> tuple[Slot, Any] | None:
        """The oldest pending item of any slot, waiting up to ``timeout_s``."""
        with self._cond:
            best = self._oldest()
            if best is None and timeout_s > 0:
                self._cond.wait(timeout_s)
                best = self._oldest()
            if best is None:
                return None
            _, item = best.items.popleft()
            return best, item

    def pending(self) -> int:
        with self._cond:
            return sum(len(s.items) for s in self._slots)

    def _oldest(self) -> Slot | None:
        best, best_no = None, None
        for s in self._slots:
            if s.items and (best_no is None or s.items[0][0] < best_no):
                best, best_no = s, s.items[0][0]
        return best

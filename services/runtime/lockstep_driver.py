"""The lockstep driver of a Node: its inputs and timers are served by the stack's
LockstepExecutor (services/runtime/executor.py), on the one thread, in the executor's
order; Health is an executor timer. ``close`` stops serving this node only.

With ``executor.metered`` every callback of the node is timed (wall clock, perf_counter)
into ``cost_s``: a diagnostic of where a lockstep run spends its time (LockstepStack's
``cost_s()``), never an input to any node.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from services.runtime.executor import ErrorHandler, InputQueue, LockstepExecutor, Timer


class LockstepDriver:
    lockstep = True

    def __init__(self, executor: LockstepExecutor, on_error: ErrorHandler) -> None:
        self.executor, self.on_error = executor, on_error
        self.clock = executor.clock
        self._queues: list[InputQueue] = []
        self._timers: list[Timer] = []
        self.closed = False
        self.costs: dict[str, float] = {}   # callback name -> wall time in it [s] (metered)
        self._metered = executor.metered

    @property
    def cost_s(self) -> float:
        return sum(self.costs.values())

    def _timed(self, fn: Callable[[Any], object]) -> Callable[[Any], object]:
        if not self._metered:
            return fn
        name = getattr(fn, "__name__", "callback")
        costs = self.costs
        costs.setdefault(name, 0.0)

        def timed(arg: Any) -> None:
            t0 = time.perf_counter()
            try:
                fn(arg)
            finally:
                costs[name] += time.perf_counter() - t0

        timed.__name__ = name
        return timed

    def queue(self, callback: Callable[[Any], object], maxlen: int,
              on_drop: Callable[[], None] | None) -> Callable[[Any], object]:
        q = self.executor.queue(self._timed(callback), maxlen, on_drop, self.on_error)
        self._queues.append(q)
        return q.push

    def every(self, period_ns: int, fn: Callable[[int], object]) -> None:
        self._timers.append(self.executor.every(period_ns, self._timed(fn), self.on_error))

    def at(self, t_ns: int, fn: Callable[[int], object]) -> None:
        def once(now_ns: int) -> None:
            if not self.closed:
                fn(now_ns)

        once.__name__ = getattr(fn, "__name__", "at")  # errors name the node's callback
        self.executor.at(t_ns, self._timed(once), self.on_error)

    def start_health(self, period_s: float, publish: Callable[[], None]) -> None:
        self.every(int(round(period_s * 1e9)), lambda now_ns: publish())

    def wake(self) -> None:
        """Nothing sleeps in lockstep."""

    def close(self) -> None:
        """Serve nothing more of this node (pending inputs are discarded, timers cancelled)."""
        self.closed = True
        for q in self._queues:
            q.close()
        for t in self._timers:
            t.cancel()

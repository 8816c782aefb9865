"""Health of one node, published at 1 Hz on ``cf/<vehicle>/health/<service>``.

In a process the reporter runs on its own thread so that a stalled worker is still
reported (as "degraded", flag ``worker_stalled``) rather than going silent. In lockstep
(``lockstep=True``) the executor publishes it on a timer: time is the stack clock, a
worker cannot stall against it, and the one process (its pid, its CPU time) is not any
one node's, so ``pid`` and ``cpu_s`` are 0 and the message is the same in every run.
"""
from __future__ import annotations

import os
import threading
import time
from typing import Literal

from schemas.messages import Health
from services.runtime.stats import Stats, TimeSource

State = Literal["starting", "running", "degraded", "stopping"]


class HealthState:
    """What a node says about itself; cores and nodes set flags and errors here."""

    def __init__(self, service: str, stats: Stats, time_s: TimeSource = time.monotonic,
                 lockstep: bool = False) -> None:
        self.service = service
        self.stats = stats
        self.state: State = "starting"
        self.last_error = ""
        self.lockstep = lockstep
        self._flags: set[str] = set()
        self._lock = threading.Lock()
        self._time_s = time_s
        self._t0 = time_s()
        self.worker_beat = time_s()

    def beat(self) -> None:
        """The worker is alive (called by the thread driver on every loop)."""
        self.worker_beat = self._time_s()

    def error(self, text: str) -> None:
        self.last_error = text[:500]

    def flag(self, name: str, on: bool = True) -> None:
        if (name in self._flags) == on:   # unchanged (a set membership test is atomic): no lock
            return
        with self._lock:
            (self._flags.add if on else self._flags.discard)(name)

    def flags(self) -> list[str]:
        with self._lock:
            return sorted(self._flags)

    def message(self, now_ns: int, stall_s: float = 2.0) -> Health:
        flags = self.flags()
        state = self.state
        if state == "running" and not self.lockstep and self._time_s() - self.worker_beat > stall_s:
            flags.append("worker_stalled")
        if state == "running" and flags:
            state = "degraded"
        cpu = 0.0 if self.lockstep else sum(os.times()[:2])
        return Health(
            stamp_ns=now_ns, service=self.service, state=state, pid=0 if self.lockstep else os.getpid(),
            uptime_s=round(self._time_s() - self._t0, 3), cpu_s=round(cpu, 3),
            topics=self.stats.snapshot(), decode_errors=self.stats.decode_errors,
            drops=self.stats.drops, last_error=self.last_error, flags=flags,
        )

"""Health of one node, published at 1 Hz on ``cf/<vehicle>/health/<service>``.

The reporter runs on its own thread so that a stalled worker is still reported (as
"degraded", flag ``worker_stalled``) rather than going silent.
"""
from __future__ import annotations

import os
import threading
import time

from schemas.messages import Health
from services.runtime.stats import Stats


class HealthState:
    """What a node says about itself; cores and nodes set flags and errors here."""

    def __init__(self, service: str, stats: Stats) -> None:
        self.service = service
        self.stats = stats
        self.state = "starting"
        self.last_error = ""
        self._flags: set[str] = set()
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self.worker_beat = time.monotonic()

    def error(self, text: str) -> None:
        self.last_error = text[:500]

    def flag(self, name: str, on: bool = True) -> None:
        with self._lock:
            (self._flags.add if on else self._flags.discard)(name)

    def flags(self) -> list[str]:
        with self._lock:
            return sorted(self._flags)

    def message(self, now_ns: int, stall_s: float = 2.0) -> Health:
        flags = self.flags()
        state = self.state
        if state == "running" and time.monotonic() - self.worker_beat > stall_s:
            flags.append("worker_stalled")
        if state == "running" and flags:
            state = "degraded"
        cpu = os.times()
        return Health(
            stamp_ns=now_ns, service=self.service, state=state, pid=os.getpid(),
            uptime_s=round(time.monotonic() - self._t0, 3), cpu_s=round(cpu.user + cpu.system, 3),
            topics=self.stats.snapshot(), decode_errors=self.stats.decode_errors,
            drops=self.stats.drops, last_error=self.last_error, flags=flags,
        )

"""Real-time pacing of the Simulator with its MAVLink endpoint (the standalone SITL).

Each tick (default 4 ms of wall time): handle incoming MAVLink, step the simulator to
``speed x`` elapsed wall time, send due telemetry, call ``on_tick`` (the node publishes
there), then wait in select() on the link sockets until the next tick, so a setpoint is
handled as soon as it arrives. Falling behind by more than ``max_lag_s`` (a loaded
machine) slips the schedule instead of racing to catch up; slips are counted. A tick that
raises is counted in ``errors`` and logged; the thread goes on.
"""
from __future__ import annotations

import logging
import select
import threading
from collections.abc import Callable

from services.runtime.clock import WallClock
from services.runtime.ratelog import RateLimitedLog
from services.sim.mavlink_endpoint import MavlinkEndpoint
from services.sim.simulator import Simulator

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 1.0)


class RealTimeRunner:
    """``run(stop)`` until the event is set. speed: sim seconds per wall second."""

    def __init__(self, sim: Simulator, endpoint: MavlinkEndpoint | None, speed: float = 1.0,
                 tick_s: float = 0.004, max_lag_s: float = 0.25,
                 on_tick: Callable[[], None] | None = None, clock: WallClock | None = None) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be > 0, not {speed}")
        self.sim, self.endpoint, self.speed = sim, endpoint, speed
        self.tick_ns = int(tick_s * 1e9)
        self.max_lag_ns = int(max_lag_s * 1e9)
        self.on_tick = on_tick
        self.clock = clock or WallClock()
        self.slips = 0
        self.ticks = 0
        self.errors = 0

    def _fds(self) -> list[int]:
        if self.endpoint is None:
            return []
        out: list[int] = []
        for link in self.endpoint.links:
            out.extend(link.filenos() if hasattr(link, "filenos") else [link.fileno()])
        return out

    def _tick(self, target_ns: int) -> None:
        if self.endpoint is not None:
            self.endpoint.poll()
        self.sim.step_to(target_ns)
        if self.endpoint is not None:
            self.endpoint.send_due()
        if self.on_tick is not None:
            self.on_tick()

    def run(self, stop: threading.Event) -> None:
        wall0, sim0 = self.clock.now_ns(), self.sim.now_ns
        next_tick = wall0
        while not stop.is_set():
            now = self.clock.now_ns()
            target = sim0 + int((now - wall0) * self.speed)
            if target - self.sim.now_ns > self.max_lag_ns * self.speed:
                self.slips += 1
                wall0, sim0 = now, self.sim.now_ns
                target = sim0
            try:
                self._tick(target)
            except Exception as e:  # the physics thread outlives any one failure; counted
                self.errors += 1
                _rlog.error("tick", "sim tick failed (%d so far): %r", self.errors, e)
            self.ticks += 1
            next_tick = max(next_tick + self.tick_ns, now)
            timeout = max(0.0, (next_tick - self.clock.now_ns()) / 1e9)
            fds = self._fds()
            if fds:
                select.select(fds, [], [], timeout)
            else:
                stop.wait(timeout)
